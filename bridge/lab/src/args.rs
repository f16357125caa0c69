//! The flags `seat test` and `bridge test` share, and the one function both call.

use super::{LabSetup, RunSeat, run_procedure};
use std::path::PathBuf;

/// The standard whose procedure runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Standard {
    /// ISO 7096 (earth-moving machinery, input classes EM1–EM9) by the method of ISO 10326-1.
    Iso7096,
}

/// `seat test` / `bridge test`: the lab procedure of a standard as one command.
#[derive(Debug, Clone, clap::Args)]
pub struct LabArgs {
    /// The standard [default: iso7096].
    #[arg(long, value_enum, default_value = "iso7096")]
    pub standard: Standard,
    /// The input spectral class: EM1 … EM9 (ISO 7096) [default: EM3].
    #[arg(long, default_value = "EM3")]
    pub class: String,
    /// Output folder: report.md, report.json, the SVGs (and, through the rig, runs/NN/).
    #[arg(long)]
    pub out: PathBuf,
    /// The procedure's settings (the form of bridge/config/iso7096.toml) [default: built in].
    #[arg(long)]
    pub lab_config: Option<PathBuf>,
    /// The seat's run configuration ([plant], [controller], [run], [daq] tables), as for
    /// `seat simulate` / `bridge run`.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Shortened runs (the [quick] table) so CI takes seconds; not a test to the standard.
    #[arg(long)]
    pub quick: bool,
}

impl LabArgs {
    /// The resolved setup.
    pub fn setup(&self) -> anyhow::Result<LabSetup> {
        match self.standard {
            Standard::Iso7096 => LabSetup::resolve(
                &self.class,
                self.lab_config.clone(),
                self.quick,
                self.config.clone(),
            ),
        }
    }
}

/// Runs the procedure on `seat`, writes the report into `--out`; returns the exit code
/// (0 every criterion passed, 1 a criterion failed).
pub fn run_and_write(
    setup: &LabSetup,
    out: &std::path::Path,
    seat: &mut dyn RunSeat,
) -> anyhow::Result<i32> {
    let report = run_procedure(setup, seat)?;
    report.write(out)?;
    let failed: Vec<&str> = report
        .criteria
        .iter()
        .filter(|c| !c.pass)
        .map(|c| c.name.as_str())
        .collect();
    eprintln!(
        "lab: {} class {}: {} ({} runs, {:.1} s) → {}",
        report.conditions.standard,
        report.conditions.class,
        if report.pass { "PASS" } else { "FAIL" },
        report.conditions.runs,
        report.conditions.wall_time_s,
        out.join("report.md").display()
    );
    for f in &failed {
        eprintln!("lab: failed: {f}");
    }
    Ok(if report.pass { 0 } else { 1 })
}
