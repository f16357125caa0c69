//! Live tuning from the bridge's side (issue 11, items 2–3): the client that asks a
//! running controller for a change ([`request`], `bridge set`, the TUI), the recorder of
//! every change the law made ([`LawEvents`]: `OUT/events.csv`, the current gains), the
//! metrics split at the changes ([`RunTuning`] with [`crate::segments`]) and schedules
//! written out of a session ([`schedule_of_events`], `bridge schedule`).
//!
//! The rules of a change (names, ranges, all or nothing) are `seat_controller::tuning`'s;
//! the wire is `seat_protocol::tuning`'s.

use crate::segments::{Segment, Segments};
use anyhow::Context;
use seat_controller::LawParams;
use seat_controller::tuning::wire::{applied_of, decode_request, encode_request, response_state};
pub use seat_controller::tuning::{
    Applied, ChangeError, Param, ParamChange, ParamValue, Schedule, TunedLaw,
};
use seat_protocol::names::{BadRunName, check_run_name, run_node, run_root_path};
use seat_protocol::tuning::{LawEvent, TUNE_REFUSED, TuneResponse, get_text, open_tune};
use serde_json::{Value, json};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// What became of one requested change.
#[derive(Debug, Clone, PartialEq)]
pub enum Outcome {
    /// In effect from tick `tick` on (u_tick is the first command computed with it).
    Applied {
        /// The stamped tick.
        tick: u64,
        /// Which parameter.
        param: Param,
        /// Before.
        old: ParamValue,
        /// After.
        new: ParamValue,
    },
    /// Not applied (the request is all or nothing: one refusal refuses all).
    Refused {
        /// Which parameter.
        param: Param,
        /// The value asked for.
        value: ParamValue,
        /// Why.
        reason: String,
    },
}

impl std::fmt::Display for Outcome {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Outcome::Applied {
                tick,
                param,
                old,
                new,
            } => write!(
                f,
                "{} {} -> {} at tick {tick} (t = {:.3} s)",
                param.short(),
                old.text(),
                new.text(),
                *tick as f64 / 1000.0
            ),
            Outcome::Refused {
                param,
                value,
                reason,
            } => write!(f, "{} = {}: refused: {reason}", param.short(), value.text()),
        }
    }
}

/// A tuning request that could not be made.
#[derive(Debug, thiserror::Error)]
pub enum TuneError {
    /// The run name cannot name a run.
    #[error(transparent)]
    RunName(#[from] BadRunName),
    /// A change is malformed or out of range (checked before anything is sent).
    #[error(transparent)]
    Change(#[from] ChangeError),
    /// No run of that name is going.
    #[error("no run '{run}' is running (no tuning service; is `bridge run --run {run}` going?)")]
    NoRun {
        /// Run name.
        run: String,
    },
    /// The controller did not answer in time (not started yet, stopped, or stalled).
    #[error("run '{run}': the controller did not answer within {waited_s:.1} s ({what})")]
    Timeout {
        /// Run name.
        run: String,
        /// How long, s.
        waited_s: f64,
        /// What was waited for.
        what: &'static str,
    },
    /// iceoryx2 failed.
    #[error("run '{run}': {what}: {message}")]
    Ipc {
        /// Run name.
        run: String,
        /// Which step.
        what: &'static str,
        /// The error.
        message: String,
    },
}

/// Parses `NAME=VALUE` arguments (`K1=0.6`, `k3=5`, `control=passive`; names K1 K2 K3
/// case-insensitive, acc_set, rel_vel_set, rel_disp_set, control, or the `[controller]`
/// keys) and checks each value's range. At least one.
pub fn parse_changes(args: &[String]) -> Result<Vec<ParamChange>, TuneError> {
    if args.is_empty() {
        return Err(ChangeError {
            name: "changes".into(),
            value: String::new(),
            allowed: "give at least one NAME=VALUE (K1, K2, K3, acc_set, rel_vel_set, rel_disp_set, control)".into(),
        }
        .into());
    }
    Ok(args
        .iter()
        .map(|a| ParamChange::parse(a))
        .collect::<Result<_, _>>()?)
}

/// Sends `changes` (all or nothing) from `source` to run `run`'s controller and waits up
/// to `timeout` for its answer: one [`Outcome`] per change. No change: only asks (see
/// [`current`]). Values are checked here first, and again by the controller.
pub fn request(
    run: &str,
    changes: &[ParamChange],
    source: &str,
    timeout: Duration,
) -> Result<Vec<Outcome>, TuneError> {
    let r = exchange(run, changes, source, timeout)?;
    Ok(outcomes(changes, &r))
}

/// The gains, set values and mode run `run`'s controller is using now (limits
/// `u_max_v`/`u_min_v` are not on the wire: the defaults are shown).
pub fn current(run: &str, timeout: Duration) -> Result<TunedLaw, TuneError> {
    let r = exchange(run, &[], "query", timeout)?;
    response_state(&r, LawParams::default()).ok_or_else(|| TuneError::Ipc {
        run: run.into(),
        what: "answer",
        message: "a parameter value out of its domain".into(),
    })
}

fn ipc<'a>(run: &'a str, what: &'static str) -> impl Fn(String) -> TuneError + 'a {
    move |message| TuneError::Ipc {
        run: run.into(),
        what,
        message,
    }
}

/// One request–response round trip.
fn exchange(
    run: &str,
    changes: &[ParamChange],
    source: &str,
    timeout: Duration,
) -> Result<TuneResponse, TuneError> {
    check_run_name(run)?;
    let req = encode_request(changes, source)?;
    // The controller checks again; this fails the same way before anything is sent.
    decode_request(&req).map_err(|(_, e)| e)?;
    // No namespace: no run. Checked first so that asking leaves nothing behind.
    if !Path::new(&run_root_path(run)).exists() {
        return Err(TuneError::NoRun { run: run.into() });
    }
    let node = run_node(run, "tune-client").map_err(|e| ipc(run, "node")(e.to_string()))?;
    let never = || false;
    let service = open_tune(&node, run, Duration::ZERO, &never).map_err(|e| match e {
        seat_protocol::tuning::TuneOpenError::NotThere { .. } => {
            TuneError::NoRun { run: run.into() }
        }
        other => ipc(run, "open")(other.to_string()),
    })?;
    let client = service
        .client_builder()
        .create()
        .map_err(|e| ipc(run, "client")(format!("{e:?}")))?;
    let start = Instant::now();
    let timed_out = |what| TuneError::Timeout {
        run: run.into(),
        waited_s: timeout.as_secs_f64(),
        what,
    };
    let pending = loop {
        let p = client
            .send_copy(req)
            .map_err(|e| ipc(run, "send")(format!("{e:?}")))?;
        if p.number_of_server_connections() > 0 {
            break p;
        }
        if start.elapsed() >= timeout {
            return Err(timed_out("no controller serving the tuning service"));
        }
        std::thread::sleep(Duration::from_millis(5));
    };
    loop {
        if let Some(r) = pending
            .receive()
            .map_err(|e| ipc(run, "receive")(format!("{e:?}")))?
        {
            return Ok(*r.payload());
        }
        if start.elapsed() >= timeout {
            return Err(timed_out("an answer; the run may not be ticking"));
        }
        std::thread::sleep(Duration::from_micros(500));
    }
}

fn outcomes(changes: &[ParamChange], r: &TuneResponse) -> Vec<Outcome> {
    let reason = get_text(&r.reason);
    changes
        .iter()
        .enumerate()
        .map(|(i, c)| {
            if r.status == TUNE_REFUSED {
                Outcome::Refused {
                    param: c.param,
                    value: c.value,
                    reason: if i == r.refused_index as usize {
                        reason.clone()
                    } else {
                        "not applied: another change of this request was refused (all or nothing)"
                            .into()
                    },
                }
            } else {
                let v = |x: f64| ParamValue::from_f64(c.param, x).unwrap_or(c.value);
                Outcome::Applied {
                    tick: r.tick,
                    param: c.param,
                    old: v(r.old[i]),
                    new: v(r.new[i]),
                }
            }
        })
        .collect()
}

/// One recorded change (a line of events.csv).
#[derive(Debug, Clone, PartialEq)]
pub struct Event {
    /// Tick from which it is in effect.
    pub tick: u64,
    /// What changed.
    pub applied: Applied,
    /// Who asked.
    pub source: String,
}

/// Header of events.csv.
pub const EVENTS_HEADER: &str = "tick,t_s,param,old,new,source";

/// Every change the law made in a run, as it happened: appended to `OUT/events.csv`
/// (flushed at each change) and kept for the report (one entry per change, not per tick);
/// [`LawEvents::current`] is the law in effect now.
pub struct LawEvents {
    law: TunedLaw,
    out: std::io::BufWriter<std::fs::File>,
    path: PathBuf,
    events: Vec<Event>,
}

impl LawEvents {
    /// Creates `dir/events.csv` (header only until a change) for a run starting with `law`.
    pub fn create(dir: &Path, law: TunedLaw) -> anyhow::Result<LawEvents> {
        let path = dir.join("events.csv");
        let f = std::fs::File::create(&path)
            .with_context(|| format!("{}: cannot create", path.display()))?;
        let mut out = std::io::BufWriter::new(f);
        writeln!(out, "{EVENTS_HEADER}")?;
        out.flush()?;
        Ok(LawEvents {
            law,
            out,
            path,
            events: Vec::new(),
        })
    }

    /// The parameters the law computes with now (passive: gains zero).
    pub fn current(&self) -> LawParams {
        self.law.effective()
    }

    /// The tuned state now (configured gains and the mode).
    pub fn state(&self) -> TunedLaw {
        self.law
    }

    /// Every change so far.
    pub fn events(&self) -> &[Event] {
        &self.events
    }

    /// Records changes made at `tick`.
    pub fn record(&mut self, tick: u64, done: &[Applied], source: &str) -> anyhow::Result<()> {
        for a in done {
            let change = ParamChange {
                param: a.param,
                value: a.new,
            };
            // The controller applied it: the same rule here cannot refuse it.
            let _ = self.law.apply(&[change]);
            let t_s = tick as f64 * (seat_protocol::TICK_NS as f64 * 1e-9);
            writeln!(
                self.out,
                "{tick},{t_s},{},{},{},{}",
                a.param.field(),
                a.old.text(),
                a.new.text(),
                source.replace([',', '\n'], " ")
            )
            .with_context(|| format!("{}: cannot write", self.path.display()))?;
            self.events.push(Event {
                tick,
                applied: *a,
                source: source.to_string(),
            });
        }
        self.out.flush()?;
        Ok(())
    }

    /// Records one announcement from the controller.
    pub fn record_wire(&mut self, e: &LawEvent) -> anyhow::Result<()> {
        match applied_of(e) {
            Some(a) => self.record(e.tick, &[a], &get_text(&e.source)),
            None => anyhow::bail!("law event with unknown parameter code {}", e.param),
        }
    }
}

/// The tuning side of a run's recording: the events and the per-segment metrics.
pub struct RunTuning {
    /// The changes and the law in effect.
    pub events: LawEvents,
    segments: Segments,
    seen: usize,
    /// Announcements lost (a gap in `seq`: the law-event buffer overflowed).
    pub seq: seat_protocol::tuning::LawEventSeq,
}

impl RunTuning {
    /// For a run writing into `dir`, starting with `law`; `settle_s` as the run metrics.
    pub fn new(dir: &Path, law: TunedLaw, settle_s: f64) -> anyhow::Result<RunTuning> {
        Ok(RunTuning {
            events: LawEvents::create(dir, law)?,
            segments: Segments::new(settle_s, law),
            seen: 0,
            seq: Default::default(),
        })
    }

    /// Takes the controller's announcements (call before handing on the rows of this
    /// poll: the controller announces a change before it publishes that tick's command).
    pub fn poll(&mut self, svc: &crate::services::RunServices) -> anyhow::Result<()> {
        let mut got = Vec::new();
        svc.drain_law_events(|e, pid| got.push((e, pid)))?;
        for (e, pid) in &got {
            self.seq.take(e.seq, *pid);
            self.events.record_wire(e)?;
        }
        self.mark();
        Ok(())
    }

    /// Records changes made in process (`seat simulate`) at `tick`.
    pub fn record(&mut self, tick: u64, done: &[Applied], source: &str) -> anyhow::Result<()> {
        self.events.record(tick, done, source)?;
        self.mark();
        Ok(())
    }

    fn mark(&mut self) {
        let evs = self.events.events();
        let mut law = self.segments.law_after_marks();
        for e in &evs[self.seen..] {
            let _ = law.apply(&[ParamChange {
                param: e.applied.param,
                value: e.applied.new,
            }]);
            self.segments.split_at(e.tick, law);
        }
        self.seen = evs.len();
    }

    /// Takes the next recorded row.
    pub fn row(&mut self, r: &crate::record::Row) {
        self.segments.push(r);
    }

    /// Adds the events and the segments to the report (report.json `events`, `segments`;
    /// report.md a section) and writes `dir/schedule.toml` when anything changed.
    pub fn into_report(self, report: &mut crate::report::Report, dir: &Path) -> anyhow::Result<()> {
        let segs = self.segments.finish();
        let evs = self.events.events().to_vec();
        report.extra.insert("events".into(), events_json(&evs));
        report.extra.insert(
            "segments".into(),
            Value::Array(segs.iter().map(Segment::to_json).collect()),
        );
        report.md_sections.push(markdown(&evs, &segs));
        if !evs.is_empty() {
            let path = dir.join("schedule.toml");
            std::fs::write(&path, schedule_toml(&evs)?)
                .with_context(|| format!("{}: cannot write", path.display()))?;
        }
        Ok(())
    }
}

fn events_json(evs: &[Event]) -> Value {
    Value::Array(
        evs.iter()
            .map(|e| {
                json!({
                    "tick": e.tick,
                    "t_s": e.tick as f64 / 1000.0,
                    "param": e.applied.param.field(),
                    "old": e.applied.old.text(),
                    "new": e.applied.new.text(),
                    "source": e.source,
                })
            })
            .collect(),
    )
}

fn markdown(evs: &[Event], segs: &[Segment]) -> String {
    let mut s = String::from("## Changes of the law (events.csv)\n\n");
    if evs.is_empty() {
        s.push_str("None: the law ran with its configured parameters throughout.\n");
    } else {
        s.push_str(
            "| tick | t (s) | parameter | old | new | source |\n|---|---|---|---|---|---|\n",
        );
        for e in evs {
            s.push_str(&format!(
                "| {} | {:.3} | {} | {} | {} | {} |\n",
                e.tick,
                e.tick as f64 / 1000.0,
                e.applied.param.short(),
                e.applied.old.text(),
                e.applied.new.text(),
                e.source
            ));
        }
        s.push_str("\nThe session as a schedule: `schedule.toml` (replay with `--schedule`).\n");
    }
    s.push_str("\n### Per segment (split at the changes)\n\n");
    s.push_str(&crate::segments::markdown_table(segs));
    s
}

/// The changes as a schedule file (`[[change]]` per tick; replays with `--schedule`).
fn schedule_toml(evs: &[Event]) -> anyhow::Result<String> {
    let mut steps: Vec<(u64, Vec<ParamChange>)> = Vec::new();
    for e in evs {
        let c = ParamChange {
            param: e.applied.param,
            value: e.applied.new,
        };
        match steps.last_mut() {
            Some((k, cs)) if *k == e.tick => cs.push(c),
            _ => steps.push((e.tick, vec![c])),
        }
    }
    let doc = Schedule { steps }.to_doc();
    Ok(format!(
        "# Changes of a run, as a schedule: `--schedule FILE` replays them at the same ticks.\n{}",
        toml::to_string(&doc).context("schedule: cannot serialise")?
    ))
}

/// A run's events.csv as a schedule file (`bridge schedule OUT/events.csv > s.toml`).
pub fn schedule_of_events(csv_text: &str, origin: &str) -> anyhow::Result<String> {
    let mut evs = Vec::new();
    for (i, line) in csv_text.lines().enumerate().skip(1) {
        let bad = || {
            anyhow::anyhow!(
                "{origin} line {}: expected {EVENTS_HEADER}, found `{line}`",
                i + 1
            )
        };
        let f: Vec<&str> = line.split(',').collect();
        if f.len() < 6 {
            return Err(bad());
        }
        let tick: u64 = f[0].parse().map_err(|_| bad())?;
        let change = ParamChange::parse(&format!("{}={}", f[2], f[4]))
            .map_err(|e| anyhow::anyhow!("{origin} line {}: {e}", i + 1))?;
        evs.push(Event {
            tick,
            applied: Applied {
                param: change.param,
                old: change.value,
                new: change.value,
            },
            source: f[5].to_string(),
        });
    }
    schedule_toml(&evs)
}

/// Reads and validates a `--schedule` file for a run of ticks 0..=`n_ticks`.
pub fn read_schedule(path: &Path, n_ticks: u64) -> anyhow::Result<Schedule> {
    let origin = format!("--schedule {}", path.display());
    let text =
        seat_protocol::files::read_config_file("--schedule", path).map_err(anyhow::Error::msg)?;
    Ok(Schedule::from_toml_str(&text, n_ticks, &origin)?)
}

/// `bridge set RUN NAME=VALUE…`.
#[derive(Debug, Clone, clap::Args)]
pub struct SetArgs {
    /// The run (its `--run` name).
    pub run: String,
    /// Changes, all or nothing: K1=…, K2=…, K3=… (case-insensitive), acc_set=…,
    /// rel_vel_set=…, rel_disp_set=…, control=active|passive.
    #[arg(required = true)]
    pub changes: Vec<String>,
    /// Who asks, as events.csv records it.
    #[arg(long, default_value = "bridge set")]
    pub source: String,
    /// How long to wait for the controller's answer, s.
    #[arg(long, default_value_t = 3.0)]
    pub timeout_s: f64,
}

/// Runs `bridge set`: prints each outcome; returns the exit code (0 applied, 1 refused by
/// the controller, 2 bad input or no run).
pub fn set(a: &SetArgs) -> i32 {
    let timeout = match seat_protocol::config::check_connect_timeout("--timeout-s", a.timeout_s) {
        Ok(t) => t,
        Err(e) => {
            eprintln!("bridge: error: {e}");
            return 2;
        }
    };
    let changes = match parse_changes(&a.changes) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("bridge: error: {e}");
            return 2;
        }
    };
    match request(&a.run, &changes, &a.source, timeout) {
        Ok(outs) => {
            for o in &outs {
                println!("{o}");
            }
            if outs.iter().any(|o| matches!(o, Outcome::Refused { .. })) {
                1
            } else {
                0
            }
        }
        Err(e) => {
            eprintln!("bridge: error: {e}");
            2
        }
    }
}

/// `bridge schedule EVENTS_CSV`.
#[derive(Debug, Clone, clap::Args)]
pub struct ScheduleArgs {
    /// A run's events.csv.
    pub events: PathBuf,
}

/// Runs `bridge schedule`: prints the schedule file of a run's changes.
pub fn schedule(a: &ScheduleArgs) -> anyhow::Result<()> {
    let origin = a.events.display().to_string();
    let text =
        seat_protocol::files::read_config_file("EVENTS", &a.events).map_err(anyhow::Error::msg)?;
    print!("{}", schedule_of_events(&text, &origin)?);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn events_csv_becomes_a_schedule_that_validates() {
        let csv = format!(
            "{EVENTS_HEADER}\n1500,1.5,k1_v_s2_m,0.4,0.6,bridge set\n1500,1.5,k3_v_m,4.444,5,bridge set\n2000,2,control,active,passive,tui\n"
        );
        let text = schedule_of_events(&csv, "events.csv").unwrap();
        let s = Schedule::from_toml_str(&text, 3000, "x").unwrap();
        assert_eq!(s.steps.len(), 2);
        assert_eq!(s.steps[0].0, 1500);
        assert_eq!(s.steps[0].1.len(), 2);
        assert_eq!(s.steps[1].0, 2000);
        assert!(schedule_of_events("h\n12,x\n", "e").is_err());
    }

    #[test]
    fn bad_values_and_missing_runs_fail_before_sending() {
        let e = parse_changes(&["K1=500".to_string()]).unwrap_err();
        assert!(
            e.to_string().starts_with("K1 = 500: must be in [0, 100]"),
            "{e}"
        );
        let e = request("no-such-run-x9", &[], "t", Duration::from_millis(10)).unwrap_err();
        assert!(matches!(e, TuneError::NoRun { .. }), "{e}");
        assert!(!Path::new(&run_root_path("no-such-run-x9")).exists());
    }
}
