//! The report builder of `bridge run`: timing statistics accumulated row by row
//! ([`RunStats`]), then one [`RunReport`] — report.json/report.md contents, the latency
//! histograms and the console summary — from named inputs ([`ReportInputs`]).

use crate::roster::Roster;
use seat_protocol::config::Mode;
use seat_protocol::ports::Role;
use seat_protocol::process::describe_rt;
use seat_protocol::*;
use seat_run::analysis::RunAnalysis;
use seat_run::inputs::RunInputs;
use seat_run::latency::{LatencyHist, LatencySummary, format_table};
use seat_run::record::Row;
use seat_run::report::{FS_HZ, Report};
use serde_json::{Map, Value, json};

/// A contiguous stretch of ticks in the safe state.
#[derive(Debug, Clone, Copy, serde::Serialize)]
pub struct Episode {
    /// First tick.
    pub start_tick: u64,
    /// Length, ticks.
    pub ticks: u64,
}

pub use seat_run::latency::Hists;

/// Tick counts, flags and latencies, accumulated as rows are recorded.
pub struct RunStats {
    realtime: bool,
    hists: [LatencyHist; 9],
    /// Rows recorded.
    pub rows: u64,
    misses: u64,
    violations: u64,
    underruns: u64,
    safe_ticks: u64,
    episodes: Vec<Episode>,
    gaps: u64,
    /// Ticks after the last recorded one (a run cut short), set when the report is built.
    tail: u64,
    prev: Option<Row>,
}

const HIST_NAMES: [&str; 9] = [
    "sensor_to_command",
    "command_arrival_vs_deadline",
    "tick_lateness",
    "sensor_publish_after_deadline",
    "controller_tick_lateness",
    "controller_wakeup",
    "plant_step_compute",
    "law_compute",
    "command_return",
];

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
            tail: 0,
            prev: None,
        }
    }

    /// Takes the next recorded row.
    pub fn push(&mut self, r: &Row) {
        let (t, c) = (&r.telemetry, &r.command);
        let [
            s2c,
            arrival,
            late,
            publish,
            ctl_late,
            ctl_wake,
            step,
            law,
            back,
        ] = &mut self.hists;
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
        step.record(t.step_ns);
        if c.publish_ns > 0 {
            law.record(c.compute_ns);
            ctl_wake.record(c.receive_ns.saturating_sub(t.publish_ns));
        }
        if self.realtime {
            late.record(t.wake_ns.saturating_sub(t.scheduled_ns));
            publish.record(t.publish_ns.saturating_sub(t.scheduled_ns));
            if c.wake_ns > 0 {
                ctl_late.record_signed(c.wake_ns as i64 - t.scheduled_ns as i64);
            }
        }
        // Arrival of command k is carried by the telemetry of tick k + 1.
        if let Some(p) = &self.prev {
            let arr = t.command_arrival_ns;
            if arr > 0 && t.seq == p.telemetry.seq + 1 {
                s2c.record(arr.saturating_sub(p.telemetry.publish_ns));
                if p.command.publish_ns > 0 && p.command.seq == p.telemetry.seq {
                    back.record(arr.saturating_sub(p.command.publish_ns));
                }
                if self.realtime {
                    arrival.record_signed(arr as i64 - t.scheduled_ns as i64);
                }
            }
        }
        self.prev = Some(*r);
        self.rows += 1;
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
    /// The histogram named `name` (one of the report's latency names) so far.
    pub fn hist(&self, name: &str) -> Option<&LatencyHist> {
        HIST_NAMES
            .iter()
            .position(|n| *n == name)
            .map(|i| &self.hists[i])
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

/// What the report of a `bridge run` is built from.
pub struct ReportInputs<'a> {
    /// The resolved inputs.
    pub inputs: &'a RunInputs,
    /// The run's name.
    pub run: &'a str,
    /// The processes, reaped.
    pub roster: &'a Roster,
    /// The timing statistics.
    pub stats: RunStats,
    /// The vibration measures and spectra.
    pub analysis: &'a RunAnalysis,
    /// Wall time of the run, s.
    pub wall_s: f64,
    /// CPU time of the bridge over the run, s.
    pub bridge_cpu_s: f64,
    /// Peak resident size of the bridge, MB.
    pub bridge_peak_rss_mb: Option<f64>,
    /// Why the run ended early.
    pub cut_short: Option<String>,
    /// The fault watch's list.
    pub faults: Vec<String>,
    /// Why the run is degraded (empty: it is not; `FaultWatch::degraded_reasons`).
    pub degraded_reasons: Vec<String>,
    /// What the machine did without degrading the run (`FaultWatch::notices`).
    pub notices: Vec<String>,
    /// The exit code of the run (`watch::EXIT_CODES`).
    pub exit_code: i32,
    /// t_0 of the run, ns.
    pub t0_ns: u64,
    /// The host probe and the attribution.
    pub timing: crate::timing::TimingOut,
}

/// What a `bridge run` reports.
pub struct RunReport {
    /// report.json / report.md contents.
    pub report: Report,
    /// The latency histograms (latency.hlog, latency.svg).
    pub hists: Hists,
    /// The console summary.
    pub summary: String,
}

fn cpu_json(x: &ReportInputs) -> Value {
    let mut cpu = Map::new();
    let wall = x.wall_s.max(1e-9);
    let mut total = x.bridge_cpu_s;
    for p in &x.roster.procs {
        cpu.insert(
            format!("{}_pct_of_core", p.role.as_str()),
            json!(100.0 * p.cpu_s / wall),
        );
        total += p.cpu_s;
    }
    cpu.insert(
        "bridge_pct_of_core".into(),
        json!(100.0 * x.bridge_cpu_s / wall),
    );
    cpu.insert("total_pct_of_core".into(), json!(100.0 * total / wall));
    if let Some(h) = &x.timing.host {
        // The probe is a thread of the bridge: its CPU is inside bridge_pct_of_core.
        let probe_s = h.report.probe.cpu_s;
        cpu.insert(
            "host_probe_pct_of_core".into(),
            json!(100.0 * probe_s / wall),
        );
        cpu.insert(
            "total_without_probe_pct_of_core".into(),
            json!(100.0 * (total - probe_s) / wall),
        );
    }
    cpu.insert("note".into(), json!("CPU time from wait4/getrusage over the wall time of the run; processes started by hand are not counted"));
    Value::Object(cpu)
}

fn header_json(x: &ReportInputs) -> Value {
    let r = &x.inputs.cfg.run;
    let hellos = &x.roster.hellos;
    let rt_of = |role: Role| {
        hellos
            .get(&(role as u32))
            .map(|h| describe_rt(h.rt_applied))
            .unwrap_or_default()
    };
    let mut h = json!({
        "run": x.run,
        "mode": r.mode,
        "controller_wake": r.controller_wake,
        "rt_requested": r.rt,
        "plant_sched": rt_of(Role::Plant),
        "controller_sched": rt_of(Role::Controller),
        "pinning": if r.rt && r.pin { format!("plant CPU {}, controller CPU {}", r.plant_cpu, r.controller_cpu) } else { "none".into() },
        "timer_slack": "1 ns requested by plant and controller (see *_sched for what took effect)",
        "spin_tail_us": r.spin_us,
        "watchdog_ticks": r.watchdog_ticks,
        "kernel": crate::sys::kernel(),
        "nproc": std::thread::available_parallelism().map(|n| n.get()).unwrap_or(0),
        "backend": x.roster.plant_backend(),
        "plant_member": x.roster.plant_line(),
        "iceoryx2": "0.10.0",
        "protocol_version": PROTOCOL_VERSION,
    });
    let procs = x.roster.summary_json(x.t0_ns, x.bridge_peak_rss_mb);
    h["processes"] = procs["processes"].clone();
    h
}

/// The console/Markdown table of the histograms that recorded anything.
fn latency_table(hists: &Hists) -> String {
    let present: Vec<(&str, LatencySummary)> = hists
        .iter()
        .filter(|(_, h)| h.count() > 0)
        .map(|(n, h)| (*n, h.summary()))
        .collect();
    let refs: Vec<(&str, &LatencySummary)> = present.iter().map(|(n, s)| (*n, s)).collect();
    format_table(&refs)
}

fn inputs_json(inputs: &RunInputs) -> Value {
    let r = &inputs.cfg.run;
    let mut v = inputs.to_json();
    v["mode"] = json!(r.mode);
    v["controller_wake"] = json!(r.controller_wake);
    v["rt"] = json!(r.rt);
    v
}

/// Peak resident size of every process, MB (`null`: not known — started by hand).
fn peak_rss_json(x: &ReportInputs) -> Value {
    let mut peak = Map::new();
    peak.insert("bridge".into(), json!(x.bridge_peak_rss_mb));
    for p in &x.roster.procs {
        peak.insert(p.role.as_str().into(), json!(p.peak_rss_mb));
    }
    Value::Object(peak)
}

fn timing_md(x: &ReportInputs, extra: &Map<String, Value>, table: &str) -> String {
    let top = x.timing.markdown(x.inputs.cfg.run.budget_ticks);
    let s = &x.stats;
    let r = &x.inputs.cfg.run;
    let n_expected = x.inputs.n_ticks() + 1;
    let hdr = |k: &str| extra["header"][k].as_str().unwrap_or("?").to_string();
    let faults = if x.faults.is_empty() {
        "none".to_string()
    } else {
        x.faults
            .iter()
            .map(|f| format!("- {f}"))
            .collect::<Vec<_>>()
            .join("\n")
    };
    format!(
        "## Timing ({} mode, controller wake `{}`)\n\n{top}Ticks expected {n_expected}, recorded {}, gaps {}, unrecorded tail {}; deadline misses {}; budget violations {}; floor underruns {}; safe-state ticks {}. Wall time {:.2} s ({:.1}× real time).\n\n```\n{table}```\n\n![latency percentiles](latency.svg)\n\nRun header: backend {}, plant {}, controller {}, kernel {}.\n\n## Faults\n\n{faults}\n",
        match r.mode {
            Mode::Realtime => "real-time",
            Mode::Lockstep => "lockstep",
        },
        r.controller_wake.as_str(),
        s.rows,
        s.gaps,
        s.tail,
        s.misses,
        s.violations,
        s.underruns,
        s.safe_ticks,
        x.wall_s,
        s.rows as f64 / FS_HZ / x.wall_s.max(1e-9),
        hdr("plant_member"),
        hdr("plant_sched"),
        hdr("controller_sched"),
        hdr("kernel"),
    )
}

/// The report.md section of the outcome: degraded or not, the exit code.
fn degraded_md(reasons: &[String], code: i32) -> String {
    if reasons.is_empty() {
        return format!("## Outcome\n\nNot degraded; exit code {code}.\n");
    }
    let list: Vec<String> = reasons.iter().map(|r| format!("- {r}")).collect();
    format!(
        "## Outcome\n\n**Degraded** (exit code {code}):\n\n{}\n",
        list.join("\n")
    )
}

/// report.json's run figures beside the metrics: ticks, misses and their causes, the safe
/// state, faults, the exit code, the latency summaries, CPU, the header and the timing.
fn extra_json(
    x: &ReportInputs,
    stats: &RunStats,
    n_expected: u64,
    hists: &Hists,
) -> anyhow::Result<Map<String, Value>> {
    let r = &x.inputs.cfg.run;
    let mut lat = Map::new();
    for (name, h) in hists {
        lat.insert((*name).into(), serde_json::to_value(h.summary())?);
    }
    let speed = stats.rows as f64 / FS_HZ / x.wall_s.max(1e-9);
    let mut extra = Map::new();
    extra.insert("mode".into(), json!(r.mode));
    extra.insert(
        "ticks".into(),
        json!({"expected": n_expected, "recorded": stats.rows, "gaps": stats.gaps, "unrecorded_tail": stats.tail}),
    );
    extra.insert("deadline_misses".into(), json!(stats.misses));
    extra.insert("budget_violations".into(), json!(stats.violations));
    extra.insert("floor_underruns".into(), json!(stats.underruns));
    extra.insert(
        "safe_state".into(),
        json!({"ticks": stats.safe_ticks, "episodes": stats.episodes}),
    );
    extra.insert("faults".into(), json!(x.faults));
    extra.insert("cut_short_reason".into(), json!(x.cut_short));
    extra.insert("degraded".into(), json!(!x.degraded_reasons.is_empty()));
    extra.insert("degraded_reasons".into(), json!(x.degraded_reasons));
    extra.insert("exit_code".into(), json!(x.exit_code));
    extra.insert("latency_ns".into(), Value::Object(lat));
    extra.insert("cpu".into(), cpu_json(x));
    extra.insert("wall_time_s".into(), json!(x.wall_s));
    extra.insert("speed_x_real_time".into(), json!(speed));
    extra.insert("header".into(), header_json(x));
    extra.insert("t0_ns".into(), json!(x.t0_ns));
    extra.insert(
        "controller_restarts".into(),
        json!(x.roster.controller_restarts),
    );
    extra.insert("peak_rss_mb".into(), peak_rss_json(x));
    x.timing.json_into(&mut extra, r.budget_ticks);
    Ok(extra)
}

/// Builds the report of a `bridge run` (keys of report.json as before this split).
pub fn build_report(mut x: ReportInputs) -> anyhow::Result<RunReport> {
    let n_expected = x.inputs.n_ticks() as u64 + 1;
    let r = x.inputs.cfg.run.clone();
    let stats = std::mem::replace(&mut x.stats, RunStats::new(r.mode));
    let mut stats = stats;
    // Gaps are missing ticks between recorded ones; a cut-short run's ticks after its
    // last recorded one are its unrecorded tail, a field of their own (issue 21, item 6).
    stats.tail = match &stats.prev {
        Some(last) => (n_expected - 1).saturating_sub(last.telemetry.seq),
        None => n_expected,
    };
    let gaps = stats.gaps;
    for e in &stats.episodes {
        x.faults.push(format!(
            "tick {}: valves in the safe state for {} ticks (watchdog {} ticks)",
            e.start_tick, e.ticks, r.watchdog_ticks
        ));
    }
    let mut hists: Hists = HIST_NAMES.into_iter().zip(stats.hists.clone()).collect();
    if let Some(h) = &x.timing.host {
        hists.push(("host_probe_lateness", h.hist.clone()));
    }
    let metrics = x.analysis.metrics.finish();
    let extra = extra_json(&x, &stats, n_expected, &hists)?;
    let table = latency_table(&hists);
    x.stats = stats;
    let md = timing_md(&x, &extra, &table);
    let summary = format!(
        "bridge: SEAT {:.3}, max rel. displacement {:.1} mm; ticks {}/{n_expected}, gaps {gaps}, misses {}, violations {}, safe ticks {}\n{table}",
        metrics.seat,
        metrics.max_rel_disp_mm,
        x.stats.rows,
        x.stats.misses,
        x.stats.violations,
        x.stats.safe_ticks
    );
    let report = Report {
        title: x.inputs.title("bridge run"),
        inputs: inputs_json(x.inputs),
        metrics,
        extra,
        md_sections: vec![md, degraded_md(&x.degraded_reasons, x.exit_code)],
        cut_short: x.cut_short.is_some(),
        warnings: x.roster.warnings.clone(),
        notices: x.notices.clone(),
    };
    Ok(RunReport {
        report,
        hists,
        summary,
    })
}
