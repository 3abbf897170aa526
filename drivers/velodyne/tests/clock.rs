//! Clock mapper against a simulated sensor: known host time of every stamp,
//! seeded random latency, drift, bursts, rollover, reboots and PPS steps.

use velodyne::clock::{ClockConfig, ClockMapper, ClockState, Mapping, ResetReason, HOUR_NS};

/// VLP-16 packet period (single return): 24 firing sequences × 55.296 µs.
const PACKET_PERIOD_NS: f64 = 1_327_104.0;
/// Device time from a packet's stamp to its last firing (VLP-16, single return).
const LAST_FIRING_NS: i64 = 1_271_808;
/// Claimed accuracy once settled.
const MAX_ERROR_NS: f64 = 100_000.0;
/// Claimed settling time after start and after a reset is confirmed.
const SETTLE_S: f64 = 2.0;
/// Longest a step takes to be confirmed (the shift confirmation time).
const CONFIRM_S: f64 = 0.5;

/// SplitMix64: a tiny, seedable generator, enough for test noise.
struct SplitMix(u64);

impl SplitMix {
    fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in (0, 1].
    fn unit(&mut self) -> f64 {
        ((self.next_u64() >> 11) + 1) as f64 / (1u64 << 53) as f64
    }

    fn exponential(&mut self, mean: f64) -> f64 {
        -mean * self.unit().ln()
    }

    fn uniform(&mut self, low: f64, high: f64) -> f64 {
        low + (high - low) * self.unit()
    }
}

#[derive(Clone, Copy, Debug)]
enum DeviceEvent {
    /// The device clock jumps by this many ns (PPS lock).
    Step(f64),
    /// The device restarts counting at a random point of the hour.
    Reboot,
    /// The crystal's rate error becomes this many ppm (PPS lost, warm-up).
    Drift(f64),
}

#[derive(Clone, Debug)]
struct Scenario {
    name: &'static str,
    seed: u64,
    duration_s: f64,
    drift_ppm: f64,
    /// Device ns past the hour at the first packet.
    start_device_ns: f64,
    /// Every this many seconds from 3 s on, 100 packets get 5–20 ms extra.
    burst_every_s: Option<f64>,
    /// (host seconds from start, event)
    events: Vec<(f64, DeviceEvent)>,
    /// Host stalls of the sender: (host seconds from start, seconds). The
    /// packets due meanwhile go out when it ends, as fast as `catch_up`
    /// allows, until the sender is back on schedule.
    stalls: Vec<(f64, f64)>,
    /// Rate, in packets per packet period, at which a stalled sender catches up.
    catch_up: f64,
    /// Whether the mapping may step back before it has settled (a stall
    /// at start: see the mapper's monotonicity docs).
    allow_settling_steps: bool,
}

impl Scenario {
    fn new(name: &'static str, seed: u64, drift_ppm: f64) -> Self {
        Self {
            name,
            seed,
            duration_s: 20.0,
            drift_ppm,
            start_device_ns: 1_234_567_890_123.0,
            burst_every_s: None,
            events: Vec::new(),
            stalls: Vec::new(),
            catch_up: 10.0,
            allow_settling_steps: false,
        }
    }
}

/// One simulated packet.
#[derive(Clone, Copy, Debug)]
struct Packet {
    /// Host time at which the device stamped it (the truth).
    host_ns: f64,
    toh_us: u32,
    /// Device ns between the stamp's truncated µs and the true reading.
    device_fraction_ns: f64,
    /// Device clock rate (device ns per host ns) when it was stamped.
    rate: f64,
    /// Host time at which the sender sent it (later than `host_ns` after a stall).
    sent_ns: f64,
    arrival_ns: u64,
    /// Host seconds since the start.
    since_start_s: f64,
}

fn simulate(s: &Scenario) -> Vec<Packet> {
    let mut rng = SplitMix(s.seed);
    let host_start = 7_000_000_000_000.0; // the host has been up about two hours
    let mut rate = 1.0 + s.drift_ppm * 1e-6;
    let (mut anchor_host, mut anchor_device) = (host_start, s.start_device_ns);
    let mut events = s.events.clone();
    events.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut next_event = 0;
    let count = (s.duration_s * 1e9 / PACKET_PERIOD_NS) as usize;
    let mut burst_left = 0usize;
    let mut next_burst_s = 3.0;
    let mut last_sent = f64::NEG_INFINITY;
    let mut packets = Vec::with_capacity(count);
    for k in 0..count {
        let host_ns = host_start + k as f64 * PACKET_PERIOD_NS;
        let since_start_s = (host_ns - host_start) * 1e-9;
        while next_event < events.len() && events[next_event].0 <= since_start_s {
            let device_now = anchor_device + (host_ns - anchor_host) * rate;
            anchor_device = match events[next_event].1 {
                DeviceEvent::Step(delta) => device_now + delta,
                DeviceEvent::Reboot => rng.uniform(0.0, HOUR_NS as f64),
                DeviceEvent::Drift(ppm) => {
                    rate = 1.0 + ppm * 1e-6;
                    device_now
                }
            };
            anchor_host = host_ns;
            next_event += 1;
        }
        let device_ns = anchor_device + (host_ns - anchor_host) * rate;
        let toh_us = (device_ns / 1000.0).floor().rem_euclid(3_600_000_000.0) as u32;

        let mut latency = rng.exponential(1_000_000.0);
        if let Some(every) = s.burst_every_s {
            if since_start_s >= next_burst_s {
                burst_left = 100;
                next_burst_s += every;
            }
        }
        if burst_left > 0 {
            latency += rng.uniform(5_000_000.0, 20_000_000.0);
            burst_left -= 1;
        }
        // The sender sends on schedule, but no faster than `catch_up`
        // packets per period, and not while stalled.
        let mut sent_ns = host_ns.max(last_sent + PACKET_PERIOD_NS / s.catch_up);
        for &(at_s, stall_s) in &s.stalls {
            let (from, to) = (host_start + at_s * 1e9, host_start + (at_s + stall_s) * 1e9);
            if (from..to).contains(&sent_ns) {
                sent_ns = to;
            }
        }
        last_sent = sent_ns;
        packets.push(Packet {
            host_ns,
            toh_us,
            device_fraction_ns: device_ns.rem_euclid(1000.0),
            rate,
            sent_ns,
            arrival_ns: (sent_ns + latency) as u64,
            since_start_s,
        });
    }
    // The host sees packets in arrival order: jitter reorders neighbours.
    packets.sort_by_key(|p| p.arrival_ns);
    packets
}

#[derive(Debug, Default)]
struct Report {
    checked: usize,
    max_error_ns: f64,
    max_error_over_uncertainty: f64,
    max_uncertainty_ns: u64,
    resets: Vec<ResetReason>,
    /// Host seconds from the start at which each reset was confirmed (the
    /// confirming packet's stamp).
    reset_at_s: Vec<f64>,
    /// Largest delay of a packet by a sender stall, ns.
    max_stall_delay_ns: f64,
    not_locked_when_checked: usize,
    monotonic_violations: usize,
    /// Of those, while the mapping was not yet settled.
    settling_steps: usize,
    firing_max_error_ns: f64,
}

fn run(s: &Scenario) -> (Report, ClockMapper) {
    let packets = simulate(s);
    let mut mapper = ClockMapper::new(ClockConfig::default());
    let mut report = Report::default();
    // Latest device time mapped in this epoch and the largest host time returned.
    let mut epoch = 0;
    let mut newest_device = i64::MIN;
    let mut latest_mapped = 0u64;
    for p in &packets {
        let m: Mapping = mapper
            .observe(p.toh_us, p.arrival_ns)
            .expect("simulated stamps are below one hour");
        report.max_stall_delay_ns = report.max_stall_delay_ns.max(p.sent_ns - p.host_ns);
        if let Some(reset) = m.reset {
            report.resets.push(reset.reason);
            report.reset_at_s.push(p.since_start_s);
            println!("{}: reset {reset:?} at {:.4} s", s.name, p.since_start_s);
        }
        if m.epoch != epoch {
            epoch = m.epoch;
            newest_device = i64::MIN;
            latest_mapped = 0;
        }
        let last_firing = mapper
            .map_ns(m.device_ns + LAST_FIRING_NS)
            .expect("an estimate exists after a packet");
        if m.device_ns > newest_device {
            let violations =
                usize::from(m.mono_ns < latest_mapped) + usize::from(last_firing < m.mono_ns);
            report.monotonic_violations += violations;
            if m.state != ClockState::Locked {
                report.settling_steps += violations;
            }
            newest_device = m.device_ns + LAST_FIRING_NS;
            latest_mapped = last_firing;
        }

        let settled_from_start = p.since_start_s >= SETTLE_S;
        let settled_from_event = s
            .events
            .iter()
            .all(|(at, _)| p.since_start_s < *at || p.since_start_s >= at + CONFIRM_S + SETTLE_S);
        if !(settled_from_start && settled_from_event) {
            continue;
        }
        // The stamp is the truncated µs: the truth for the stamp is the host
        // time at which the device clock read exactly that µs.
        let rate = p.rate;
        let truth = p.host_ns - p.device_fraction_ns / rate;
        let error = (m.mono_ns as f64 - truth).abs();
        let firing_truth = truth + LAST_FIRING_NS as f64 / rate;
        let firing_error = (last_firing as f64 - firing_truth).abs();
        report.checked += 1;
        report.max_error_ns = report.max_error_ns.max(error);
        report.firing_max_error_ns = report.firing_max_error_ns.max(firing_error);
        report.max_uncertainty_ns = report.max_uncertainty_ns.max(m.uncertainty_ns);
        report.max_error_over_uncertainty = report
            .max_error_over_uncertainty
            .max(error / m.uncertainty_ns.max(1) as f64);
        if m.state != ClockState::Locked {
            report.not_locked_when_checked += 1;
        }
    }
    println!(
        "{:<28} checked {:>6} packets: max |error| {:>7.2} µs (last firing {:>7.2} µs), \
         max uncertainty {:>7.2} µs, max error/uncertainty {:.3}, resets {:?}, drift {:?} ppm",
        s.name,
        report.checked,
        report.max_error_ns / 1000.0,
        report.firing_max_error_ns / 1000.0,
        report.max_uncertainty_ns as f64 / 1000.0,
        report.max_error_over_uncertainty,
        report.resets,
        mapper.device_drift_ppm(),
    );
    (report, mapper)
}

fn assert_steady(report: &Report, name: &str) {
    assert_steady_with(report, name, false);
}

fn assert_steady_with(report: &Report, name: &str, allow_settling_steps: bool) {
    assert!(report.checked > 1000, "{name}: too few packets checked");
    assert!(
        report.max_error_ns <= MAX_ERROR_NS,
        "{name}: max error {} ns over {MAX_ERROR_NS}",
        report.max_error_ns
    );
    assert!(
        report.firing_max_error_ns <= MAX_ERROR_NS,
        "{name}: firing max error {} ns",
        report.firing_max_error_ns
    );
    assert!(
        report.max_error_over_uncertainty <= 3.0,
        "{name}: error exceeded 3× the reported uncertainty (ratio {})",
        report.max_error_over_uncertainty
    );
    assert_eq!(
        report.not_locked_when_checked, 0,
        "{name}: not locked after settling"
    );
    assert_eq!(
        report.monotonic_violations - report.settling_steps,
        0,
        "{name}: mapping went backwards once settled"
    );
    if !allow_settling_steps {
        assert_eq!(
            report.settling_steps, 0,
            "{name}: mapping went backwards while settling"
        );
    }
}

#[test]
fn drift_plus_50_ppm() {
    let s = Scenario::new("drift +50 ppm", 1, 50.0);
    let (report, mapper) = run(&s);
    assert_steady(&report, s.name);
    assert!(report.resets.is_empty());
    let drift = mapper.device_drift_ppm().expect("drift fitted after 20 s");
    assert!((drift - 50.0).abs() < 2.0, "fitted drift {drift} ppm");
}

#[test]
fn drift_minus_50_ppm() {
    let s = Scenario::new("drift -50 ppm", 2, -50.0);
    let (report, mapper) = run(&s);
    assert_steady(&report, s.name);
    assert!(report.resets.is_empty());
    let drift = mapper.device_drift_ppm().expect("drift fitted after 20 s");
    assert!((drift + 50.0).abs() < 2.0, "fitted drift {drift} ppm");
}

#[test]
fn bursts_do_not_move_the_estimate() {
    let mut s = Scenario::new("bursts, drift +50 ppm", 3, 50.0);
    s.duration_s = 30.0;
    s.burst_every_s = Some(1.5);
    let (report, _) = run(&s);
    assert_steady(&report, s.name);
    assert!(report.resets.is_empty(), "a burst caused a reset");
}

#[test]
fn hour_rollover_with_reordering() {
    let mut s = Scenario::new("rollover, bursts, -50 ppm", 4, -50.0);
    s.start_device_ns = HOUR_NS as f64 - 8e9;
    s.burst_every_s = Some(2.0);
    let (report, _) = run(&s);
    assert_steady(&report, s.name);
    assert!(report.resets.is_empty(), "the rollover caused a reset");
}

#[test]
fn reboot_resets_once_and_resettles() {
    let mut s = Scenario::new("reboot at 10 s", 5, 30.0);
    s.duration_s = 25.0;
    s.events.push((10.0, DeviceEvent::Reboot));
    let (report, mapper) = run(&s);
    assert_steady(&report, s.name);
    assert_eq!(report.resets, vec![ResetReason::Jump]);
    assert_eq!(mapper.resets(), 1);
}

#[test]
fn pps_step_forward_0_4_s() {
    let mut s = Scenario::new("PPS step +0.4 s", 6, -40.0);
    s.events.push((8.0, DeviceEvent::Step(0.4e9)));
    let (report, _) = run(&s);
    assert_steady(&report, s.name);
    assert_eq!(report.resets, vec![ResetReason::Jump]);
}

#[test]
fn pps_step_back_0_4_s() {
    let mut s = Scenario::new("PPS step -0.4 s", 7, 40.0);
    s.events.push((8.0, DeviceEvent::Step(-0.4e9)));
    let (report, _) = run(&s);
    assert_steady(&report, s.name);
    assert_eq!(report.resets, vec![ResetReason::Jump]);
}

#[test]
fn small_step_forward_is_a_jump() {
    let mut s = Scenario::new("step +2 ms, bursts", 8, 20.0);
    s.burst_every_s = Some(2.5);
    s.events.push((9.0, DeviceEvent::Step(2e6)));
    let (report, _) = run(&s);
    assert_steady(&report, s.name);
    assert_eq!(report.resets, vec![ResetReason::Jump]);
}

#[test]
fn small_step_back_is_a_shift() {
    let mut s = Scenario::new("step -2 ms, bursts", 9, -20.0);
    s.burst_every_s = Some(2.5);
    s.events.push((9.0, DeviceEvent::Step(-2e6)));
    let (report, _) = run(&s);
    assert_steady(&report, s.name);
    assert_eq!(report.resets, vec![ResetReason::Shift]);
}

#[test]
fn drift_change_is_followed_without_reset() {
    let mut s = Scenario::new("drift 0 -> +60 ppm, bursts", 12, 0.0);
    s.duration_s = 25.0;
    s.burst_every_s = Some(3.0);
    s.events.push((8.0, DeviceEvent::Drift(60.0)));
    let (report, mapper) = run(&s);
    assert_steady(&report, s.name);
    assert!(report.resets.is_empty(), "a drift change caused a reset");
    let drift = mapper.device_drift_ppm().expect("drift fitted");
    assert!((drift - 60.0).abs() < 2.0, "fitted drift {drift} ppm");
}

#[test]
fn single_delayed_packet_does_not_move_the_estimate() {
    let s = Scenario::new("outlier", 10, 50.0);
    let mut packets = simulate(&s);
    let victim = packets
        .iter()
        .position(|p| p.since_start_s >= 10.0)
        .expect("the run lasts 20 s");
    let victim_toh = packets[victim].toh_us;
    packets[victim].arrival_ns += 50_000_000;
    packets.sort_by_key(|p| p.arrival_ns);
    let mut mapper = ClockMapper::new(ClockConfig::default());
    let mut checked = false;
    for p in &packets {
        // Where a device time 1 s ahead maps, before and after the outlier.
        let probe_us = (p.toh_us + 1_000_000) % 3_600_000_000;
        let before = mapper.map_toh_us(probe_us);
        let m = mapper.observe(p.toh_us, p.arrival_ns).expect("valid stamp");
        if p.toh_us == victim_toh {
            let before = before.expect("estimate exists after 10 s") as i64;
            let after = mapper.map_toh_us(probe_us).expect("estimate exists") as i64;
            println!(
                "outlier delayed 50 ms moved the mapping 1 s ahead by {} ns",
                after - before
            );
            assert!(
                (after - before).abs() < 1_000,
                "moved by {} ns",
                after - before
            );
            assert_eq!(m.state, ClockState::Locked);
            assert!(
                m.uncertainty_ns < 50_000,
                "a single late packet raised the uncertainty"
            );
            checked = true;
        }
    }
    assert!(checked, "the outlier was not observed");
    assert_eq!(mapper.resets(), 0);
}

#[test]
fn firing_times_past_the_hour_map_continuously() {
    let mut s = Scenario::new("toh firing wrap", 11, 10.0);
    s.start_device_ns = HOUR_NS as f64 - 6e9;
    s.duration_s = 10.0;
    let packets = simulate(&s);
    let mut mapper = ClockMapper::new(ClockConfig::default());
    let mut checked = 0;
    for p in &packets {
        let m = mapper.observe(p.toh_us, p.arrival_ns).expect("valid stamp");
        let stamp_ns = u64::from(p.toh_us) * 1000;
        let via_toh = mapper
            .map_toh_ns(stamp_ns + LAST_FIRING_NS as u64)
            .expect("estimate exists");
        let via_unwrapped = mapper
            .map_ns(m.device_ns + LAST_FIRING_NS)
            .expect("estimate exists");
        assert_eq!(via_toh, via_unwrapped, "stamp {} µs", p.toh_us);
        if stamp_ns + LAST_FIRING_NS as u64 >= HOUR_NS as u64 {
            checked += 1;
        }
    }
    assert!(checked > 0, "no firing crossed the hour");
}

#[test]
fn before_the_first_packet_nothing_maps() {
    let mapper = ClockMapper::new(ClockConfig::default());
    assert_eq!(mapper.map_toh_us(5), None);
    assert_eq!(mapper.uncertainty_ns(0), u64::MAX);
    assert_eq!(mapper.state(), ClockState::Settling);
}

/// A sender stalled for `stall_s` three times (at 5, 9 and 13 s), each time
/// catching up at 10× the packet rate: latency, not a clock step.
fn stalls_scenario(name: &'static str, seed: u64, drift_ppm: f64, stall_s: f64) -> Scenario {
    let mut s = Scenario::new(name, seed, drift_ppm);
    s.burst_every_s = Some(2.5);
    s.stalls = vec![(5.0, stall_s), (9.0, stall_s), (13.0, stall_s)];
    s
}

fn assert_stalls_tolerated(s: &Scenario) {
    let (report, _) = run(s);
    let stall_ns = s.stalls.iter().map(|st| st.1 * 1e9).fold(0.0, f64::max);
    // The stall happened: the packet due at its start went out at its end.
    assert!(
        report.max_stall_delay_ns >= stall_ns - PACKET_PERIOD_NS,
        "{}: largest stall delay {} ns",
        s.name,
        report.max_stall_delay_ns
    );
    assert!(
        report.resets.is_empty(),
        "{}: a stall caused resets {:?} at {:?} s",
        s.name,
        report.resets,
        report.reset_at_s
    );
    assert_steady_with(&report, s.name, s.allow_settling_steps);
    if s.allow_settling_steps {
        println!("{}: {} settling steps back", s.name, report.settling_steps);
    }
}

#[test]
fn stall_of_20_ms_then_catch_up_is_not_a_step() {
    assert_stalls_tolerated(&stalls_scenario("stalls 20 ms", 21, 40.0, 0.020));
}

#[test]
fn stall_of_100_ms_then_catch_up_is_not_a_step() {
    assert_stalls_tolerated(&stalls_scenario("stalls 100 ms", 22, -40.0, 0.100));
}

#[test]
fn stall_of_300_ms_then_catch_up_is_not_a_step() {
    assert_stalls_tolerated(&stalls_scenario("stalls 300 ms", 23, 25.0, 0.300));
}

#[test]
fn stall_at_start_is_not_a_step() {
    // The very first packets are the delayed ones: the first window is
    // all latency until the sender has caught up.
    let mut s = Scenario::new("stall 300 ms at start", 24, -30.0);
    s.stalls = vec![(0.0, 0.300), (6.0, 0.100)];
    // The first packets were mapped 300 ms late; once the sender has
    // caught up, the mapping steps back (still settling) rather than
    // slewing that out for seconds.
    s.allow_settling_steps = true;
    assert_stalls_tolerated(&s);
}

#[test]
fn stall_longer_than_the_tolerance_is_not_a_step_while_catching_up() {
    // 1.5 s: the late run outlasts `stall_ns`, but it is still falling
    // as the burst catches up when it does.
    let mut s = Scenario::new("stall 1.5 s", 25, 10.0);
    s.duration_s = 25.0;
    s.stalls = vec![(8.0, 1.5)];
    assert_stalls_tolerated(&s);
}

/// A step back of `step_s` at 8 s is detected as a jump (the device time
/// regressing past the newest packet) within `max_delay_s`.
fn assert_step_back_detected(name: &'static str, seed: u64, step_s: f64, max_delay_s: f64) {
    let mut s = Scenario::new(name, seed, 35.0);
    s.burst_every_s = Some(2.5);
    s.events.push((8.0, DeviceEvent::Step(-step_s * 1e9)));
    let (report, _) = run(&s);
    assert_steady(&report, s.name);
    assert_eq!(report.resets, vec![ResetReason::Jump], "{}", s.name);
    let delay = report.reset_at_s[0] - 8.0;
    println!("{}: detected {:.1} ms after the step", s.name, delay * 1e3);
    assert!(
        (0.0..=max_delay_s).contains(&delay),
        "{}: detected {delay} s after the step",
        s.name
    );
}

#[test]
fn step_back_0_5_s_is_detected_fast() {
    // Eight consecutive regressed packets: ~11 ms, plus latency.
    assert_step_back_detected("step back 0.5 s", 26, 0.5, 0.05);
}

#[test]
fn step_back_1_9_s_is_detected_fast() {
    assert_step_back_detected("step back 1.9 s", 27, 1.9, 0.05);
}

#[test]
fn step_back_during_a_stall_is_still_detected() {
    // The step is hidden in a 100 ms stall's burst: once the sender has
    // caught up the packets still regress and stay late.
    let mut s = Scenario::new("step back 0.5 s in a stall", 28, -20.0);
    s.stalls = vec![(7.95, 0.100)];
    s.events.push((8.0, DeviceEvent::Step(-0.5e9)));
    let (report, _) = run(&s);
    assert_steady(&report, s.name);
    assert_eq!(report.resets, vec![ResetReason::Jump], "{}", s.name);
    println!(
        "{}: detected {:.1} ms after the step",
        s.name,
        (report.reset_at_s[0] - 8.0) * 1e3
    );
}

#[test]
fn small_step_back_is_a_shift_after_the_stall_tolerance() {
    // 20 ms back: within the reordering allowance, so only persistence
    // tells it from a stall; detected once every packet stayed late for
    // `stall_ns` of device time.
    let mut s = Scenario::new("step back 20 ms", 29, 15.0);
    s.events.push((8.0, DeviceEvent::Step(-20e6)));
    let (report, mapper) = run(&s);
    assert_steady(&report, s.name);
    assert_eq!(report.resets, vec![ResetReason::Shift], "{}", s.name);
    let delay = report.reset_at_s[0] - 8.0;
    let stall_s = mapper.config().stall_ns as f64 * 1e-9;
    println!("{}: detected {:.1} ms after the step", s.name, delay * 1e3);
    assert!(
        delay >= stall_s && delay <= stall_s + 0.1,
        "{}: detected {delay} s after the step",
        s.name
    );
}
