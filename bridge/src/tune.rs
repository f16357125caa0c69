//! Live tuning from the bridge's side (issue 11, items 2–3): the client that asks a
//! running controller for a change ([`request`], `bridge set`, the TUI's [`tune_line`]),
//! the run's law events taken from their service ([`poll`]) and `bridge schedule`. What
//! the law did in a run (events.csv, the segments, schedules) is [`seat_run::law_events`].
//!
//! The rules of a change (names, ranges, all or nothing) are `seat_controller::tuning`'s;
//! the wire is `seat_protocol::tuning`'s.

use seat_controller::LawParams;
use seat_controller::tuning::wire::{decode_request, encode_request, response_state};
pub use seat_controller::tuning::{
    Applied, ChangeError, Param, ParamChange, ParamValue, Schedule, TunedLaw,
};
use seat_protocol::names::{BadRunName, check_run_name, run_node, run_root_path};
use seat_protocol::tuning::{TUNE_REFUSED, TUNE_UNANSWERED, TuneResponse, get_text, open_tune};
use seat_run::law_events::{RunTuning, schedule_of_events};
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
    /// The run's namespace is another account's (`seat_protocol::owner::not_yours`).
    #[error(transparent)]
    NotYours(#[from] seat_protocol::owner::NotYours),
    /// A flag's value is not allowed (the line names it, the value and what is).
    #[error("{0}")]
    Input(String),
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
    /// The controller is on another host and did not answer across the link in time:
    /// the tunnel answered in its place (`seat-tunnel`'s relay, `TUNE_UNANSWERED`).
    #[error("run '{run}': no answer from the controller across the link: {reason}")]
    Unanswered {
        /// Run name.
        run: String,
        /// Why, as the tunnel said it.
        reason: String,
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

/// `bridge set`'s checks of a request before it is sent: who asks (`--source`, as
/// events.csv records it) and the changes ([`parse_changes`]). The Python package's
/// `Rig.set` makes the same.
pub fn checked_changes(source: &str, args: &[String]) -> Result<Vec<ParamChange>, TuneError> {
    check_source(source)?;
    parse_changes(args)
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
    not_yours(run)?;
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
            let r = *r.payload();
            if r.status == TUNE_UNANSWERED {
                return Err(TuneError::Unanswered {
                    run: run.into(),
                    reason: get_text(&r.reason),
                });
            }
            return Ok(r);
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

/// Takes the controller's announcements from the run's law-event service into `t` (call
/// before handing on the rows of this poll: the controller announces a change before it
/// publishes that tick's command).
pub fn poll(t: &mut RunTuning, svc: &crate::services::RunServices) -> anyhow::Result<()> {
    let mut got = Vec::new();
    svc.drain_law_events(|e, pid| got.push((e, pid)))?;
    t.take(&got)
}

/// Sends one tuning line (`K1=0.6 K3=5`, all or nothing) to the run's controller
/// through [`request`] (source "tui") and says what became of it, in one line: each
/// change applied at its stamped tick, or refused with the reason (the live view's
/// tuning line, given to it by `bridge watch` and `bridge run --tui`).
pub fn tune_line(run: &str, line: &str) -> String {
    let args: Vec<String> = line.split_whitespace().map(str::to_string).collect();
    let changes = match parse_changes(&args) {
        Ok(c) => c,
        Err(e) => return format!("not sent: {e}"),
    };
    match request(run, &changes, "tui", TUNE_TIMEOUT) {
        Ok(outcomes) => outcomes
            .iter()
            .map(ToString::to_string)
            .collect::<Vec<_>>()
            .join("; "),
        Err(e) => format!("not applied: {e}"),
    }
}

/// How long the view waits for the controller's answer to a tuning line (the view is
/// frozen meanwhile; the answer normally takes a few ticks).
const TUNE_TIMEOUT: Duration = Duration::from_secs(2);

mod checks;
use checks::check_source;
pub use checks::not_yours;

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
/// the controller, 2 bad input, no run, or no answer — across a link too).
pub fn set(a: &SetArgs) -> i32 {
    let timeout = match seat_protocol::config::check_connect_timeout("--timeout-s", a.timeout_s) {
        Ok(t) => t,
        Err(e) => {
            eprintln!("bridge: error: {e}");
            return 2;
        }
    };
    let changes = match checked_changes(&a.source, &a.changes) {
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
