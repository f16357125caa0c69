//! `seat simulate`: flags → validated inputs → in-process run → a run's folder.

use crate::sim;
use seat_plant::seat::NumericFault;
use seat_plant::tick::TickRules;
use seat_protocol::cli::RunExit;
use seat_protocol::fault::{Fault, FaultKind, FaultPlan};
use seat_run::analysis::RunAnalysis;
use seat_run::folder::{RunFolder, spawn_recorder};
use seat_run::inputs::{CommonArgs, RunConfig};
use seat_run::law_events::RunTuning;
use seat_run::record::COLUMNS;
use seat_run::record_parquet::ParquetSink;
use seat_run::report::{
    FS_HZ, FaultsInjected, InProcess, InjectedFault, Report, ReportMode, Ticks, write_run_folder,
};
use std::path::{Path, PathBuf};
use std::sync::{Arc, OnceLock};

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
    let cfg = &inputs.cfg;
    // Before the rows: samples.parquet carries run.toml in its metadata.
    cfg.write(&dir.join("run.toml"))?;
    let r = record(dir, cfg, &plan, &floor)?;
    let metrics = r.analysis.metrics.finish();
    let (events, segments) = r.tune.finish(dir)?;
    let report = Report {
        title: inputs.title("seat simulate"),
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
        wall_time_s: r.elapsed_s,
        ..outcome(
            inputs.report_inputs(),
            inputs.n_ticks() + 1,
            r.rows as usize,
            r.fault.as_ref(),
        )
    };
    RunFolder::release_reserve(dir);
    write_run_folder(dir, &report, r.analysis.spectra.finish().as_ref())?;
    folder.commit()?;
    println!(
        "{} {:?} m={} kg: SEAT {:.3}, max rel. displacement {:.1} mm, air {:.1} Nl/min ({} ticks in {:.2} s, {:.0}× real time) → {}",
        cfg.excitation.signal,
        cfg.run.control,
        cfg.plant.mass_kg,
        metrics.seat,
        metrics.max_rel_disp_mm,
        metrics.air_consumption_nl_min,
        r.rows,
        r.elapsed_s,
        (r.rows as f64 / FS_HZ) / r.elapsed_s.max(1e-9),
        a.out.display()
    );
    if let Some(f) = r.fault {
        return Err(
            NumericFaultExit(format!("{f} (recorded {} ticks up to the fault)", r.rows)).into(),
        );
    }
    Ok(())
}

/// What the in-process loop left: its rows in samples.csv (and samples.parquet), the
/// measures accumulated on the way.
struct Recorded {
    /// Rows in samples.csv.
    rows: u64,
    analysis: RunAnalysis,
    tune: RunTuning,
    fault: Option<NumericFault>,
    /// The loop and its recording, s.
    elapsed_s: f64,
}

/// Runs the loop and streams every row as the bridge does (issue 22, item 5): through the
/// run folder's whole-line recorder into samples.csv, into samples.parquet, the analysis
/// and the segments; nothing is kept per tick, so memory stays flat for any duration.
fn record(
    dir: &Path,
    cfg: &RunConfig,
    plan: &FaultPlan,
    floor: &[f64],
) -> anyhow::Result<Recorded> {
    let csv = dir.join("samples.csv");
    let (tx, rx) = crossbeam::channel::bounded(1 << 14);
    let failed = Arc::new(OnceLock::new());
    let rec = spawn_recorder(csv.clone(), COLUMNS.join(","), rx, failed.clone());
    let mut parquet = ParquetSink::beside(&csv, seat_run::record_parquet::ENABLED)?;
    let mut analysis = RunAnalysis::new(cfg.run.settle_s, cfg.plant.valve.norm_density_kg_m3);
    let mut tune = RunTuning::new(dir, cfg.tuned_law(), cfg.run.settle_s)?;
    let mut error: Option<anyhow::Error> = None;
    let t0 = std::time::Instant::now();
    let rules = (TickRules::of_run(&cfg.run), plan);
    let (law, schedule) = (cfg.tuned_law(), &cfg.schedule);
    let fault = sim::run_loop_faulted(&cfg.plant, law, schedule, floor, rules, |v| {
        if error.is_some() {
            return;
        }
        let row = sim::row_of(v);
        let mut take = || -> anyhow::Result<()> {
            if !v.changes.is_empty() {
                tune.record(v.k, v.changes, "schedule")?;
            }
            tune.row(&row);
            analysis.push(&row);
            parquet.push(&row)?;
            tx.send(row)
                .map_err(|_| anyhow::anyhow!("{}", failed.get().cloned().unwrap_or_default()))
        };
        error = take().err();
    })
    .err();
    drop(tx);
    let rows = rec
        .join()
        .map_err(|_| anyhow::anyhow!("the samples.csv recorder panicked"))?;
    if let Some(why) = failed.get() {
        anyhow::bail!("{why}");
    }
    if let Some(e) = error {
        return Err(e);
    }
    parquet.finish()?;
    Ok(Recorded {
        rows,
        analysis,
        tune,
        fault,
        elapsed_s: t0.elapsed().as_secs_f64(),
    })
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
    inputs: seat_run::report::Inputs,
    expected: usize,
    n_rows: usize,
    fault: Option<&NumericFault>,
) -> Report {
    let last = n_rows.saturating_sub(1);
    Report {
        title: String::new(),
        metrics: Default::default(),
        cut_short: fault.is_some(),
        warnings: Vec::new(),
        notices: Vec::new(),
        inputs,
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
