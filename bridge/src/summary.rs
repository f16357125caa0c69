//! The report builder of `bridge run`: timing statistics accumulated row by row
//! ([`RunStats`]), then one [`RunReport`] — report.json/report.md contents, the latency
//! histograms and the console summary — from what the run ended with ([`Ended`]).

mod build;

pub use build::{Ended, RunReport, build_report, console_summary};

use seat_protocol::config::Mode;
use seat_protocol::*;
use seat_run::latency::{Hist, LatencyHist};
use seat_run::record::Row;
use seat_run::report::Episode;

pub use seat_run::latency::Hists;

/// Tick counts, flags and latencies, accumulated as rows are recorded.
pub struct RunStats {
    realtime: bool,
    /// The histograms of [`Hist::FROM_ROWS`], in its order.
    hists: [LatencyHist; Hist::FROM_ROWS.len()],
    /// Rows recorded.
    pub rows: u64,
    misses: u64,
    violations: u64,
    underruns: u64,
    safe_ticks: u64,
    episodes: Vec<Episode>,
    gaps: u64,
    prev: Option<Row>,
}

impl RunStats {
    /// Real-time runs also time the deadlines.
    pub fn new(mode: Mode) -> Self {
        RunStats {
            realtime: mode == Mode::Realtime,
            hists: std::array::from_fn(|_| LatencyHist::new()),
            rows: 0,
            misses: 0,
            violations: 0,
            underruns: 0,
            safe_ticks: 0,
            episodes: Vec::new(),
            gaps: 0,
            prev: None,
        }
    }

    /// Takes the next recorded row.
    pub fn push(&mut self, r: &Row) {
        let (t, c) = (&r.telemetry, &r.command);
        self.gaps += match &self.prev {
            Some(p) => t.seq.saturating_sub(p.telemetry.seq + 1),
            None => t.seq,
        };
        self.misses += (t.flags & STATUS_DEADLINE_MISS != 0) as u64;
        self.violations += (t.flags & STATUS_BUDGET_VIOLATION != 0) as u64;
        self.underruns += (t.flags & STATUS_FLOOR_UNDERRUN != 0) as u64;
        if t.flags & STATUS_SAFE_STATE != 0 {
            self.safe_ticks += 1;
            match self.episodes.last_mut() {
                Some(e) if e.start_tick + e.ticks == t.seq => e.ticks += 1,
                _ => self.episodes.push(Episode {
                    start_tick: t.seq,
                    ticks: 1,
                }),
            }
        }
        self.slot(Hist::PlantStepCompute).record(t.step_ns);
        if c.publish_ns > 0 {
            self.slot(Hist::LawCompute).record(c.compute_ns);
            self.slot(Hist::ControllerWakeup)
                .record(c.receive_ns.saturating_sub(t.publish_ns));
        }
        if self.realtime {
            self.slot(Hist::TickLateness)
                .record(t.wake_ns.saturating_sub(t.scheduled_ns));
            self.slot(Hist::SensorPublishAfterDeadline)
                .record(t.publish_ns.saturating_sub(t.scheduled_ns));
            if c.wake_ns > 0 {
                self.slot(Hist::ControllerTickLateness)
                    .record_signed(c.wake_ns as i64 - t.scheduled_ns as i64);
            }
        }
        // Arrival of command k is carried by the telemetry of tick k + 1.
        if let Some(p) = self.prev {
            let arr = t.command_arrival_ns;
            if arr > 0 && t.seq == p.telemetry.seq + 1 {
                self.slot(Hist::SensorToCommand)
                    .record(arr.saturating_sub(p.telemetry.publish_ns));
                if p.command.publish_ns > 0 && p.command.seq == p.telemetry.seq {
                    self.slot(Hist::CommandReturn)
                        .record(arr.saturating_sub(p.command.publish_ns));
                }
                if self.realtime {
                    self.slot(Hist::CommandArrivalVsDeadline)
                        .record_signed(arr as i64 - t.scheduled_ns as i64);
                }
            }
        }
        self.prev = Some(*r);
        self.rows += 1;
    }

    /// The histogram of `h` ([`Hist::FROM_ROWS`] are the first variants, in order).
    fn slot(&mut self, h: Hist) -> &mut LatencyHist {
        &mut self.hists[h as usize]
    }
}

/// Tick counts by flag so far (the live status reads them while the run goes on).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct FlagCounts {
    /// Deadline misses.
    pub misses: u64,
    /// Budget violations.
    pub violations: u64,
    /// Floor underruns.
    pub underruns: u64,
    /// Ticks in the safe state.
    pub safe_ticks: u64,
}

impl RunStats {
    /// The histogram `h` so far (None: the rows do not fill it, [`Hist::FROM_ROWS`]).
    pub fn hist(&self, h: Hist) -> Option<&LatencyHist> {
        self.hists.get(h as usize)
    }

    /// The flag counts so far.
    pub fn flag_counts(&self) -> FlagCounts {
        FlagCounts {
            misses: self.misses,
            violations: self.violations,
            underruns: self.underruns,
            safe_ticks: self.safe_ticks,
        }
    }
}

/// report.json's JSON Schema, as published in `docs/report.schema.json` (a `bridge run`'s
/// report; `seat simulate`'s has a subset of its keys and `fault`).
pub fn report_schema() -> String {
    let schema = schemars::schema_for!(seat_run::report::Report<crate::timing::TimingSection>);
    serde_json::to_string_pretty(&schema).expect("a schema serialises") + "\n"
}
