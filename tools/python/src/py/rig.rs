//! A running rig from Python: its live status read through the viewer's read-only
//! subscriber (`seat_view::source::StatusSource`, what `bridge watch` reads) and live
//! changes of the law through the tuning client (`seat_bridge::tune`, what `bridge set`
//! sends). Starting and stopping `bridge run` itself is the Python half's (a process).

use super::{TuneRefused, text_of};
use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use seat_bridge::tune::{Outcome, checked_changes, request};
use seat_protocol::live::{LivePhase, LiveStatus};
use seat_view::source::{Polled, StatusSource};
use std::time::{Duration, Instant};

/// Run `run`'s live status, read-only (a viewer: it never touches the run).
#[pyclass(unsendable, module = "seat_hil._native")]
pub struct StatusReader {
    source: StatusSource,
    last: Option<LiveStatus>,
    state: String,
}

#[pymethods]
impl StatusReader {
    #[new]
    fn new(run: &str) -> PyResult<StatusReader> {
        let source = StatusSource::new(run)
            .map_err(|e| PyValueError::new_err(format!("bridge: error: {e:#}")))?;
        Ok(StatusReader {
            source,
            last: None,
            state: "waiting".into(),
        })
    }

    /// Takes every status waiting, up to `timeout_s` for a first one; returns the feed's
    /// state (`waiting`, `attached`, or why it ended) and the newest status as a dict
    /// (None before the first).
    fn poll<'py>(
        &mut self,
        py: Python<'py>,
        timeout_s: f64,
    ) -> PyResult<(String, Option<Bound<'py, PyDict>>)> {
        let until = Instant::now() + Duration::from_secs_f64(timeout_s.clamp(0.0, 3600.0));
        loop {
            let mut got = false;
            let polled = self
                .source
                .poll(|s| {
                    self.last = Some(*s);
                    got = true;
                })
                .map_err(|e| PyRuntimeError::new_err(format!("bridge: error: {e:#}")))?;
            let ended = !matches!(polled, Polled::Waiting | Polled::Attached);
            self.state = match polled {
                Polled::Waiting => "waiting".into(),
                Polled::Attached => "attached".into(),
                Polled::Ended(why) => why,
            };
            if got || ended || Instant::now() >= until {
                break;
            }
            py.check_signals()?;
            py.detach(|| std::thread::sleep(Duration::from_millis(20)));
        }
        let status = self.last.as_ref().map(|s| status_dict(py, s)).transpose()?;
        Ok((self.state.clone(), status))
    }
}

/// A status as a dict: units in the keys, as report.json names them.
fn status_dict<'py>(py: Python<'py>, s: &LiveStatus) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    let phase = match s.live_phase() {
        Some(LivePhase::Connect) => "connect",
        Some(LivePhase::Run) => "run",
        Some(LivePhase::Ended) => "ended",
        None => "unknown",
    };
    d.set_item("phase", phase)?;
    d.set_item("frame", s.frame)?;
    d.set_item("ticks", s.ticks)?;
    d.set_item("n_ticks", s.n_ticks)?;
    d.set_item("t_s", s.ticks as f64 / seat_protocol::clock::FS_HZ)?;
    d.set_item("elapsed_s", s.elapsed_s)?;
    d.set_item("mode", if s.mode == 1 { "realtime" } else { "lockstep" })?;
    d.set_item("window_s", s.window_s)?;
    d.set_item("seat_window", s.seat_window)?;
    d.set_item("travel_window_mm", s.travel_window_mm)?;
    d.set_item("seat_run", s.seat_run)?;
    d.set_item("travel_run_mm", s.travel_run_mm)?;
    d.set_item("misses", s.misses)?;
    d.set_item("budget_violations", s.budget_violations)?;
    d.set_item("safe_ticks", s.safe_ticks)?;
    d.set_item("underruns", s.underruns)?;
    let end = s.cut_short.iter().position(|&b| b == 0).unwrap_or(128);
    d.set_item(
        "cut_short",
        String::from_utf8_lossy(&s.cut_short[..end]).into_owned(),
    )?;
    d.set_item("law", law_dict(py, s)?)?;
    Ok(d)
}

/// The law in force, as `bridge set` names its parameters.
fn law_dict<'py>(py: Python<'py>, s: &LiveStatus) -> PyResult<Bound<'py, PyDict>> {
    let (live, g) = (&s.gains, &s.gains.gains);
    let d = PyDict::new(py);
    d.set_item("K1", g.k1_v_s2_m)?;
    d.set_item("K2", g.k2_v_s_m)?;
    d.set_item("K3", g.k3_v_m)?;
    d.set_item("acc_set", g.acc_set_m_s2)?;
    d.set_item("rel_vel_set", g.rel_vel_set_m_s)?;
    d.set_item("rel_disp_set", g.rel_disp_set_m)?;
    d.set_item(
        "control",
        if live.active == 1 {
            "active"
        } else {
            "passive"
        },
    )?;
    d.set_item("changes", live.changes)?;
    d.set_item("changed_at_tick", live.changed_at_tick)?;
    Ok(d)
}

/// `bridge set RUN NAME=VALUE…` from keywords (`K1=0.6`, `control="passive"`), all or
/// nothing: the stamped tick each change is in effect from (u_tick is the first command
/// computed with it), one `(name, tick)` per change. A malformed or out-of-range value
/// raises `ValueError` with `bridge set`'s line; a refusal by the controller raises
/// `TuneRefused` with its reason.
#[pyfunction]
#[pyo3(signature = (run, source, timeout_s, **changes))]
pub fn tune(
    py: Python<'_>,
    run: &str,
    source: &str,
    timeout_s: f64,
    changes: Option<&Bound<'_, PyDict>>,
) -> PyResult<Vec<(String, u64)>> {
    let mut args = Vec::new();
    for (k, v) in changes.into_iter().flat_map(|d| d.iter()) {
        args.push(format!("{}={}", k.extract::<String>()?, text_of(&v)?));
    }
    let bad = |e: &dyn std::fmt::Display| PyValueError::new_err(format!("bridge: error: {e}"));
    let timeout = seat_protocol::config::check_connect_timeout("timeout_s", timeout_s)
        .map_err(|e| bad(&e))?;
    let parsed = checked_changes(source, &args).map_err(|e| bad(&e))?;
    let (run, source) = (run.to_string(), source.to_string());
    let outs = py
        .detach(|| request(&run, &parsed, &source, timeout))
        .map_err(|e| PyRuntimeError::new_err(format!("bridge: error: {e}")))?;
    let refused: Vec<String> = outs
        .iter()
        .filter(|o| matches!(o, Outcome::Refused { .. }))
        .map(ToString::to_string)
        .collect();
    if !refused.is_empty() {
        return Err(TuneRefused::new_err(refused.join("; ")));
    }
    Ok(outs
        .iter()
        .filter_map(|o| match o {
            Outcome::Applied { tick, param, .. } => Some((param.short().to_string(), *tick)),
            Outcome::Refused { .. } => None,
        })
        .collect())
}
