//! The end of `bridge run`: the run's report, plots, latency files and the final
//! processes.json, and the exit code.

use super::RunArgs;
use crate::summary::{Ended, build_report};
use seat_run::folder::{RunFolder, write_file};
use seat_run::inputs::RunInputs;
use seat_run::report::{write_latency_files, write_run_folder};

/// Writes the run's folder (report, plots, latency files, the final processes.json);
/// returns the exit code ([`crate::watch::EXIT_CODES`]).
pub(super) fn report(a: &RunArgs, inputs: &RunInputs, e: Ended) -> anyhow::Result<i32> {
    let out = build_report(&e, inputs)?;
    RunFolder::release_reserve(&a.out);
    write_latency_files(&a.out, &out.hists)?;
    let procs = e.roster.summary_json(e.t0_ns, e.bridge_peak_rss_mb);
    write_file(
        &a.out.join("processes.json"),
        serde_json::to_string_pretty(&procs)? + "\n",
    )?;
    write_run_folder(&a.out, &out.report, e.analysis.spectra.finish().as_ref())?;
    for line in &e.verdict.lines {
        eprintln!("bridge: {line}");
    }
    if !a.quiet {
        eprintln!("{}", out.summary);
        eprintln!("bridge: {} rows recorded", e.csv_rows);
    }
    Ok(e.verdict.exit.code())
}
