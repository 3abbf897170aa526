//! Registered sectors and the events that say their sweep is over.
//!
//! Sweep `n` of a sector covers the sweep axis `[360·n + enter, 360·n +
//! enter + width)`, where `enter` is the phase past the cut at which the
//! sweep enters the sector. So a sector that straddles the cut simply has
//! `enter + width > 360`: its sweep runs into the next scan, and the history
//! (not the scans) supplies its points.

use std::collections::VecDeque;

use super::azimuth::{SectorError, SectorSpan};
use super::history::History;
use crate::point::MonoNs;

/// Handle of a registered sector.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct SectorId(pub(crate) u32);

impl SectorId {
    /// Registration order, from 0.
    pub fn index(self) -> usize {
        self.0 as usize
    }
}

/// The sweep has left a registered sector: its points are all in.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SectorSwept {
    /// Which sector.
    pub sector: SectorId,
    /// Revolution count of the sweep on the assembler's sweep axis; grows by
    /// one per revolution and never repeats, across resets too.
    pub revolution: i64,
    /// Time of the sweep's first point in the sector.
    pub start_ns: MonoNs,
    /// Time of its last point.
    pub end_ns: MonoNs,
    /// Points in the sweep.
    pub points: u32,
}

#[derive(Debug, Clone)]
struct Registered {
    span: SectorSpan,
    enter_phase: f64,
    /// The next sweep to report; `None` until the assembler has a position.
    next_rev: Option<i64>,
}

impl Registered {
    fn start_u(&self, rev: i64) -> f64 {
        rev as f64 * 360.0 + self.enter_phase
    }

    fn end_u(&self, rev: i64) -> f64 {
        self.start_u(rev) + self.span.width_deg()
    }
}

/// The sectors and their pending sweeps.
#[derive(Debug, Default)]
pub(crate) struct SectorTable {
    sectors: Vec<Registered>,
    /// Scratch for the sweeps that finished in one packet: (end u, index, revolution).
    due: Vec<(f64, usize, i64)>,
}

impl SectorTable {
    pub fn register(&mut self, span: SectorSpan, cut_encoder_deg: f64) -> SectorId {
        let id = SectorId(self.sectors.len() as u32);
        self.sectors.push(Registered {
            span,
            enter_phase: span.enter_phase_deg(cut_encoder_deg),
            next_rev: None,
        });
        id
    }

    /// After a reset, report nothing that straddles it.
    pub fn restart(&mut self) {
        for s in &mut self.sectors {
            s.next_rev = None;
        }
    }

    /// Sweep-axis interval of `id`'s sweep `rev`.
    pub fn interval(&self, id: SectorId, rev: i64) -> Result<(f64, f64), SectorError> {
        let s = self
            .sectors
            .get(id.index())
            .ok_or(SectorError::UnknownSector(id))?;
        Ok((s.start_u(rev), s.end_u(rev)))
    }

    /// Queue an event for every sweep that ended at least `margin` before
    /// `head_u`, in the order the sweep left the sectors. Only sweeps that
    /// began at or after `first_u` (the oldest position known complete) are
    /// reported.
    pub fn poll_due(
        &mut self,
        head_u: f64,
        margin: f64,
        first_u: f64,
        history: &History,
        out: &mut VecDeque<SectorSwept>,
    ) {
        self.due.clear();
        for (i, s) in self.sectors.iter_mut().enumerate() {
            let width = s.span.width_deg();
            let next = *s
                .next_rev
                .get_or_insert_with(|| ((first_u - s.enter_phase) / 360.0).ceil() as i64);
            let last_due = ((head_u - margin - width - s.enter_phase) / 360.0).floor() as i64;
            if last_due < next {
                continue;
            }
            // After a long hole only the latest sweeps can still have points.
            let from = next.max(last_due - 2);
            for rev in from..=last_due {
                self.due.push((s.end_u(rev), i, rev));
            }
            s.next_rev = Some(last_due + 1);
        }
        self.due.sort_by(|a, b| a.0.total_cmp(&b.0));
        for &(end_u, i, revolution) in &self.due {
            let start_u = end_u - self.sectors[i].span.width_deg();
            let mut first = None;
            let mut last = 0;
            let mut points = 0u32;
            history.for_each_in(start_u, end_u, |p| {
                first.get_or_insert(p.time_ns);
                last = p.time_ns;
                points += 1;
            });
            if let Some(start_ns) = first {
                out.push_back(SectorSwept {
                    sector: SectorId(i as u32),
                    revolution,
                    start_ns,
                    end_ns: last,
                    points,
                });
            }
        }
    }
}
