//! The report of a `bridge run`, built once from everything the run left
//! ([`Ended`]): report.json's fields, the latency histograms for latency.hlog and
//! latency.svg, and the console summary rendered from the finished report.

use super::RunStats;
use crate::remote::{LinkClock, RemoteMember, console_line, header_line};
use crate::roster::Roster;
use crate::timing::{TimingOut, TimingSection};
use crate::watch::Verdict;
use seat_protocol::ports::Role;
use seat_protocol::process::describe_rt;
use seat_protocol::*;
use seat_run::analysis::RunAnalysis;
use seat_run::inputs::RunInputs;
use seat_run::latency::{Hist, Hists};
use seat_run::report::*;

/// What a `bridge run` ended with: its processes reaped, its rows written, each
/// accumulator closed and the fault watch's verdict; the report is built from it and the
/// run's resolved inputs alone.
pub struct Ended {
    /// The processes, reaped (the run's name, its remote members).
    pub roster: Roster,
    /// The vibration measures and spectra.
    pub analysis: RunAnalysis,
    /// The timing statistics.
    pub stats: RunStats,
    /// The link of a remote member's loop (empty for a local run).
    pub link: LinkClock,
    /// The host probe and the attribution.
    pub timing: TimingOut,
    /// The fault watch's judgement.
    pub verdict: Verdict,
    /// The changes of the law and the segments (`RunTuning::finish`).
    pub tuning: (Vec<LawEventEntry>, Vec<SegmentEntry>),
    /// The faults injected and the actions done.
    pub injected: FaultsInjected,
    /// t_0 of the run, ns.
    pub t0_ns: u64,
    /// Wall time of the run, s.
    pub wall_s: f64,
    /// CPU time of the bridge over the run, s.
    pub bridge_cpu_s: f64,
    /// Peak resident size of the bridge, MB.
    pub bridge_peak_rss_mb: Option<f64>,
    /// Rows in samples.csv.
    pub csv_rows: u64,
}

/// What a `bridge run` reports.
pub struct RunReport {
    /// report.json / report.md contents.
    pub report: Report<TimingSection>,
    /// The latency histograms (latency.hlog, latency.svg): a remote run's without the
    /// cross-host ones.
    pub hists: Hists,
    /// The console summary.
    pub summary: String,
}

fn cpu(x: &Ended) -> Cpu {
    let wall = x.wall_s.max(1e-9);
    let pct = |s: f64| 100.0 * s / wall;
    let of = |role: Role| {
        x.roster
            .procs
            .iter()
            .filter(|p| p.role == role)
            .map(|p| p.cpu_s)
            .sum::<f64>()
    };
    let total = x.bridge_cpu_s + x.roster.procs.iter().map(|p| p.cpu_s).sum::<f64>();
    // The probe and its witnesses are threads of the bridge: inside bridge_pct_of_core.
    let probe_s =
        x.timing.host.as_ref().map(|h| {
            h.report.probe.cpu_s + h.report.witnesses.iter().map(|w| w.cpu_s).sum::<f64>()
        });
    Cpu {
        plant_pct_of_core: pct(of(Role::Plant)),
        controller_pct_of_core: pct(of(Role::Controller)),
        excitation_pct_of_core: pct(of(Role::Excitation)),
        bridge_pct_of_core: pct(x.bridge_cpu_s),
        total_pct_of_core: pct(total),
        host_probe_pct_of_core: probe_s.map(pct),
        total_without_probe_pct_of_core: probe_s.map(|p| pct(total - p)),
        note: "CPU time from wait4/getrusage over the wall time of the run; processes started by hand are not counted".into(),
    }
}

fn header(x: &Ended, inputs: &RunInputs) -> Header {
    let r = &inputs.cfg.run;
    let hellos = &x.roster.hellos;
    let rt_of = |role: Role| {
        hellos
            .get(&(role as u32))
            .map(|h| describe_rt(h.rt_applied))
            .unwrap_or_default()
    };
    Header {
        run: x.roster.run().into(),
        mode: r.mode,
        controller_wake: r.controller_wake,
        rt_requested: r.rt,
        plant_sched: rt_of(Role::Plant),
        controller_sched: rt_of(Role::Controller),
        pinning: if r.rt && r.pin {
            format!(
                "plant CPU {}, controller CPU {}",
                r.plant_cpu, r.controller_cpu
            )
        } else {
            "none".into()
        },
        timer_slack: "1 ns requested by plant and controller (see *_sched for what took effect)"
            .into(),
        spin_tail_us: r.spin_us,
        watchdog_ticks: r.watchdog_ticks,
        kernel: crate::sys::kernel(),
        nproc: std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(0),
        backend: x.roster.plant_backend(),
        plant_member: x.roster.plant_line(),
        iceoryx2: "0.10.0".into(),
        protocol_version: PROTOCOL_VERSION,
        processes: x.roster.processes(x.t0_ns),
        remote_members: x.roster.remote_line(),
    }
}

/// Peak resident size of every process, MB (`null`: not known — started by hand).
fn peak_rss(x: &Ended) -> PeakRss {
    let of = |role: Role| {
        x.roster
            .procs
            .iter()
            .find(|p| p.role == role)
            .and_then(|p| p.peak_rss_mb)
    };
    PeakRss {
        bridge: x.bridge_peak_rss_mb,
        plant: of(Role::Plant),
        controller: of(Role::Controller),
        excitation: of(Role::Excitation),
    }
}

/// The inputs with what only a supervised run has: its mode, the controller's wake, rt.
fn report_inputs(inputs: &RunInputs) -> Inputs {
    let r = &inputs.cfg.run;
    Inputs {
        supervised: Some(SupervisedInputs {
            mode: r.mode,
            controller_wake: r.controller_wake,
            rt: r.rt,
        }),
        ..inputs.report_inputs()
    }
}

/// The histograms the report shows: every one of the rows' and the host probe's, but a
/// remote run's without those that subtract a remote stamp from a local one.
fn shown_hists(x: &Ended) -> Hists {
    let mut hists: Hists = Hist::FROM_ROWS
        .into_iter()
        .filter_map(|h| x.stats.hist(h).map(|v| (h, v.clone())))
        .collect();
    if let Some(h) = &x.timing.host {
        hists.push((Hist::HostProbeLateness, h.hist.clone()));
    }
    if !x.roster.remote().is_empty() {
        hists.retain(|(h, _)| !h.cross_host());
    }
    hists
}

/// What only a supervised run reports: its counts, latencies (`hists`, those shown), CPU,
/// header, the host probe, the attribution and, with a remote member, the link.
fn supervised(x: &Ended, inputs: &RunInputs, hists: &Hists) -> Supervised<TimingSection> {
    let stats = &x.stats;
    let supervised = Supervised {
        deadline_misses: stats.misses,
        budget_violations: stats.violations,
        floor_underruns: stats.underruns,
        safe_state: SafeState {
            ticks: stats.safe_ticks,
            episodes: stats.episodes.clone(),
        },
        latency_ns: hists.iter().map(|(h, v)| (*h, v.summary())).collect(),
        cpu: cpu(x),
        speed_x_real_time: stats.rows as f64 / FS_HZ / x.wall_s.max(1e-9),
        header: header(x, inputs),
        t0_ns: x.t0_ns,
        controller_restarts: x.roster.controller_restarts,
        peak_rss_mb: peak_rss(x),
        samples_csv_rows: x.csv_rows,
        host_probe: x.timing.probe,
        host: x.timing.host.as_ref().map(|h| h.report.clone()),
        link: None,
        attribution: x.timing.section(inputs.cfg.run.budget_ticks),
    };
    let remote = x.roster.remote();
    if remote.is_empty() {
        return supervised;
    }
    let rt = supervised.latency_ns.get(&Hist::SensorToCommand).copied();
    let link = x.link.section(remote, rt);
    supervised.with_link(link)
}

/// Builds the report of a `bridge run` (keys of report.json as before the typed report).
pub fn build_report(x: &Ended, inputs: &RunInputs) -> anyhow::Result<RunReport> {
    let n_expected = inputs.n_ticks() as u64 + 1;
    let r = &inputs.cfg.run;
    let (stats, verdict) = (&x.stats, &x.verdict);
    // Gaps are missing ticks between recorded ones; a cut-short run's ticks after its
    // last recorded one are its unrecorded tail, a field of their own (issue 21, item 6).
    let tail = match &stats.prev {
        Some(last) => (n_expected - 1).saturating_sub(last.telemetry.seq),
        None => n_expected,
    };
    let mut faults = verdict.faults.clone();
    for e in &stats.episodes {
        faults.push(format!(
            "tick {}: valves in the safe state for {} ticks (watchdog {} ticks)",
            e.start_tick, e.ticks, r.watchdog_ticks
        ));
    }
    let hists = shown_hists(x);
    let supervised = supervised(x, inputs, &hists);
    let (events, segments) = x.tuning.clone();
    let report = Report {
        title: inputs.title("bridge run"),
        metrics: x.analysis.metrics.finish(),
        cut_short: verdict.cut_short.is_some(),
        warnings: x.roster.warnings.clone(),
        notices: verdict.notices.clone(),
        inputs: report_inputs(inputs),
        mode: r.mode.into(),
        ticks: Ticks {
            expected: n_expected,
            recorded: stats.rows,
            gaps: stats.gaps,
            unrecorded_tail: Some(tail),
        },
        faults,
        cut_short_reason: verdict.cut_short.clone(),
        degraded: !verdict.degraded_reasons.is_empty(),
        degraded_reasons: verdict.degraded_reasons.clone(),
        exit_code: verdict.exit.code(),
        wall_time_s: x.wall_s,
        faults_injected: x.injected.clone(),
        events,
        segments,
        in_process: None,
        supervised: Some(supervised),
    };
    let summary = console_summary(&report, x.roster.remote());
    Ok(RunReport {
        report,
        hists,
        summary,
    })
}

/// The console's summary of a finished report: the figures, the latency table, the link.
pub fn console_summary(report: &Report<TimingSection>, remote: &[RemoteMember]) -> String {
    let m = &report.metrics;
    let t = &report.ticks;
    let Some(x) = &report.supervised else {
        return String::new();
    };
    let mut s = format!(
        "bridge: SEAT {:.3}, max rel. displacement {:.1} mm; ticks {}/{}, gaps {}, misses {}, violations {}, safe ticks {}\n{}",
        m.seat,
        m.max_rel_disp_mm,
        t.recorded,
        t.expected,
        t.gaps,
        x.deadline_misses,
        x.budget_violations,
        x.safe_state.ticks,
        x.latency_table(),
    );
    if let Some(l) = &x.link {
        s.push_str(&console_line(l, &header_line(remote)));
    }
    s
}
