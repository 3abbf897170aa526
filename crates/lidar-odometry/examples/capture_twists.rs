//! Prints the twist the odometry estimates for every scan of a capture
//! (`cargo run --release -p lidar-odometry --example capture_twists --
//! FILE.pcap`): time of the scan end, linear m/s, angular rad/s, ICP
//! iterations and matches, to compare with a simulation's
//! `truth/motion.csv` or a localization's log.

use lidar_odometry::Odometry;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let path = std::env::args()
        .nth(1)
        .ok_or("usage: capture_twists FILE.pcap")?;
    let mut stream = velodyne::stream::LidarStream::new(Default::default())?;
    let mut builder = Odometry::builder();
    if let Some(m) = std::env::var("INITIAL_THRESHOLD_M")
        .ok()
        .and_then(|v| v.parse().ok())
    {
        builder = builder.initial_threshold_m(m);
    }
    if let Some(m) = std::env::var("VOXEL_M").ok().and_then(|v| v.parse().ok()) {
        builder = builder.voxel_m(m);
    }
    // START_SEARCH_MPS=0 DEGENERATE_SHARE=0: the estimator as it was
    // before either existed.
    if let Some(v) = std::env::var("START_SEARCH_MPS")
        .ok()
        .and_then(|v| v.parse().ok())
    {
        builder = builder.start_search_mps(v);
    }
    if let Some(v) = std::env::var("DEGENERATE_SHARE")
        .ok()
        .and_then(|v| v.parse().ok())
    {
        builder = builder.degenerate_share(v);
    }
    let mut odometry = builder.build();
    // SEED_TWIST="vx,vy,vz,wx,wy,wz": the twist the map's second scan is
    // predicted with (what a localization input would give), to tell a
    // failed start from a direction the scans cannot see.
    let seed: Option<Vec<f64>> = std::env::var("SEED_TWIST")
        .ok()
        .map(|v| v.split(',').filter_map(|x| x.trim().parse().ok()).collect());
    println!("end_s,vx,vy,vz,wx,wy,wz,iterations,matched,source,weakest_share,weakest_x,weakest_y,weakest_z,degenerate");
    for d in velodyne::pcap::read_udp_file(&path)? {
        if d.payload.len() != 1206 {
            continue;
        }
        let _ = stream.push(&d.payload, d.ts_ns.unwrap_or(0));
        while let Some(scan) = stream.poll_scan() {
            match odometry.register(&scan.points) {
                Ok(s) => {
                    let (v, w) = (s.twist.linear_mps, s.twist.angular_radps);
                    let st = odometry.stats();
                    println!(
                        "{:.3},{:.3},{:.3},{:.3},{:.4},{:.4},{:.4},{},{},{},{:.4},{:.3},{:.3},{:.3},{}",
                        s.stamp_ns as f64 * 1e-9,
                        v.x,
                        v.y,
                        v.z,
                        w.x,
                        w.y,
                        w.z,
                        st.iterations,
                        st.matched,
                        st.source,
                        st.weakest_share,
                        st.weakest_direction[0],
                        st.weakest_direction[1],
                        st.weakest_direction[2],
                        st.degenerate,
                    );
                }
                Err(e) => {
                    println!("# {e}");
                    if let Some(v) = seed.as_deref().filter(|v| v.len() == 6) {
                        odometry.set_twist(ego_motion::Twist {
                            linear_mps: nalgebra::Vector3::new(v[0], v[1], v[2]),
                            angular_radps: nalgebra::Vector3::new(v[3], v[4], v[5]),
                        });
                    }
                }
            }
        }
    }
    Ok(())
}
