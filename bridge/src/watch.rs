//! The fault watch: reads every recorded row and every process exit, keeps the run's
//! fault list and decides when the run is cut short (a numerical fault, a stalled
//! excitation, a process that ended, a signal, a silence).

use crate::record::Row;
use crate::roster::Exit;
use seat_protocol::config::{Mode, RunSection};
use seat_protocol::ports::Role;
use seat_protocol::*;
use std::time::Duration;

/// What the supervisor does about a process that ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OnExit {
    /// Start a new controller.
    Restart,
    /// Go on (real time: the plant's watchdog makes the valves safe; an excitation
    /// that ended shows as underruns, then the underrun limit).
    Continue,
    /// Stop the run.
    Stop,
}

/// The fault watch of a run.
#[derive(Debug, Clone, Default)]
pub struct FaultWatch {
    /// Faults, one line each, in the order seen (`tick K: …`).
    pub faults: Vec<String>,
    /// Why the run ended early (None: it ran to its end).
    pub cut_short: Option<String>,
    numeric_seen: bool,
    underrun_run: u64,
    underrun_start: u64,
    underrun_limit: u64,
    /// Deadline misses so far (for the progress line).
    pub misses: u64,
    /// Safe-state ticks so far (for the progress line).
    pub safe_ticks: u64,
    /// t_0 of the run, CLOCK_MONOTONIC ns (0 in lockstep), for the tick a death was seen.
    t0_ns: u64,
}

impl FaultWatch {
    /// A watch with the run's underrun limit, for a run that went at `t0_ns`.
    pub fn new(run: &RunSection, t0_ns: u64) -> Self {
        FaultWatch {
            underrun_limit: run.underrun_limit_ticks,
            t0_ns,
            ..FaultWatch::default()
        }
    }

    fn cut(&mut self, reason: String) {
        if self.cut_short.is_none() {
            self.cut_short = Some(reason);
        }
    }

    /// Reads one recorded row.
    pub fn row(&mut self, r: &Row) {
        let t = &r.telemetry;
        if t.flags & STATUS_NUMERIC_FAULT != 0 && !self.numeric_seen {
            self.numeric_seen = true;
            self.faults.push(format!(
                "tick {}: numerical fault in the plant; integration stopped, valves safe",
                t.seq
            ));
            self.cut(format!("numerical fault in the plant at tick {}", t.seq));
        }
        if t.flags & STATUS_DEADLINE_MISS != 0 {
            self.misses += 1;
        }
        if t.flags & STATUS_SAFE_STATE != 0 {
            self.safe_ticks += 1;
        }
        if t.flags & STATUS_FLOOR_UNDERRUN != 0 {
            self.underrun_run += 1;
            if self.underrun_run == 1 {
                self.underrun_start = t.seq;
            }
        } else {
            self.underrun_run = 0;
        }
        if self.underrun_run > self.underrun_limit && self.cut_short.is_none() {
            let (n, k) = (self.underrun_run, self.underrun_start);
            self.faults.push(format!(
                "tick {k}: no floor samples for {n} ticks (plant held the last floor input)"
            ));
            self.cut(format!(
                "the excitation stalled: {n} ticks without floor samples from tick {k}"
            ));
        }
    }

    /// A process ended, seen at tick `tick` (the highest recorded); `restarts_left` says
    /// whether a controller restart is still allowed. A controller started by hand is
    /// not replaced by one the bridge starts: the run goes on with the plant's watchdog
    /// (real time) or stops (lockstep).
    pub fn process_ended(
        &mut self,
        run: &RunSection,
        x: &Exit,
        tick: i64,
        restarts_left: bool,
    ) -> OnExit {
        let role = x.role.as_str();
        let what = if x.attached {
            format!(
                "the attached {role} (pid {}) died ({}), seen {}",
                x.pid,
                x.status,
                seen_at(x.seen_ns, self.t0_ns, tick)
            )
        } else {
            format!("the {role} process ended ({})", x.status)
        };
        self.faults.push(format!("tick {tick}: {what}"));
        if x.role == Role::Controller && run.restart_controller && restarts_left && !x.attached {
            OnExit::Restart
        } else if x.role == Role::Plant || run.mode == Mode::Lockstep {
            self.cut(what);
            OnExit::Stop
        } else {
            OnExit::Continue
        }
    }

    /// A controller was restarted at `tick`.
    pub fn restarted(&mut self, tick: i64, pid: u32) {
        self.faults
            .push(format!("tick {tick}: controller restarted (pid {pid})"));
    }

    /// No samples for `silence` after tick `max_tele`: cut when past the mode's limit
    /// (2 s in real time, 10 s in lockstep).
    pub fn silence(&mut self, mode: Mode, silence: Duration, max_tele: i64) {
        let limit = Duration::from_secs(match mode {
            Mode::Realtime => 2,
            Mode::Lockstep => 10,
        });
        if silence > limit && max_tele >= 0 {
            self.cut(format!(
                "no samples for {:.1} s after tick {max_tele}",
                limit.as_secs_f64()
            ));
        }
    }

    /// Stopped by a signal.
    pub fn signal(&mut self, sig: i32) {
        self.cut(format!("stopped by signal {sig}"));
    }
}

/// When a death was seen: the tick its time falls in (real time), or after which
/// recorded tick (lockstep, t_0 = 0).
fn seen_at(seen_ns: u64, t0_ns: u64, tick: i64) -> String {
    if t0_ns == 0 || seen_ns < t0_ns {
        return format!("after tick {tick}");
    }
    let into = seen_ns - t0_ns;
    let k = into / TICK_NS;
    format!(
        "at tick {k} (+{:.2} ms after tick {tick} was due)",
        (into as f64 - tick as f64 * TICK_NS as f64) * 1e-6
    )
}
