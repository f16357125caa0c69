//! `seat optimize`: multi-objective design of the controller's parameters, robust to the
//! operator's mass (issue 12; the paper's open problem: its gains were chosen by hand).
//!
//! Objectives on the in-process seat ([`eval`], [`objectives`]), every design on the same
//! training scenarios (rig conditions × signals × masses 50…150 kg × training seeds; the
//! conditions are the extra loop delay d and the valve time constant t_0 of Eq 9, issue
//! 26): worst-case and mean SEAT over
//! the masses (relative to the paper's gains, per signal), the largest SEAT ratio of any
//! (signal, mass), peak-to-peak travel, air consumption and the Δ SEAT of Table 4; no
//! end-stop contact is a hard constraint. Decision variables ([`space`]): K1–K3 of the
//! paper's law; with `--laws extended` also the extensions beyond the paper
//! ([`seat_controller::ext`]). The search ([`search`]) is NSGA-II of `moors`, seeded and
//! parallel, with early rejection of designs that touch the shortened stroke; the
//! choice's requirements (no end-stop contact, no training cell worse than the paper's
//! gains, air within the budget) are its constraints (issue 26), and the extended search
//! starts from the paper-law search's candidates. The choice ([`select`]):
//! every archive design within those constraints (the paper's gains excepted), tried in
//! order on an in-run validation set (its own seeds, every validation condition); the
//! first that holds there is chosen, else none. The chosen
//! designs are then reported on test seeds used by neither ([`validate`]), ISO 7096
//! classes not trained on, the three-process lockstep `bridge run --config`, and the
//! lab's ISO 7096 test ([`lab`]); [`em6`] measures what limits the robustness to the mass
//! on EM6. Outputs ([`output`], [`report`]): the front as CSV, markdown and SVG, one config
//! file per front design, report.md.

mod em6;
mod eval;
mod lab;
mod objectives;
mod output;
mod plot;
mod report;
mod search;
mod select;
mod space;
mod validate;

pub use eval::{CellOut, Condition, Evaluation, Grid, Scenarios, Screened, Stage};
pub use objectives::Objectives;
pub use search::{Design, SearchSettings, pareto_front, search};
pub use select::{Tried, candidates, select};
pub use space::{LawKind, Space};
pub use validate::{Validation, validate};

use anyhow::{Context, bail};
use seat_controller::LawParams;
use seat_plant::params::PlantParams;
use std::path::PathBuf;

/// `seat optimize`.
#[derive(Debug, Clone, clap::Args)]
pub struct OptimizeArgs {
    /// Output folder (front.csv, front.md, front.svg, designs/*.toml, report.md).
    #[arg(long)]
    pub out: PathBuf,
    /// Evaluations in all (shared equally by the laws of --laws).
    #[arg(long, default_value_t = 1000)]
    pub budget: usize,
    /// Which laws to design: paper (K1–K3 only), extended (with the extensions). A
    /// paper-law search run before the extended one gives it its best candidates to start
    /// from (issue 26).
    #[arg(
        long,
        value_enum,
        value_delimiter = ',',
        default_value = "paper,extended"
    )]
    pub laws: Vec<LawKind>,
    /// Seed of the optimiser.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Population size of NSGA-II.
    #[arg(long, default_value_t = 40)]
    pub population: usize,
    /// Training signals (the paper's three; add any class by name).
    #[arg(long, value_delimiter = ',', default_value = "WNP,EM3,EM6")]
    pub signals: Vec<String>,
    /// Masses, kg (Table 4's; the first, the nominal and the last are the schedule's
    /// light, nominal and heavy points).
    #[arg(long, value_delimiter = ',', default_value = "50,75,100,125,150")]
    pub masses: Vec<f64>,
    /// Training seeds of the floor records (one: the SEAT ratio to the paper's gains on
    /// common random numbers varies little from seed to seed; the choice is checked on
    /// --validation-seeds).
    #[arg(long, value_delimiter = ',', default_value = "2001")]
    pub train_seeds: Vec<u64>,
    /// Seeds of the in-run validation set: a design is chosen only if it also holds there
    /// (disjoint from --train-seeds and --test-seeds).
    #[arg(long, value_delimiter = ',', default_value = "3001,3002")]
    pub validation_seeds: Vec<u64>,
    /// Seeds of the report's held-out figures, used by neither the search nor the choice.
    #[arg(long, value_delimiter = ',', default_value = "4001,4002")]
    pub test_seeds: Vec<u64>,
    /// Extra loop delays of the training, ticks (1 + d ≤ 5 is the rig's 5 ms budget).
    #[arg(long, value_delimiter = ',', default_value = "0,4")]
    pub delays: Vec<usize>,
    /// Extra loop delays of the validation set and the report, ticks.
    #[arg(long, value_delimiter = ',', default_value = "0,2,4")]
    pub validation_delays: Vec<usize>,
    /// Valve time constants t_0 of training, validation and report, ms (Eq 9; Table A1's
    /// 10 ms and twice it).
    #[arg(long, value_delimiter = ',', default_value = "10,20")]
    pub valve_time_constants_ms: Vec<f64>,
    /// Air budget, Nl/min: one value for every signal or one per --signals; a chosen
    /// design's air (mean over the masses and conditions) stays within it on the training
    /// and the validation set [default: the paper's gains' air on the training set + 25 %,
    /// per signal].
    #[arg(long, value_delimiter = ',')]
    pub air_budget_nl_min: Option<Vec<f64>>,
    /// Early rejection: every training run's first this many seconds first; a design that
    /// touches the shortened stroke there is rejected without its full runs (0: off).
    #[arg(long, default_value_t = 10.0)]
    pub screen_s: f64,
    /// Front designs of each law tried on the validation set, best first.
    #[arg(long, default_value_t = 4)]
    pub candidates: usize,
    /// Analysed length of a training run, s.
    #[arg(long, default_value_t = 30.0)]
    pub duration: f64,
    /// Analysed length of a run of the validation set and the test seeds, s.
    #[arg(long, default_value_t = 60.0)]
    pub validation_duration: f64,
    /// Time dropped at the start of each run, s.
    #[arg(long, default_value_t = crate::calibrate::DEFAULT_SETTLE_S)]
    pub settle: f64,
    /// Clearance a training run must keep from each end stop, mm [0, 50]: the hard
    /// constraint is "no excursion beyond the stroke shortened by this", so a design
    /// trained on one seed still clears the stops on held-out seeds (validation reports
    /// real contact, margin 0).
    #[arg(long, default_value_t = 10.0)]
    pub stroke_margin_mm: f64,
    /// Validation classes not trained on (default: every ISO 7096 class EM1–EM9).
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "ISO7096-EM1,ISO7096-EM2,ISO7096-EM3,ISO7096-EM4,ISO7096-EM5,ISO7096-EM6,ISO7096-EM7,ISO7096-EM8,ISO7096-EM9"
    )]
    pub validation_classes: Vec<String>,
    /// A TOML file with [plant] / [controller]: the plant, and the base law (set values,
    /// limits, and the reference gains).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Skip the three-process lockstep check through `bridge run` (the bridge binary
    /// beside `seat` is needed for it).
    #[arg(long)]
    pub no_bridge: bool,
    /// Skip the lab's ISO 7096 test of the chosen designs.
    #[arg(long)]
    pub no_lab: bool,
    /// The ISO 7096 classes of the lab test.
    #[arg(long, value_delimiter = ',', default_value = "EM3,EM6")]
    pub lab_classes: Vec<String>,
    /// The lab test's shortened runs (its [quick] table: not a test to the standard; for
    /// tests).
    #[arg(long, hide = true)]
    pub lab_quick: bool,
}

/// Settings after validation.
#[derive(Debug, Clone)]
pub struct Settings {
    /// The arguments.
    pub args: OptimizeArgs,
    /// Plant at the nominal mass.
    pub plant: PlantParams,
    /// Reference law (the paper's gains, or --config's).
    pub reference: LawParams,
    /// Rig conditions of the training.
    pub train_conditions: Vec<Condition>,
    /// Rig conditions of the validation set and the report.
    pub validation_conditions: Vec<Condition>,
    /// Air budget per signal, Nl/min (from the flag, else set by [`run`] from the
    /// reference's training air).
    pub air_budget_nl_min: Vec<f64>,
}

/// The default air budget: the reference's air + this share, per signal.
pub const AIR_BUDGET_MARGIN: f64 = 0.25;

fn check_args(a: &OptimizeArgs) -> anyhow::Result<()> {
    use seat_protocol::config::check_range;
    let range = |f: &str, v: f64, lo: f64, hi: f64, unit: &str| {
        check_range(f, v, lo..=hi, unit)
            .map(|_| ())
            .map_err(|e| anyhow::anyhow!("{}={}: must be in {}", e.field, e.value, e.allowed))
    };
    range("--budget", a.budget as f64, 1.0, 1.0e6, "evaluations")?;
    range("--population", a.population as f64, 4.0, 1000.0, "")?;
    range("--duration", a.duration, 5.0, 3600.0, "s")?;
    range(
        "--validation-duration",
        a.validation_duration,
        5.0,
        3600.0,
        "s",
    )?;
    range("--settle", a.settle, 0.0, 60.0, "s")?;
    range("--stroke-margin-mm", a.stroke_margin_mm, 0.0, 50.0, "mm")?;
    range("--screen-s", a.screen_s, 0.0, 3600.0, "s")?;
    range("--candidates", a.candidates as f64, 1.0, 1000.0, "designs")?;
    check_conditions(a)?;
    if a.laws.is_empty() {
        bail!("--laws: give paper, extended or both");
    }
    if a.budget < a.laws.len() {
        bail!(
            "--budget {}: at least one evaluation per law of --laws",
            a.budget
        );
    }
    if a.masses.len() < 3 {
        bail!(
            "--masses {:?}: give at least 3 masses (light, nominal, heavy)",
            a.masses
        );
    }
    if !a.masses.windows(2).all(|w| w[0] < w[1]) {
        bail!("--masses {:?}: must rise strictly", a.masses);
    }
    if !a.masses.contains(&crate::paper::NOMINAL_MASS_KG) {
        bail!(
            "--masses {:?}: must include the nominal 100 kg (Δ of Table 4)",
            a.masses
        );
    }
    if a.train_seeds.is_empty() || a.validation_seeds.is_empty() {
        bail!("--train-seeds / --validation-seeds: give at least one seed each");
    }
    if a.test_seeds.is_empty() {
        bail!("--test-seeds: give at least one seed");
    }
    if let Some(s) = a
        .train_seeds
        .iter()
        .find(|s| a.validation_seeds.contains(s))
    {
        bail!("--validation-seeds: seed {s} is also a training seed; the two must be disjoint");
    }
    if let Some(s) = a
        .test_seeds
        .iter()
        .find(|s| a.validation_seeds.contains(s) || a.train_seeds.contains(s))
    {
        bail!(
            "--test-seeds: seed {s} is also a training or validation seed; they must be disjoint"
        );
    }
    if a.signals.is_empty() {
        bail!("--signals: give at least one signal");
    }
    Ok(())
}

fn check_conditions(a: &OptimizeArgs) -> anyhow::Result<()> {
    for (flag, v) in [
        ("--delays", &a.delays),
        ("--validation-delays", &a.validation_delays),
    ] {
        if v.is_empty() {
            bail!("{flag}: give at least one delay");
        }
        if let Some(d) = v.iter().find(|&&d| d > 100) {
            bail!("{flag}={d}: must be in [0, 100] ticks");
        }
    }
    if a.valve_time_constants_ms.is_empty() {
        bail!("--valve-time-constants-ms: give at least one");
    }
    if let Some(t) = a
        .valve_time_constants_ms
        .iter()
        .find(|t| !(t.is_finite() && **t > 0.0 && **t <= 1000.0))
    {
        bail!("--valve-time-constants-ms={t}: must be in (0, 1000] ms");
    }
    if let Some(b) = &a.air_budget_nl_min {
        if b.len() != 1 && b.len() != a.signals.len() {
            bail!(
                "--air-budget-nl-min: {} values; give one, or one per signal of --signals ({})",
                b.len(),
                a.signals.len()
            );
        }
        if let Some(x) = b
            .iter()
            .find(|x| !(x.is_finite() && **x > 0.0 && **x <= 1e5))
        {
            bail!("--air-budget-nl-min={x}: must be in (0, 100000] Nl/min");
        }
    }
    Ok(())
}

/// Checks the flags and reads --config.
pub fn resolve(a: &OptimizeArgs) -> anyhow::Result<Settings> {
    check_args(a)?;
    let (plant, reference) = seat_run::inputs::load_config(a.config.as_deref())?;
    if reference.is_passive() {
        bail!("--config: the [controller] gains are all zero; the reference needs a law");
    }
    let plant = PlantParams {
        mass_kg: crate::paper::NOMINAL_MASS_KG,
        ..plant
    };
    for &m in &a.masses {
        PlantParams {
            mass_kg: m,
            ..plant
        }
        .validate()
        .map_err(|e| anyhow::anyhow!("--masses {m}: {}", e.allowed))?;
    }
    for s in a.signals.iter().chain(&a.validation_classes) {
        seat_plant::excitation::SignalSpec::by_name(s)
            .map_err(|e| anyhow::anyhow!("signal {s}: {e}"))?;
    }
    let tau_s: Vec<f64> = a.valve_time_constants_ms.iter().map(|t| t * 1e-3).collect();
    let air_budget_nl_min = match &a.air_budget_nl_min {
        Some(b) if b.len() == 1 => vec![b[0]; a.signals.len()],
        Some(b) => b.clone(),
        None => Vec::new(),
    };
    Ok(Settings {
        args: a.clone(),
        plant,
        reference,
        train_conditions: Condition::grid(&a.delays, &tau_s),
        validation_conditions: Condition::grid(&a.validation_delays, &tau_s),
        air_budget_nl_min,
    })
}

/// The training scenarios of `s`.
pub fn training(s: &Settings) -> anyhow::Result<Scenarios> {
    let a = &s.args;
    Scenarios::new(&Grid {
        signals: &a.signals,
        masses_kg: &a.masses,
        seeds: &a.train_seeds,
        settle_s: a.settle,
        duration_s: a.duration,
        plant: s.plant,
        conditions: &s.train_conditions,
        stroke_margin_mm: a.stroke_margin_mm,
    })
}

/// The outcome of one law's search.
#[derive(Debug, Clone)]
pub struct LawRun {
    /// Which law.
    pub kind: LawKind,
    /// Its space.
    pub space: Space,
    /// Every evaluated design.
    pub archive: Vec<Design>,
    /// Indices of the Pareto front in `archive`.
    pub front: Vec<usize>,
    /// Index of the chosen design in `archive` (one that held on the validation set).
    pub chosen: Option<usize>,
    /// The candidates tried on the validation set, in order.
    pub tried: Vec<Tried>,
    /// Settings of the search.
    pub search: SearchSettings,
    /// Designs of an earlier paper-law search its initial population started from.
    pub started_from: usize,
}

/// One law's search and choice.
struct Law<'a> {
    kind: LawKind,
    train: &'a Scenarios,
    reference: &'a Evaluation,
    reference_delta: f64,
    vset: &'a select::ValidationSet,
    /// Paper-law genes (K1–K3) to start from, lifted into this law's space.
    starts: &'a [Vec<f64>],
}

impl Law<'_> {
    /// Searches, takes the front and chooses on the validation set.
    fn run(
        &self,
        s: &Settings,
        settings: SearchSettings,
        pb: &indicatif::ProgressBar,
    ) -> anyhow::Result<LawRun> {
        let a = &s.args;
        let masses = [
            a.masses[0],
            crate::paper::NOMINAL_MASS_KG,
            a.masses[a.masses.len() - 1],
        ];
        let space = Space::new(self.kind, s.reference, &s.plant, masses);
        let starts: Vec<Vec<f64>> = self.starts.iter().map(|g| space.lift(g)).collect();
        let ctx = search::Context {
            space: &space,
            train: self.train,
            reference: self.reference,
            air_budget_nl_min: &s.air_budget_nl_min,
            screen_ticks: (a.screen_s * seat_run::report::FS_HZ).round() as usize,
            starts: &starts,
        };
        let archive = search(&ctx, &settings, pb)?;
        let front = pareto_front(&archive);
        let order = candidates(self.kind, &archive, &s.reference, self.reference_delta);
        let (chosen, tried) = select(s, self.vset, &archive, &order);
        Ok(LawRun {
            kind: self.kind,
            space,
            archive,
            front,
            chosen,
            tried,
            search: settings,
            started_from: starts.len(),
        })
    }
}

/// Share of the population the extended search starts from the paper-law candidates.
pub const STARTS_SHARE: f64 = 0.25;

/// The genes the extended law's search starts from (issue 26): the best candidates of a
/// paper-law search run before it (within every training constraint, in the choice's
/// order), at most a quarter of the population. The extended law contains the paper's
/// (neutral extensions), but its own search, started from the paper's gains (which touch
/// the shortened stroke at 50 kg), spent the default run converging on violation
/// alone to designs with a cell 0.9 % worse than the paper's and EM6's air 0.5 % over the
/// budget; started where the paper-law search got within the constraints, it searches
/// from feasible designs. None for the paper law, or when no paper-law search ran first.
fn extended_starts(
    kind: LawKind,
    runs: &[LawRun],
    s: &Settings,
    population: usize,
    delta: f64,
) -> Vec<Vec<f64>> {
    let Some(p) = runs.iter().find(|r| r.kind == LawKind::Paper) else {
        return Vec::new();
    };
    if kind != LawKind::Extended {
        return Vec::new();
    }
    let n = (population as f64 * STARTS_SHARE).floor() as usize;
    candidates(LawKind::Paper, &p.archive, &s.reference, delta)
        .into_iter()
        .take(n)
        .map(|i| p.archive[i].genes.clone())
        .collect()
}

/// Runs `seat optimize`.
pub fn run(a: &OptimizeArgs) -> anyhow::Result<()> {
    let t0 = std::time::Instant::now();
    let mut s = resolve(a)?;
    std::fs::create_dir_all(&a.out).with_context(|| format!("--out {}", a.out.display()))?;
    let train = training(&s)?;
    let reference = train.evaluate(&s.reference);
    if s.air_budget_nl_min.is_empty() {
        s.air_budget_nl_min = (0..a.signals.len())
            .map(|si| reference.signal_air_nl_min(si) * (1.0 + AIR_BUDGET_MARGIN))
            .collect();
    }
    let ref_obj = Objectives::of(&reference, &reference, &s.air_budget_nl_min);
    let vset = select::validation_set(&s)?;
    let per_law = a.budget / a.laws.len();
    let total = (per_law * a.laws.len()) as u64;
    let pb = crate::calibrate::progress(total, "optimize");
    let mut runs: Vec<LawRun> = Vec::new();
    for (i, &kind) in a.laws.iter().enumerate() {
        let settings = SearchSettings {
            budget: per_law,
            population: a.population.min(per_law),
            seed: a.seed.wrapping_add(i as u64),
        };
        let starts = extended_starts(kind, &runs, &s, settings.population, ref_obj.delta_seat_pct);
        let law = Law {
            kind,
            train: &train,
            reference: &reference,
            reference_delta: ref_obj.delta_seat_pct,
            vset: &vset,
            starts: &starts,
        };
        runs.push(law.run(&s, settings, &pb)?);
    }
    pb.finish_and_clear();
    let search_s = t0.elapsed().as_secs_f64();
    // This process and its reaped children (the lockstep `bridge run`s).
    let cpu = || {
        use seat_protocol::sys::{Who, rusage};
        rusage(Who::Process).cpu_s + rusage(Who::Children).cpu_s
    };
    let search_cpu_s = cpu();
    let val = validate(&s, &runs)?;
    let lab = if a.no_lab {
        Vec::new()
    } else {
        lab::run_all(&s, &val)?
    };
    let em6 = em6::limit(&s, &runs)?;
    let wall_s = t0.elapsed().as_secs_f64();
    let out = report::Outputs {
        train: &train,
        reference: &reference,
        runs: &runs,
        val: &val,
        lab: &lab,
        em6: &em6,
        search_s,
        wall_s,
        search_cpu_s,
        cpu_s: cpu(),
    };
    output::write_all(&s, &out)?;
    println!(
        "optimize: {} evaluations ({} scenarios each) in {:.1} s, validation, lab and EM6 {:.1} s → {}",
        runs.iter().map(|r| r.archive.len()).sum::<usize>(),
        train.list.len(),
        search_s,
        wall_s - search_s,
        a.out.display()
    );
    Ok(())
}
