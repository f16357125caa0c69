//! Every deadline miss, budget violation and safe-state episode attributed to a cause
//! (issue 10, item 2), from the per-tick timestamps the processes already record and
//! the host probe's lateness at the same tick ([`seat_run::host`]). Pure: no I/O, no clock.
//!
//! # What is classified
//!
//! A deadline miss flagged at tick j (`STATUS_DEADLINE_MISS` in the plant's telemetry of
//! j) means the command u_w, w = j − 1 − d (d = the run's extra delay, ticks), was not in
//! the plant's hands when it woke for tick j. That command had the window
//! W = (d + 1)·T (T = 1 ms) to travel the loop:
//!
//! (One convention for every backend since the one plant loop (`seat_plant::rig`): the
//! flag sits on the tick whose step the command drives, `Step(j)` of `seat_plant::tick`,
//! for the simulated seat and the DAQ plants alike.)
//!
//! * P = `publish_ns(y_w) − t_w` — the plant: its wake-up lateness at tick w plus its step;
//! * C = `publish_ns(u_w) − publish_ns(y_w)` — the controller: its wake-up, the law, the
//!   publish;
//! * the rest — the way back (iceoryx2 delivery, the plant taking it in).
//!
//! # Thresholds (each party may use half of the slack it was handed)
//!
//! 1. **unattributed** — w < 0, the telemetry of tick w was not recorded (a gap), or the
//!    run has no schedule (`scheduled_ns` = 0, lockstep).
//! 2. The plant is late when **P > W/2** (for d = 0: it published y_w more than 0.5 ms
//!    after t_w). Who held it is read from the kernel ([`kernel`]: its run-delay over the
//!    tick, the steal of its CPU, the holder scans, its step, then the host probe):
//!    **host_other_process**, **rig_contention**, **host_steal**, **plant_compute**,
//!    **host** (the probe late by ≥ P/2 too), else **plant** (not waiting for a CPU, not
//!    working, no steal: stopped, or asleep past its deadline). A tick the plant began
//!    after t_w because it was still on tick w − 1 (the catch-up after a stall) takes
//!    the cause of the tick the stall began at.
//! 3. The controller is late when it never answered y_w (no command with seq w was
//!    recorded — it skipped y_w or died; a command of another seq in the tick's row is
//!    not an answer to it: the kernel rules over the time from its answer before w to
//!    its answer after, **controller** when it answered neither side) or when **C > (W − P)/2**, half of the slack
//!    left to it after the plant published: the same kernel rules with its own stamps
//!    ([`kernel`]: **host_other_process**, **rig_contention**, **host_steal**,
//!    **controller_compute**, **host**, else **controller**).
//! 4. Otherwise both ends were on time and the command was still late: cause **loop**.
//!
//! With the controller on another host (`bridge run --remote controller`,
//! [`crate::remote`]) its stamps are of another clock, so step 3 uses only what one
//! clock measures: a command never recorded (it did not cross the link, or the remote
//! controller died, and its host's tunnel did not say so) is **link**, and
//! **remote_member_died** for a sensor tick while its host's tunnel said its process
//! was dead ([`death`]);
//! one whose own time `publish_ns(u_w) − receive_ns(u_w)` exceeds (W − P)/2 is
//! **controller**; otherwise the time went to the link: **link** (step 4 does not arise).
//!
//! The order matters only where two parties were late: the earlier one in the chain is
//! blamed (a plant 20 ms late makes the controller skip samples; that is the plant's).
//!
//! # Limits
//!
//! A holder is named from a scan of every thread taken after the late tick was seen
//! (at most one a second, 100 ms long): a holder that stopped before the scan is not
//! seen, and the rule falls back to the probe — against the rig when the probe was on
//! time. Steal is counted by the kernel in whole jiffies (10 ms), so a short steal
//! shows only when it carries the count over a jiffy. Without stamps (run-delay 0) the
//! rules are the probe's alone: the plant late and the probe on time is the plant's.
//!
//! # What violations and episodes inherit
//!
//! Misses on consecutive recorded ticks form a streak; the streak's cause is the cause of
//! most of its misses (a tie goes to the cause of its first miss). A budget violation at
//! tick j and a safe-state episode starting at tick j take the cause of the streak in
//! progress at j (which includes j's own miss), or, when none is, of the most recent
//! streak; with no streak ever, **unattributed**. An episode is a run of consecutive
//! recorded ticks with `STATUS_SAFE_STATE`; a gap in the recording ends it.
//!
//! # Use
//!
//! [`Attribution::push`] every recorded row in tick order (gaps allowed) with the machine's
//! evidence ([`seat_run::host::ProbeLookup`]); a tick is classified [`DEFER_TICKS`] ticks
//! after it was pushed, so the probe has long passed it and a holder scan asked for at
//! the late tick has finished;
//! [`Attribution::finish`] classifies the rest and returns the [`AttributionReport`]
//! (report.json's keys; [`AttributionReport::markdown`] the report.md paragraph).
//! Every classified miss, budget violation and episode start is also queued as an
//! [`Event`] with its evidence; [`Attribution::take_events`] drains them (misses.csv).
//! Memory is two fixed rings of `d + DEFER_TICKS + 2` ticks plus one entry per episode.

use schemars::JsonSchema;
use seat_protocol::{
    CommandSample, STATUS_BUDGET_VIOLATION, STATUS_DEADLINE_MISS, STATUS_SAFE_STATE, TICK_NS,
    Telemetry,
};
use seat_run::host::ProbeLookup;
use seat_run::record::Row;
use serde::Serialize;

mod cause;
mod kernel;
mod peer;
pub use cause::{ByCause, CAUSES, Cause};
pub use kernel::Why;

/// A tick is classified when the tick this many ticks later is pushed (or at `finish`).
pub const DEFER_TICKS: u64 = 256;

/// The controller's timestamps for the command answering a tick's sensors, ns.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct CommandTimes {
    /// When it had the sensor sample in hand.
    pub receive_ns: u64,
    /// When it woke for the tick.
    pub wake_ns: u64,
    /// When it published the command.
    pub publish_ns: u64,
    /// Time in the control law.
    pub compute_ns: u64,
    /// The controller thread's cumulative run-delay at the publish (0: no stamp).
    pub run_delay_ns: u64,
    /// Its CPU ([`seat_protocol::sched::CPU_UNKNOWN`]: none).
    pub cpu: u32,
    /// Its cumulative time on a CPU at the publish, µs modulo 2³² (`CommandSample::on_cpu_us`).
    pub on_cpu_us: u32,
}

/// What attribution needs of one recorded tick k, ns.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct TickTimes {
    /// Tick index k.
    pub seq: u64,
    /// t_k (0: no schedule, lockstep).
    pub scheduled_ns: u64,
    /// When the plant woke for tick k.
    pub wake_ns: u64,
    /// When the plant published y_k.
    pub publish_ns: u64,
    /// The plant's `STATUS_*` flags of tick k.
    pub flags: u32,
    /// u_k, the controller's answer to y_k, if one was recorded.
    pub command: Option<CommandTimes>,
    /// The plant's step (its compute), ns.
    pub step_ns: u64,
    /// The plant thread's cumulative run-delay after publishing y_k (0: no stamp).
    pub run_delay_ns: u64,
    /// Its CPU ([`seat_protocol::sched::CPU_UNKNOWN`]: none).
    pub cpu: u32,
    /// Its cumulative time on a CPU at the stamp, µs modulo 2³² (`Telemetry::on_cpu_us`).
    pub on_cpu_us: u32,
}

impl TickTimes {
    /// From the plant's telemetry of tick k and the command recorded for it. A command
    /// whose seq is not k, or that was never published (`publish_ns` = 0, the recorder's
    /// placeholder), is no answer to y_k.
    pub fn from_wire(t: &Telemetry, c: Option<&CommandSample>) -> TickTimes {
        TickTimes {
            seq: t.seq,
            scheduled_ns: t.scheduled_ns,
            wake_ns: t.wake_ns,
            publish_ns: t.publish_ns,
            flags: t.flags,
            command: c
                .filter(|c| c.seq == t.seq && c.publish_ns > 0)
                .map(|c| CommandTimes {
                    receive_ns: c.receive_ns,
                    wake_ns: c.wake_ns,
                    publish_ns: c.publish_ns,
                    compute_ns: c.compute_ns,
                    run_delay_ns: c.run_delay_ns,
                    cpu: c.cpu,
                    on_cpu_us: c.on_cpu_us,
                }),
            step_ns: t.step_ns,
            run_delay_ns: t.run_delay_ns,
            cpu: t.cpu,
            on_cpu_us: t.on_cpu_us,
        }
    }

    /// From a recorded row (the command of a row is the recorder's placeholder when u_k
    /// never came; [`TickTimes::from_wire`] tells it apart).
    pub fn from_row(row: &Row) -> TickTimes {
        TickTimes::from_wire(&row.telemetry, Some(&row.command))
    }
}

/// A safe-state episode with its cause.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, JsonSchema)]
pub struct CausedEpisode {
    /// First tick in the safe state.
    pub start_tick: u64,
    /// Consecutive ticks in the safe state.
    pub ticks: u64,
    /// The cause it inherits.
    pub cause: Cause,
}

/// The attribution of a run; its fields are report.json's keys (`ticks` under
/// `attribution`, `crate::timing::TimingSection`).
#[derive(Debug, Clone, Default, PartialEq, Serialize, JsonSchema)]
pub struct AttributionReport {
    /// Ticks classified (recorded ticks).
    #[serde(skip)]
    pub ticks: u64,
    /// Deadline misses per cause.
    pub deadline_misses_by_cause: ByCause,
    /// Budget violations per cause.
    pub budget_violations_by_cause: ByCause,
    /// Safe-state ticks per cause.
    pub safe_state_ticks_by_cause: ByCause,
    /// The safe-state episodes, in order, with their cause.
    pub safe_state_episodes: Vec<CausedEpisode>,
    /// Misses with the member late, no kernel evidence and no probe sample for the
    /// tick (counted as the member's).
    pub misses_without_probe: u64,
}

/// The online accumulator (see the module docs).
#[derive(Debug)]
pub struct Attribution {
    delay: u64,
    /// j − w: ticks from the command's sensor tick to the tick that flags its miss.
    flag_lag: u64,
    ring: Vec<Option<TickTimes>>,
    next: Option<u64>,
    newest: Option<u64>,
    streak: Option<Streak>,
    last_streak: Option<Cause>,
    out: AttributionReport,
    events: Vec<Event>,
    /// The controller is on another host (module docs).
    remote_controller: bool,
    /// Per ring slot: the cause of the plant's lateness at that tick, once judged.
    plant_memo: Vec<Option<PlantLate>>,
    /// The evidence of the newest miss (budget violations and episodes inherit it).
    last_why: Why,
    /// A remote controller's deaths ([`death`]).
    deaths: death::Deaths,
}

/// The judged lateness of the plant at one tick (a catch-up inherits its root's).
#[derive(Debug, Clone)]
struct PlantLate {
    seq: u64,
    cause: Cause,
    why: Why,
    no_probe: bool,
}

/// What kind of attributed event an [`Event`] is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum EventKind {
    /// A deadline miss.
    Miss,
    /// A budget violation.
    Budget,
    /// The first tick of a safe-state episode.
    Safe,
}

impl EventKind {
    /// "miss", "budget", "safe".
    pub fn as_str(self) -> &'static str {
        match self {
            EventKind::Miss => "miss",
            EventKind::Budget => "budget",
            EventKind::Safe => "safe",
        }
    }
}

/// One attributed event with the evidence of the sensor tick w = j − 1 − d it is about.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Event {
    /// Tick j whose telemetry carries the flag.
    pub tick: u64,
    /// Miss, budget violation or start of a safe-state episode.
    pub kind: EventKind,
    /// The cause given.
    pub cause: Cause,
    /// The sensor tick w (None: j < 1 + d).
    pub sensor_tick: Option<u64>,
    /// P = publish_ns(y_w) − t_w, ns (None: w not recorded or no schedule).
    pub plant_late_ns: Option<u64>,
    /// The probe's lateness at tick w, ns (None: no sample).
    pub probe_late_ns: Option<u64>,
    /// C = publish_ns(u_w) − publish_ns(y_w), ns (None: u_w never recorded).
    pub controller_ns: Option<u64>,
    /// What the kernel said about the late member ([`kernel`]).
    pub why: Why,
}

#[derive(Debug, Clone, Copy)]
struct Streak {
    first: Cause,
    counts: ByCause,
}

impl Streak {
    fn cause(&self) -> Cause {
        let max = CAUSES
            .iter()
            .map(|&c| self.counts.get(c))
            .max()
            .unwrap_or(0);
        if self.counts.get(self.first) == max {
            self.first
        } else {
            *CAUSES
                .iter()
                .find(|&&c| self.counts.get(c) == max)
                .unwrap_or(&self.first)
        }
    }
}

impl Attribution {
    /// An accumulator for a run with extra delay `delay_ticks` (the `d` of u_{k−1−d}):
    /// a miss flagged at tick j is about u_{j−1−d} (every backend).
    pub fn new(delay_ticks: u32) -> Attribution {
        let flag_lag = delay_ticks as u64 + 1;
        let len = (delay_ticks as usize + DEFER_TICKS as usize + 2).next_power_of_two();
        Attribution {
            delay: delay_ticks as u64,
            flag_lag,
            ring: vec![None; len],
            next: None,
            newest: None,
            streak: None,
            last_streak: None,
            out: AttributionReport::default(),
            events: Vec::new(),
            remote_controller: false,
            plant_memo: vec![None; len],
            last_why: Why::default(),
            deaths: death::Deaths::default(),
        }
    }

    /// Adds one recorded tick (in tick order; a tick not newer than the last is ignored)
    /// and classifies the ticks [`DEFER_TICKS`] older, looking the probe up in `probe`.
    pub fn push(&mut self, t: TickTimes, probe: &impl ProbeLookup) {
        if self.newest.is_some_and(|n| t.seq <= n) {
            return;
        }
        // Classify what is due before `t` may overwrite its slot.
        self.classify_up_to(t.seq.checked_sub(DEFER_TICKS), probe);
        let len = self.ring.len();
        self.ring[t.seq as usize % len] = Some(t);
        self.newest = Some(t.seq);
        self.deaths.pushed(&t);
    }

    /// Says whether the controller is on another host (module docs).
    pub fn set_remote_controller(&mut self, remote: bool) {
        self.remote_controller = remote;
    }

    /// Classifies every tick still pending and returns the attribution.
    pub fn finish(mut self, probe: &impl ProbeLookup) -> AttributionReport {
        self.classify_up_to(self.newest, probe);
        self.out
    }

    /// The attribution of the ticks classified so far.
    pub fn report(&self) -> &AttributionReport {
        &self.out
    }

    fn get(&self, k: u64) -> Option<TickTimes> {
        self.ring[k as usize % self.ring.len()].filter(|t| t.seq == k)
    }

    /// Classifies the pushed ticks not yet classified up to `last`: only those still in
    /// the ring can exist (older ones were gaps), so this walks at most the ring.
    fn classify_up_to(&mut self, last: Option<u64>, probe: &impl ProbeLookup) {
        let (Some(last), Some(newest)) = (last, self.newest) else {
            return;
        };
        let next = self.next.unwrap_or(0);
        let from = next.max((newest + 1).saturating_sub(self.ring.len() as u64));
        for k in from..=last.min(newest) {
            if let Some(t) = self.get(k) {
                self.classify(&t, probe);
            }
        }
        self.next = Some(next.max(last + 1));
    }

    fn classify(&mut self, t: &TickTimes, probe: &impl ProbeLookup) {
        self.out.ticks += 1;
        if t.flags & STATUS_DEADLINE_MISS != 0 {
            let (cause, why) = self.miss_cause(t.seq, probe);
            self.out.deadline_misses_by_cause.add(cause, 1);
            self.last_why = why;
            self.event(t.seq, EventKind::Miss, cause, probe);
            let s = self.streak.get_or_insert(Streak {
                first: cause,
                counts: ByCause::default(),
            });
            s.counts.add(cause, 1);
        } else if let Some(s) = self.streak.take() {
            self.last_streak = Some(s.cause());
        }
        let inherited = self
            .streak
            .map(|s| s.cause())
            .or(self.last_streak)
            .unwrap_or(Cause::Unattributed);
        if t.flags & STATUS_BUDGET_VIOLATION != 0 {
            self.out.budget_violations_by_cause.add(inherited, 1);
            self.event(t.seq, EventKind::Budget, inherited, probe);
        }
        if t.flags & STATUS_SAFE_STATE != 0 {
            match self.out.safe_state_episodes.last_mut() {
                Some(e) if e.start_tick + e.ticks == t.seq => e.ticks += 1,
                _ => {
                    self.out.safe_state_episodes.push(CausedEpisode {
                        start_tick: t.seq,
                        ticks: 1,
                        cause: inherited,
                    });
                    self.event(t.seq, EventKind::Safe, inherited, probe);
                }
            }
            let cause = self
                .out
                .safe_state_episodes
                .last()
                .map_or(inherited, |e| e.cause);
            self.out.safe_state_ticks_by_cause.add(cause, 1);
        }
    }

    /// Queues an event of tick `j` with the evidence of its sensor tick.
    fn event(&mut self, j: u64, kind: EventKind, cause: Cause, probe: &impl ProbeLookup) {
        let w = j.checked_sub(self.flag_lag);
        let tw = w.and_then(|w| self.get(w)).filter(|t| t.scheduled_ns > 0);
        self.events.push(Event {
            tick: j,
            kind,
            cause,
            sensor_tick: w,
            plant_late_ns: tw.map(|t| t.publish_ns.saturating_sub(t.scheduled_ns)),
            probe_late_ns: w.and_then(|w| probe.lateness_ns(w)),
            controller_ns: tw
                .and_then(|t| t.command.map(|c| c.publish_ns.saturating_sub(t.publish_ns))),
            why: self.last_why.clone(),
        });
    }

    /// The events classified since the last call, in tick order.
    pub fn take_events(&mut self) -> Vec<Event> {
        std::mem::take(&mut self.events)
    }

    /// Classifies every tick still pending (their events are then in
    /// [`Attribution::take_events`]); [`Attribution::finish`] afterwards adds nothing.
    pub fn flush(&mut self, probe: &impl ProbeLookup) {
        self.classify_up_to(self.newest, probe);
    }

    /// The cause of a miss flagged at tick `j` (module docs, "Thresholds") and the
    /// kernel's evidence behind it.
    fn miss_cause(&mut self, j: u64, probe: &impl ProbeLookup) -> (Cause, Why) {
        let Some(w) = j.checked_sub(self.flag_lag) else {
            return (Cause::Unattributed, Why::default());
        };
        let Some(tw) = self.get(w).filter(|t| t.scheduled_ns > 0) else {
            return (Cause::Unattributed, Why::default());
        };
        let window = (self.delay + 1) * TICK_NS;
        let p = tw.publish_ns.saturating_sub(tw.scheduled_ns);
        if p.saturating_mul(2) > window {
            let late = self.plant_cause(w, probe);
            self.out.misses_without_probe += u64::from(late.no_probe);
            return (late.cause, late.why);
        }
        if self.remote_controller {
            return match tw.command {
                Some(c)
                    if c.publish_ns.saturating_sub(c.receive_ns).saturating_mul(2) > window - p =>
                {
                    (Cause::Controller, Why::default())
                }
                Some(_) => (Cause::Link, Why::default()),
                None if self.deaths.cover(w) => (Cause::RemoteMemberDied, Why::default()),
                None => (Cause::Link, Why::default()),
            };
        }
        match tw.command {
            None => self.unanswered_cause(&tw, probe),
            Some(c)
                if c.publish_ns.saturating_sub(tw.publish_ns).saturating_mul(2) > window - p =>
            {
                self.controller_cause(&tw, &c, probe)
            }
            Some(_) => (Cause::Loop, Why::default()),
        }
    }
}

mod death;
mod late;
mod markdown;

#[cfg(test)]
mod tests;
