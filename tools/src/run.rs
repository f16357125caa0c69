//! `seat simulate`: flags → validated inputs → in-process run → a run's folder.

use crate::sim;
use anyhow::Context;
use seat_protocol::cli::RunExit;
use seat_protocol::fault::{Fault, FaultKind, FaultPlan};
use seat_run::analysis::RunAnalysis;
use seat_run::folder::RunFolder;
use seat_run::inputs::CommonArgs;
use seat_run::law_events::RunTuning;
use seat_run::record::write_samples_csv;
use seat_run::report::{
    FS_HZ, FaultsInjected, InProcess, InjectedFault, Report, ReportMode, Ticks, write_run_folder,
};
use std::path::PathBuf;

/// `seat simulate`.
#[derive(Debug, Clone, clap::Args)]
pub struct SimulateArgs {
    #[command(flatten)]
    /// Shared run flags.
    pub common: CommonArgs,
    /// Output folder.
    #[arg(long)]
    pub out: PathBuf,
    /// Replace a non-empty --out (moved aside, removed once the new run is in place).
    #[arg(long)]
    pub force: bool,
}

/// Runs `seat simulate`.
pub fn simulate(a: &SimulateArgs) -> anyhow::Result<()> {
    let inputs = a.common.resolve()?;
    let plan = in_process_plan(&inputs.cfg)?;
    let floor = inputs.floor()?;
    // The run folder of `bridge run`: locked, staged, moved into place.
    let folder = RunFolder::claim(&a.out, a.force)?;
    let dir = folder.staging();
    let t0 = std::time::Instant::now();
    let cfg = &inputs.cfg;
    let rules = seat_plant::tick::TickRules::of_run(&cfg.run);
    let (rows, changes, fault) = sim::simulate_tuned(
        &cfg.plant,
        cfg.tuned_law(),
        &cfg.schedule,
        &floor,
        (rules, &plan),
    );
    let elapsed = t0.elapsed().as_secs_f64();
    let analysis =
        RunAnalysis::of_rows(&rows, cfg.run.settle_s, cfg.plant.valve.norm_density_kg_m3);
    let metrics = analysis.metrics.finish();
    let mut tune = RunTuning::new(dir, cfg.tuned_law(), cfg.run.settle_s)?;
    for (k, done) in &changes {
        tune.record(*k, done, "schedule")?;
    }
    rows.iter().for_each(|r| tune.row(r));
    let (events, segments) = tune.finish(dir)?;
    let report = Report {
        title: inputs.title("seat simulate"),
        inputs: inputs.to_json(),
        metrics,
        warnings: Vec::new(),
        notices: Vec::new(),
        events,
        segments,
        faults_injected: FaultsInjected {
            faults: plan
                .faults
                .iter()
                .map(|f| InjectedFault::of(f, false))
                .collect(),
            actions: None,
        },
        wall_time_s: elapsed,
        ..outcome(inputs.n_ticks() + 1, rows.len(), fault.as_ref())
    };
    cfg.write(&dir.join("run.toml"))?;
    let csv = dir.join("samples.csv");
    write_samples_csv(&csv, &rows).with_context(|| format!("{}: cannot write", csv.display()))?;
    seat_run::record_parquet::write_samples_parquet(&csv, &rows)?;
    RunFolder::release_reserve(dir);
    write_run_folder(dir, &report, analysis.spectra.finish().as_ref())?;
    folder.commit()?;
    println!(
        "{} {:?} m={} kg: SEAT {:.3}, max rel. displacement {:.1} mm, air {:.1} Nl/min ({} ticks in {:.2} s, {:.0}× real time) → {}",
        cfg.excitation.signal,
        cfg.run.control,
        cfg.plant.mass_kg,
        metrics.seat,
        metrics.max_rel_disp_mm,
        metrics.air_consumption_nl_min,
        rows.len(),
        elapsed,
        (rows.len() as f64 / FS_HZ) / elapsed.max(1e-9),
        a.out.display()
    );
    if let Some(f) = fault {
        return Err(NumericFaultExit(format!(
            "{f} (recorded {} ticks up to the fault)",
            rows.len()
        ))
        .into());
    }
    Ok(())
}

/// `seat simulate` stopped at a numerical fault (its folder is written): exit code 3,
/// as `bridge run`'s table says.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct NumericFaultExit(pub String);

/// The faults of the run's plan that run in process (the controller's); any other is
/// refused.
fn in_process_plan(cfg: &seat_run::inputs::RunConfig) -> anyhow::Result<FaultPlan> {
    let plan = cfg.plan();
    let not_in_process = |f: &&Fault| {
        !matches!(
            f.kind,
            FaultKind::ControllerKill | FaultKind::ControllerStop
        )
    };
    if let Some(f) = plan.faults.iter().find(not_in_process) {
        anyhow::bail!(
            "--fault {}: seat simulate runs the controller's faults only (controller-kill, controller-stop)",
            f.label()
        );
    }
    Ok(plan)
}

/// The report of an in-process run of `n_rows` rows out of `expected` (a numerical fault
/// is its only way to end early; no gaps in one process), the figures still to be filled
/// in: the same outcome keys as a bridge run's report (issue 15, item 5).
fn outcome(
    expected: usize,
    n_rows: usize,
    fault: Option<&seat_plant::seat::NumericFault>,
) -> Report {
    let last = n_rows.saturating_sub(1);
    Report {
        title: String::new(),
        metrics: Default::default(),
        cut_short: fault.is_some(),
        warnings: Vec::new(),
        notices: Vec::new(),
        inputs: serde_json::Value::Null,
        mode: ReportMode::InProcess,
        ticks: Ticks {
            expected: expected as u64,
            recorded: n_rows as u64,
            gaps: 0,
            unrecorded_tail: None,
        },
        faults: fault
            .iter()
            .map(|f| format!("tick {last}: numerical fault in the plant: {f}; integration stopped"))
            .collect(),
        cut_short_reason: fault.map(|_| format!("numerical fault in the plant at tick {last}")),
        degraded: false,
        degraded_reasons: Vec::new(),
        exit_code: match fault {
            Some(_) => RunExit::NumericFault,
            None => RunExit::Clean,
        }
        .code(),
        wall_time_s: 0.0,
        faults_injected: FaultsInjected {
            faults: Vec::new(),
            actions: None,
        },
        events: Vec::new(),
        segments: Vec::new(),
        in_process: Some(InProcess {
            fault: fault.map(|f| f.to_string()),
        }),
        supervised: None,
    }
}
