//! The fault watch: reads every recorded row and every process exit, keeps the run's
//! fault list and decides when the run is cut short (a numerical fault, a stalled
//! excitation, a process that ended, a signal, a silence), whether it is degraded, and
//! the exit code ([`EXIT_CODES`], the table README and `bridge --help` show).

use crate::roster::Exit;
use seat_plant::tick::CommandLimits;
use seat_protocol::cli::RunExit;
use seat_protocol::config::{Mode, RunSection};
use seat_protocol::ports::Role;
use seat_protocol::*;
use seat_run::record::Row;
use std::time::Duration;

/// The exit-code table (`bridge --help`, README "Safety: who may command the valves").
pub const EXIT_CODES: &str = "Exit codes of `bridge run` (report.json says the same in cut_short_reason, degraded_reasons and faults):
  0  clean: the run went to its end; nothing degraded
  1  cut short: a signal, a member that ended (plant; any member in lockstep), a stalled excitation, no samples
  2  bad input or could not start (one line names the flag/field/path); nothing was run
  3  numerical fault in the plant: integration stopped, valves safe
  4  degraded: the run went to its end (or to the end of the replay data) but the valves were
     not always under the run's controller: safe-state ticks the rig caused (those the host's
     stalls caused are reported, not failed; --strict-safe-state fails them too), commands
     refused as not finite or outside [u_min, u_max] (Eq 11), commands from a publisher that
     is not the run's controller, the controller lost and not replaced, or the replay data
     ended before the run; or the record is not the run's alone: floor samples, telemetry or
     law events offered by a publisher that is not the run's excitation, plant or controller
     (refused), law events lost before the bridge read them (events.csv incomplete)
  5  recorded, but the run folder could not be moved into place as --out: the message names
     the staging folder that holds the complete run (its report.json has the run's own code)
  When several apply: 5, then 2, then 3, then 1, then 4.";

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
    /// Faults, one line each, in the order seen (`tick K: …`); written here only.
    faults: Vec<String>,
    /// Why the run ended early (None: it ran to its end); the first reason wins.
    cut_short: Option<String>,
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
    /// The run's command range, to name why a recorded command was refused.
    limits: Option<CommandLimits>,
    /// Recorded commands outside the range (the plant refused them).
    pub commands_refused: u64,
    /// Ticks the plant flagged as driven by a refused command (valves safe).
    pub refused_ticks: u64,
    /// Ticks the plant flagged with commands refused from a foreign publisher.
    pub foreign_ticks: u64,
    /// Ticks the plant flagged with floor samples refused from a foreign publisher.
    pub foreign_floor_ticks: u64,
    /// Commands the controller flagged: sensor samples refused from a foreign publisher.
    pub foreign_sensors_ticks: u64,
    /// Samples from publishers that are not their stream's rightful one (the bridge's
    /// count) and their pids.
    pub foreign: crate::services::ForeignSamples,
    /// Law events lost before the bridge read them (a gap in their `seq`).
    pub events_lost: u64,
    /// The controller ended and was not replaced (real time goes on passively).
    pub controller_lost: Option<String>,
    /// The plant's recorded data ended after this tick.
    pub end_of_data: Option<i64>,
    /// Of [`Self::safe_ticks`], those the attribution gives to the host (its stalls):
    /// reported, not degrading the run unless [`Self::strict_safe_state`].
    pub machine_safe_ticks: u64,
    /// Safe-state episodes the attribution gives to the host.
    pub machine_safe_episodes: u64,
    /// `[run] strict_safe_state`: every safe-state tick degrades the run.
    pub strict_safe_state: bool,
}

/// What the fault watch judged of an ended run: report.json's faults, cut-short reason,
/// degraded reasons and notices, the exit code, and the lines stderr prints.
#[derive(Debug, Clone, PartialEq)]
pub struct Verdict {
    /// The faults, in the order seen.
    pub faults: Vec<String>,
    /// Why the run was cut short (None: it ran to its end).
    pub cut_short: Option<String>,
    /// Why the run is degraded (empty: it is not).
    pub degraded_reasons: Vec<String>,
    /// What the machine did without degrading the run.
    pub notices: Vec<String>,
    /// The exit code ([`EXIT_CODES`]).
    pub exit: RunExit,
    /// The outcome for stderr, one line each ([`FaultWatch::outcome_lines`]).
    pub lines: Vec<String>,
}

impl FaultWatch {
    /// A watch with the run's underrun limit, for a run that went at `t0_ns`.
    pub fn new(run: &RunSection, t0_ns: u64) -> Self {
        FaultWatch {
            underrun_limit: run.underrun_limit_ticks,
            strict_safe_state: run.strict_safe_state,
            t0_ns,
            ..FaultWatch::default()
        }
    }

    /// Names a refused command with the run's range (Eq 11).
    pub fn with_limits(mut self, limits: CommandLimits) -> Self {
        self.limits = Some(limits);
        self
    }

    fn cut(&mut self, reason: String) {
        if self.cut_short.is_none() {
            self.cut_short = Some(reason);
        }
    }

    /// Why the run ended early (None: not cut short).
    pub fn cut_short(&self) -> Option<&str> {
        self.cut_short.as_deref()
    }

    /// True when the run has been cut short.
    pub fn is_cut_short(&self) -> bool {
        self.cut_short.is_some()
    }

    /// The faults so far, one line each.
    pub fn faults(&self) -> &[String] {
        &self.faults
    }

    /// A line for the fault list that does not end the run (an injected fault's action,
    /// samples.parquet not written).
    pub fn note(&mut self, line: String) {
        self.faults.push(line);
    }

    /// samples.csv's recorder stopped (`why`: the write error with its path), after the
    /// row of tick `seq` (None: after the run): the run is cut short, unless it already was.
    pub fn recording_stopped(&mut self, seq: Option<u64>, why: &str) {
        if self.cut_short.is_some() {
            return;
        }
        self.faults.push(match seq {
            Some(k) => format!("tick {k}: recording stopped: {why}"),
            None => format!("recording stopped: {why}"),
        });
        self.cut(format!("recording stopped: {why}"));
    }

    /// The judgement of the ended run, once its attribution is known (the machine's share
    /// of the safe state, [`FaultWatch::machine_share`], is taken first).
    pub fn verdict(mut self, a: Option<&crate::attribution::AttributionReport>) -> Verdict {
        self.machine_share(a);
        Verdict {
            degraded_reasons: self.degraded_reasons(),
            notices: self.notices(),
            lines: self.outcome_lines(),
            exit: self.exit_code(),
            faults: self.faults,
            cut_short: self.cut_short,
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
        self.commands(r);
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

    /// The command side of a row: refused commands and foreign publishers.
    fn commands(&mut self, r: &Row) {
        let t = &r.telemetry;
        if t.flags & STATUS_COMMAND_REFUSED != 0 {
            self.refused_ticks += 1;
        }
        if t.flags & STATUS_FOREIGN_COMMAND != 0 {
            self.foreign_ticks += 1;
        }
        if t.flags & STATUS_FOREIGN_FLOOR != 0 {
            self.foreign_floor_ticks += 1;
        }
        if r.command.flags & STATUS_FOREIGN_SENSORS != 0 {
            self.foreign_sensors_ticks += 1;
        }
        let Some(limits) = self.limits else { return };
        if let Err(why) = limits.check(&r.command) {
            self.commands_refused += 1;
            if self.commands_refused <= 5 {
                self.faults.push(format!(
                    "tick {}: command u_{} refused by the plant, valves safe for its step: {why}",
                    t.seq, r.command.seq
                ));
            }
        }
    }

    /// The run has ended: `foreign` is the bridge's count of samples from publishers
    /// that are not their stream's rightful one, `events_lost` the law events that never
    /// reached it; adds the summary fault lines.
    pub fn finish(&mut self, foreign: crate::services::ForeignSamples, events_lost: u64) {
        self.foreign = foreign;
        self.events_lost = events_lost;
        if self.commands_refused > 5 {
            self.faults.push(format!(
                "{} commands refused in all (out of range or not finite; first 5 above)",
                self.commands_refused
            ));
        }
        let f = &self.foreign;
        let lines = [
            (
                "foreign_publisher",
                "commands",
                "controller",
                &f.command,
                self.foreign_ticks,
            ),
            (
                "foreign_floor",
                "floor samples",
                "excitation",
                &f.floor,
                self.foreign_floor_ticks,
            ),
            (
                "foreign_telemetry",
                "telemetry samples",
                "plant",
                &f.telemetry,
                0,
            ),
            ("foreign_law_events", "law events", "controller", &f.law, 0),
        ];
        let mut out = Vec::new();
        for (kind, what, member, (n, pids), ticks) in lines {
            if *n == 0 && ticks == 0 {
                continue;
            }
            let pids: Vec<String> = pids
                .iter()
                .map(|p| p.map_or("gone".into(), |p| p.to_string()))
                .collect();
            let flagged = match kind {
                "foreign_publisher" | "foreign_floor" => {
                    format!("; the plant flagged {ticks} ticks")
                }
                _ => String::new(),
            };
            out.push(format!(
                "{kind}: {n} {what} from publishers that are not the run's {member} (pids [{}]) refused{flagged}",
                pids.join(", ")
            ));
        }
        self.faults.extend(out);
        if self.foreign_sensors_ticks > 0 {
            self.faults.push(format!(
                "foreign_sensors: the controller refused sensor samples from publishers that are not the run's plant (not answered; pids on its stderr) before {} commands",
                self.foreign_sensors_ticks
            ));
        }
        if events_lost > 0 {
            self.faults.push(format!(
                "events_lost: {events_lost} law events announced by the controller never reached the bridge; events.csv, segments and schedule.toml miss them"
            ));
        }
    }

    /// Why the run is degraded (empty: it is not), one `kind: detail` line each.
    pub fn degraded_reasons(&self) -> Vec<String> {
        let mut r = Vec::new();
        let counted = if self.strict_safe_state {
            self.safe_ticks
        } else {
            self.safe_ticks.saturating_sub(self.machine_safe_ticks)
        };
        if counted > 0 {
            r.push(match (self.strict_safe_state, self.machine_safe_ticks) {
                (true, m) if m > 0 => format!(
                    "safe_state: {} ticks with the valves held closed ({m} of them the \
                     machine's; counted by [run] strict_safe_state)",
                    self.safe_ticks
                ),
                _ => format!(
                    "safe_state: {counted} ticks with the valves held closed, caused by the rig"
                ),
            });
        }
        if self.commands_refused > 0 || self.refused_ticks > 0 {
            r.push(format!(
                "command_refused: {} commands not finite or outside [u_min, u_max] (Eq 11), {} steps safe",
                self.commands_refused, self.refused_ticks
            ));
        }
        let f = &self.foreign;
        if f.command.0 > 0 || self.foreign_ticks > 0 {
            r.push(format!(
                "foreign_publisher: {} commands from another publisher than the run's controller",
                f.command.0
            ));
        }
        if f.floor.0 > 0 || self.foreign_floor_ticks > 0 {
            r.push(format!(
                "foreign_floor: {} floor samples from another publisher than the run's excitation (refused)",
                f.floor.0
            ));
        }
        if self.foreign_sensors_ticks > 0 {
            r.push(format!(
                "foreign_sensors: the controller flagged {} commands after refusing sensor samples from another publisher than the run's plant",
                self.foreign_sensors_ticks
            ));
        }
        if f.telemetry.0 > 0 || f.law.0 > 0 {
            r.push(format!(
                "foreign_record: {} telemetry samples and {} law events from another publisher than the run's plant / controller (not recorded)",
                f.telemetry.0, f.law.0
            ));
        }
        if self.events_lost > 0 {
            r.push(format!(
                "events_lost: {} law events lost; events.csv is incomplete",
                self.events_lost
            ));
        }
        if let Some(what) = &self.controller_lost {
            r.push(format!("controller_lost: {what}; not replaced"));
        }
        if let Some(k) = self.end_of_data {
            r.push(format!(
                "end_of_replay_data: the recorded data ended after tick {k}"
            ));
        }
        r
    }

    /// What the machine did to the run without degrading it: safe-state ticks its stalls
    /// caused (the attribution's cause `host`), when not counted as degraded. One line
    /// (report.json `notices`, report.md's outcome, stderr).
    pub fn notices(&self) -> Vec<String> {
        if self.machine_safe_ticks == 0 || self.strict_safe_state {
            return Vec::new();
        }
        vec![format!(
            "the machine held the loop: {} safe-state ticks in {} episodes caused by the \
             machine (causes host, host_steal, host_other_process in safe_state_episodes), \
             not by the rig; not counted as degraded (--strict-safe-state counts them)",
            self.machine_safe_ticks, self.machine_safe_episodes
        )]
    }

    /// The run's outcome for stderr, one line each: cut short, degraded, the notices.
    pub fn outcome_lines(&self) -> Vec<String> {
        let mut lines = Vec::new();
        if let Some(reason) = &self.cut_short {
            lines.push(format!("run cut short: {reason}"));
        }
        let degraded = self.degraded_reasons();
        if !degraded.is_empty() {
            lines.push(format!("run degraded: {}", degraded.join("; ")));
        }
        lines.extend(self.notices().into_iter().map(|n| format!("note: {n}")));
        lines
    }

    /// Takes the machine's share of the safe state from the run's attribution.
    fn machine_share(&mut self, a: Option<&crate::attribution::AttributionReport>) {
        let Some(a) = a else { return };
        self.machine_safe_ticks = a.safe_state_ticks_by_cause.machine();
        self.machine_safe_episodes = a
            .safe_state_episodes
            .iter()
            .filter(|e| e.cause.is_machine())
            .count() as u64;
    }

    /// The exit code of the run (the table of [`EXIT_CODES`]).
    pub fn exit_code(&self) -> RunExit {
        if self.numeric_seen {
            RunExit::NumericFault
        } else if self.cut_short.is_some() && self.end_of_data.is_none() {
            RunExit::CutShort
        } else if !self.degraded_reasons().is_empty() {
            RunExit::Degraded
        } else {
            RunExit::Clean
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
        let end_of_data = crate::sys::MemberExit::Exited(seat_plant::rig::EXIT_END_OF_DATA);
        if x.role == Role::Plant && x.status == end_of_data {
            self.end_of_data = Some(tick);
            self.faults.push(format!(
                "tick {tick}: end of the replay data: the plant's recording is shorter than the run"
            ));
            self.cut(format!("end of the replay data after tick {tick}"));
            return OnExit::Stop;
        }
        if x.role == Role::Controller && run.restart_controller && restarts_left && !x.attached {
            OnExit::Restart
        } else if x.role == Role::Plant || run.mode == Mode::Lockstep {
            self.cut(what);
            OnExit::Stop
        } else {
            if x.role == Role::Controller {
                self.controller_lost = Some(what);
            }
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

#[cfg(test)]
mod tests {
    use super::*;

    fn watch(safe: u64, machine: u64, strict: bool) -> FaultWatch {
        FaultWatch {
            safe_ticks: safe,
            machine_safe_ticks: machine,
            machine_safe_episodes: u64::from(machine > 0),
            strict_safe_state: strict,
            ..FaultWatch::default()
        }
    }

    #[test]
    fn the_machines_safe_state_is_a_note_not_a_failure() {
        let w = watch(3, 3, false);
        assert_eq!(w.exit_code(), RunExit::Clean);
        assert!(w.degraded_reasons().is_empty());
        let n = w.notices();
        assert_eq!(n.len(), 1);
        assert!(n[0].contains("3 safe-state ticks in 1 episodes"), "{n:?}");
    }

    #[test]
    fn the_rigs_safe_state_degrades() {
        let w = watch(5, 2, false);
        assert_eq!(w.exit_code(), RunExit::Degraded);
        let r = w.degraded_reasons();
        assert!(
            r[0].contains("3 ticks") && r[0].contains("caused by the rig"),
            "{r:?}"
        );
        assert_eq!(watch(4, 0, false).exit_code(), RunExit::Degraded);
        assert_eq!(watch(0, 0, false).exit_code(), RunExit::Clean);
    }

    #[test]
    fn strict_counts_every_safe_tick() {
        let w = watch(3, 3, true);
        assert_eq!(w.exit_code(), RunExit::Degraded);
        assert!(w.notices().is_empty());
        let r = w.degraded_reasons();
        assert!(r[0].contains("3 of them the machine's"), "{r:?}");
    }
}
