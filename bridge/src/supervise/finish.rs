//! The end of `bridge run`: the run's report, plots, latency files and the final
//! processes.json, and the exit code.

use super::RunArgs;
use crate::roster::Roster;
use crate::summary::{ReportInputs, RunStats, build_report};
use crate::timing::TimingOut;
use crate::watch::FaultWatch;
use seat_run::analysis::RunAnalysis;
use seat_run::folder::{RunFolder, write_file};
use seat_run::inputs::RunInputs;
use seat_run::report::{write_latency_files, write_run_folder};

/// A run that has ended: its processes reaped, its rows written.
pub(super) struct Ended {
    pub(super) roster: Roster,
    pub(super) analysis: RunAnalysis,
    pub(super) stats: RunStats,
    pub(super) watch: FaultWatch,
    pub(super) wall_s: f64,
    pub(super) bridge_cpu_s: f64,
    pub(super) t0_ns: u64,
    pub(super) csv_rows: u64,
    pub(super) timing: TimingOut,
    pub(super) link: crate::remote::LinkClock,
    pub(super) remote: Vec<crate::remote::RemoteMember>,
    pub(super) tune: seat_run::law_events::RunTuning,
    pub(super) injected: seat_run::report::FaultsInjected,
}

/// Writes the run's folder (report, plots, latency files, the final processes.json);
/// returns the exit code ([`crate::watch::EXIT_CODES`]).
pub(super) fn report(a: &RunArgs, inputs: &RunInputs, run: &str, e: Ended) -> anyhow::Result<i32> {
    let bridge_peak_rss_mb = crate::sys::own_peak_rss_mb();
    let mut watch = e.watch;
    let mut roster = e.roster;
    if let Some(fin) = &a.final_out {
        roster.show_configs_in(&a.out, fin);
    }
    watch.machine_share(e.timing.attribution.as_ref());
    let (degraded_reasons, code) = (watch.degraded_reasons(), watch.exit_code().code());
    let notices = watch.notices();
    let outcome = watch.outcome_lines();
    let (faults, cut_short) = watch.into_outcome();
    let tuning = e.tune.finish(&a.out)?;
    let out = build_report(ReportInputs {
        inputs,
        run,
        roster: &roster,
        stats: e.stats,
        analysis: &e.analysis,
        wall_s: e.wall_s,
        bridge_cpu_s: e.bridge_cpu_s,
        bridge_peak_rss_mb,
        cut_short,
        faults,
        degraded_reasons,
        notices,
        exit_code: code,
        t0_ns: e.t0_ns,
        timing: e.timing,
        link: &e.link,
        remote: &e.remote,
        tuning,
        csv_rows: e.csv_rows,
        injected: e.injected,
    })?;
    RunFolder::release_reserve(&a.out);
    write_latency_files(&a.out, &out.hists)?;
    let procs = roster.summary_json(e.t0_ns, bridge_peak_rss_mb);
    write_file(
        &a.out.join("processes.json"),
        serde_json::to_string_pretty(&procs)? + "\n",
    )?;
    write_run_folder(&a.out, &out.report, e.analysis.spectra.finish().as_ref())?;
    for line in outcome {
        eprintln!("bridge: {line}");
    }
    if !a.quiet {
        eprintln!("{}", out.summary);
        eprintln!("bridge: {} rows recorded", e.csv_rows);
    }
    Ok(code)
}
