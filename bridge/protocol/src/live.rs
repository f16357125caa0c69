//! The live status of a run (issue 11, item 1): what the bridge publishes on
//! [`crate::Stream::Status`] about ten times a second for `bridge watch` and `bridge run
//! --tui`. One plain-old-data sample carries everything a viewer shows, so a viewer is a
//! read-only subscriber that keeps nothing but its own strip-chart history.
//!
//! The strip carries the rows recorded since the previous status at the full 1 kHz rate,
//! at most [`LIVE_STRIP`] of them (100 in a real-time run, 128 leaves room for a late
//! frame): a viewer plotting 10 s on 80 columns then chooses its own decimation
//! (min/max per column keeps the peaks a fixed decimation would drop), at a cost of
//! 3 kB per frame in shared memory. A lockstep run records faster than real time; there
//! the strip holds the newest [`LIVE_STRIP`] rows of each frame and the viewer sees gaps.

use crate::gains::Gains;
use iceoryx2::prelude::*;

/// Rows of strip-chart data one status carries at most.
pub const LIVE_STRIP: usize = 128;
/// Processes one status describes at most (plant, controller, excitation, bridge).
pub const LIVE_PROCS: usize = 4;
/// Causes of a miss / budget violation / safe-state tick, in this order: host, plant,
/// controller, loop, unattributed (`seat_bridge::attribution::Cause`).
pub const LIVE_CAUSES: usize = 5;
/// How often the bridge publishes, ms.
pub const LIVE_PERIOD_MS: u64 = 100;

/// Where the run is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum LivePhase {
    /// Services up, waiting for the processes.
    Connect = 0,
    /// Recording.
    Run = 1,
    /// The run has ended (the last status of a run); the viewer keeps its screen.
    Ended = 2,
}

impl LivePhase {
    /// From the wire value.
    pub fn from_u32(v: u32) -> Option<LivePhase> {
        match v {
            0 => Some(LivePhase::Connect),
            1 => Some(LivePhase::Run),
            2 => Some(LivePhase::Ended),
            _ => None,
        }
    }
}

/// Latency percentiles of one histogram, ns (all 0 when `count` is 0).
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
pub struct LivePercentiles {
    /// Samples in the histogram.
    pub count: u64,
    /// Median, ns.
    pub p50_ns: i64,
    /// 99th percentile, ns.
    pub p99_ns: i64,
    /// 99.9th percentile, ns.
    pub p999_ns: i64,
    /// Largest, ns.
    pub max_ns: i64,
}

/// One latency of the run: the last full second and the whole run so far.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
pub struct LiveLatency {
    /// The last complete second of recorded ticks.
    pub last_s: LivePercentiles,
    /// Since the start.
    pub run: LivePercentiles,
}

/// Process state: alive.
pub const PROC_RUNNING: u32 = 0;
/// Process state: ended (reaped, or its pidfd said so).
pub const PROC_ENDED: u32 = 1;

/// One process of the run.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
pub struct LiveProc {
    /// Role name, NUL-padded ("plant", "controller", "excitation", "bridge").
    pub role: [u8; 16],
    /// Process id.
    pub pid: u32,
    /// [`PROC_RUNNING`] or [`PROC_ENDED`].
    pub state: u32,
    /// CPU over the last second, % of one core (from /proc/PID/stat; NaN: not yet, or
    /// not readable).
    pub cpu_pct: f64,
}

/// The law's parameters in force and the mode (active / passive).
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
pub struct LiveGains {
    /// K1–K3 and the set values of Eq 10 (the same layout as the six `f64`s it replaced).
    pub gains: Gains,
    /// 1: active, 0: passive.
    pub active: u32,
    /// Number of changes applied so far.
    pub changes: u32,
    /// Tick at which the last change took effect (-1: none).
    pub changed_at_tick: i64,
}

/// bridge → viewers: the live status of a run, every [`LIVE_PERIOD_MS`].
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("seat-hil/LiveStatus/v1")]
#[repr(C)]
pub struct LiveStatus {
    /// [`crate::PROTOCOL_VERSION`] of the bridge.
    pub protocol_version: u32,
    /// [`LivePhase`].
    pub phase: u32,
    /// Status number, from 0.
    pub frame: u64,
    /// Rows recorded so far.
    pub ticks: u64,
    /// Rows of the whole run (ticks 0 ..= n).
    pub n_ticks: u64,
    /// Wall time since the go, s.
    pub elapsed_s: f64,
    /// 1: real time, 0: lockstep (`RunMode`).
    pub mode: u32,
    /// Rows in the strip arrays.
    pub strip_len: u32,
    /// Tick of the strip's first row.
    pub strip_first_tick: u64,
    /// Floor acceleration, m/s², one per row.
    pub floor_acc_m_s2: [f64; LIVE_STRIP],
    /// Seat acceleration, m/s².
    pub seat_acc_m_s2: [f64; LIVE_STRIP],
    /// Relative displacement x − x_s, m.
    pub rel_disp_m: [f64; LIVE_STRIP],
    /// Length of the sliding window, s.
    pub window_s: f64,
    /// SEAT (Wk) over the sliding window (NaN until it has two rows).
    pub seat_window: f64,
    /// Peak-to-peak relative displacement over the window, mm.
    pub travel_window_mm: f64,
    /// SEAT since the start (after the settle time, the report's rule).
    pub seat_run: f64,
    /// Peak-to-peak relative displacement since the start (after settle), mm.
    pub travel_run_mm: f64,
    /// Sensor sample to command at the plant (round trip).
    pub sensor_to_command: LiveLatency,
    /// Plant wake-up after the scheduled tick.
    pub tick_lateness: LiveLatency,
    /// Ticks flagged as deadline misses.
    pub misses: u64,
    /// Ticks flagged as budget violations.
    pub budget_violations: u64,
    /// Ticks in the safe state.
    pub safe_ticks: u64,
    /// Ticks with a floor underrun.
    pub underruns: u64,
    /// Ticks classified by the attribution so far (it lags a few ticks).
    pub attributed_ticks: u64,
    /// Misses per cause ([`LIVE_CAUSES`] order).
    pub misses_by_cause: [u64; LIVE_CAUSES],
    /// Budget violations per cause.
    pub budget_by_cause: [u64; LIVE_CAUSES],
    /// Safe-state ticks per cause.
    pub safe_by_cause: [u64; LIVE_CAUSES],
    /// Processes in `procs`.
    pub n_procs: u32,
    /// Reserved, 0.
    pub reserved: u32,
    /// The run's processes.
    pub procs: [LiveProc; LIVE_PROCS],
    /// The law's parameters in force.
    pub gains: LiveGains,
    /// Why the run ended early, NUL-padded (empty: it did not, or it has not ended).
    pub cut_short: [u8; 128],
}

impl Default for LiveStatus {
    fn default() -> Self {
        LiveStatus {
            protocol_version: crate::PROTOCOL_VERSION,
            phase: LivePhase::Connect as u32,
            frame: 0,
            ticks: 0,
            n_ticks: 0,
            elapsed_s: 0.0,
            mode: 0,
            strip_len: 0,
            strip_first_tick: 0,
            floor_acc_m_s2: [0.0; LIVE_STRIP],
            seat_acc_m_s2: [0.0; LIVE_STRIP],
            rel_disp_m: [0.0; LIVE_STRIP],
            window_s: 0.0,
            seat_window: f64::NAN,
            travel_window_mm: f64::NAN,
            seat_run: f64::NAN,
            travel_run_mm: f64::NAN,
            sensor_to_command: LiveLatency::default(),
            tick_lateness: LiveLatency::default(),
            misses: 0,
            budget_violations: 0,
            safe_ticks: 0,
            underruns: 0,
            attributed_ticks: 0,
            misses_by_cause: [0; LIVE_CAUSES],
            budget_by_cause: [0; LIVE_CAUSES],
            safe_by_cause: [0; LIVE_CAUSES],
            n_procs: 0,
            reserved: 0,
            procs: [LiveProc::default(); LIVE_PROCS],
            gains: LiveGains {
                changed_at_tick: -1,
                ..LiveGains::default()
            },
            cut_short: [0; 128],
        }
    }
}

impl LiveStatus {
    /// The strip rows carried: (tick, floor, seat, rel. displacement).
    pub fn strip(&self) -> impl Iterator<Item = (u64, f64, f64, f64)> + '_ {
        let n = (self.strip_len as usize).min(LIVE_STRIP);
        (0..n).map(move |i| {
            (
                self.strip_first_tick + i as u64,
                self.floor_acc_m_s2[i],
                self.seat_acc_m_s2[i],
                self.rel_disp_m[i],
            )
        })
    }

    /// The processes carried.
    pub fn procs(&self) -> &[LiveProc] {
        &self.procs[..(self.n_procs as usize).min(LIVE_PROCS)]
    }

    /// The phase, if known.
    pub fn live_phase(&self) -> Option<LivePhase> {
        LivePhase::from_u32(self.phase)
    }
}

/// plant host's tunnel → viewers: the link to a member on another host as this host sees
/// it, every [`LIVE_PERIOD_MS`] (issue 23, item 3). Published by `seat-tunnel` on
/// [`crate::Stream::Link`], beside the bridge's [`LiveStatus`], so the bridge's loop
/// carries nothing more; `bridge watch` shows it when the service exists.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("seat-hil/LiveLink/v1")]
#[repr(C)]
pub struct LiveLink {
    /// [`crate::PROTOCOL_VERSION`] of the tunnel.
    pub protocol_version: u32,
    /// 0.
    pub reserved: u32,
    /// Status number, from 0.
    pub frame: u64,
    /// The member on the other host, NUL-padded ("controller").
    pub remote: [u8; 16],
    /// What carries it, NUL-padded ("seat-tunnel zenoh listen tcp/10.0.0.1:7447").
    pub via: [u8; 96],
    /// ms since the member's last command reached this host; -1: none yet.
    pub command_ago_ms: i64,
    /// That command's tick (its `seq`); -1: none yet.
    pub command_tick: i64,
    /// ms since anything last came from the other host (samples or offers); -1: never.
    pub heard_ago_ms: i64,
    /// Tuning requests relayed to the other host.
    pub tune_asks: u64,
    /// Of them, answered from there (applied or refused by the controller).
    pub tune_answered: u64,
    /// Of them, answered by a tunnel in the controller's place (no answer in time).
    pub tune_unanswered: u64,
}

impl Default for LiveLink {
    fn default() -> Self {
        LiveLink {
            protocol_version: crate::PROTOCOL_VERSION,
            reserved: 0,
            frame: 0,
            remote: [0; 16],
            via: [0; 96],
            command_ago_ms: -1,
            command_tick: -1,
            heard_ago_ms: -1,
            tune_asks: 0,
            tune_answered: 0,
            tune_unanswered: 0,
        }
    }
}
