//! `seat optimize`: multi-objective design of the controller's parameters, robust to the
//! operator's mass (issue 12; the paper's open problem: its gains were chosen by hand).
//!
//! Objectives on the in-process seat ([`eval`]), every design on the same training
//! scenarios (signals × masses 50…150 kg × training seeds): worst-case and mean SEAT over
//! the masses (relative to the paper's gains, per signal), the largest SEAT ratio of any
//! (signal, mass), peak-to-peak travel, air consumption and the Δ SEAT of Table 4; no
//! end-stop contact is a hard constraint. Decision variables ([`space`]): K1–K3 of the
//! paper's law; with `--laws extended` also the extensions beyond the paper
//! ([`seat_controller::ext`]). The search ([`search`]) is NSGA-II of `moors`, seeded and
//! parallel. The chosen designs are re-evaluated beyond the training set ([`validate`]):
//! held-out seeds (disjoint from the training seeds), ISO 7096 classes not trained on,
//! valve time constants 5 and 10 ms, the extra loop delay of the 5 ms budget, and the
//! three-process lockstep `bridge run --config`. Outputs ([`output`]): the front as CSV,
//! markdown and SVG, one config file per front design, report.md.

mod eval;
mod output;
mod plot;
mod search;
mod space;
mod validate;

pub use eval::{CellOut, Evaluation, Grid, Objectives, Scenarios};
pub use search::{Design, SearchSettings, pareto_front, search};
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
    #[arg(long, default_value_t = 2000)]
    pub budget: usize,
    /// Which laws to design: paper (K1–K3 only), extended (with the extensions).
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
    /// Training seeds of the floor records.
    #[arg(long, value_delimiter = ',', default_value = "2001,2002")]
    pub train_seeds: Vec<u64>,
    /// Held-out validation seeds (disjoint from --train-seeds).
    #[arg(long, value_delimiter = ',', default_value = "3001,3002")]
    pub validation_seeds: Vec<u64>,
    /// Analysed length of a training run, s.
    #[arg(long, default_value_t = 60.0)]
    pub duration: f64,
    /// Analysed length of a validation run, s.
    #[arg(long, default_value_t = 120.0)]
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
}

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
    if let Some(s) = a
        .train_seeds
        .iter()
        .find(|s| a.validation_seeds.contains(s))
    {
        bail!("--validation-seeds: seed {s} is also a training seed; the two must be disjoint");
    }
    if a.signals.is_empty() {
        bail!("--signals: give at least one signal");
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
    Ok(Settings {
        args: a.clone(),
        plant,
        reference,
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
        delay_ticks: 0,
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
    /// Index of the chosen design in `archive`.
    pub chosen: Option<usize>,
    /// Settings of the search.
    pub search: SearchSettings,
}

/// The chosen design of a front. Both laws: only designs with no (signal, mass) cell of
/// the training set worse in SEAT than the reference (`dominance` ≤ 1) qualify — a mean
/// over the signals would let a gain on one signal hide a loss on another; among them the
/// best worst-case SEAT, for the extended law first among those that also halve the
/// reference's Δ (its purpose is robustness to the mass). When none qualifies, the design
/// with the smallest dominance ratio (the least loss anywhere).
pub fn choose(
    kind: LawKind,
    archive: &[Design],
    front: &[usize],
    reference_delta: f64,
) -> Option<usize> {
    let best = |pool: Vec<usize>| {
        pool.into_iter().min_by(|&a, &b| {
            archive[a]
                .obj
                .worst_seat_ratio
                .total_cmp(&archive[b].obj.worst_seat_ratio)
        })
    };
    let dominating: Vec<usize> = front
        .iter()
        .copied()
        .filter(|&i| archive[i].obj.dominance <= 1.0)
        .collect();
    let robust: Vec<usize> = dominating
        .iter()
        .copied()
        .filter(|&i| archive[i].obj.delta_seat_pct <= 0.5 * reference_delta)
        .collect();
    let first = match kind {
        LawKind::Paper => best(dominating),
        LawKind::Extended => best(robust).or_else(|| best(dominating)),
    };
    first.or_else(|| {
        front.iter().copied().min_by(|&a, &b| {
            archive[a]
                .obj
                .dominance
                .total_cmp(&archive[b].obj.dominance)
        })
    })
}

/// Runs `seat optimize`.
pub fn run(a: &OptimizeArgs) -> anyhow::Result<()> {
    let t0 = std::time::Instant::now();
    let s = resolve(a)?;
    std::fs::create_dir_all(&a.out).with_context(|| format!("--out {}", a.out.display()))?;
    let train = training(&s)?;
    let reference = train.evaluate(&s.reference);
    let ref_obj = Objectives::of(&reference, &reference);
    let per_law = a.budget / a.laws.len();
    let total = (per_law * a.laws.len()) as u64;
    let pb = crate::calibrate::progress(total, "optimize");
    let masses = [
        a.masses[0],
        crate::paper::NOMINAL_MASS_KG,
        a.masses[a.masses.len() - 1],
    ];
    let mut runs = Vec::new();
    for (i, &kind) in a.laws.iter().enumerate() {
        let space = Space::new(kind, s.reference, &s.plant, masses);
        let settings = SearchSettings {
            budget: per_law,
            population: a.population.min(per_law),
            seed: a.seed.wrapping_add(i as u64),
        };
        let archive = search(&space, &train, &reference, &settings, &pb)?;
        let front = pareto_front(&archive);
        let chosen = choose(kind, &archive, &front, ref_obj.delta_seat_pct);
        runs.push(LawRun {
            kind,
            space,
            archive,
            front,
            chosen,
            search: settings,
        });
    }
    pb.finish_and_clear();
    let search_s = t0.elapsed().as_secs_f64();
    let val = validate(&s, &runs)?;
    let wall_s = t0.elapsed().as_secs_f64();
    output::write_all(&s, &train, &reference, &runs, &val, search_s, wall_s)?;
    println!(
        "optimize: {} evaluations ({} scenarios each) in {:.1} s, validation {:.1} s → {}",
        runs.iter().map(|r| r.archive.len()).sum::<usize>(),
        train.list.len(),
        search_s,
        wall_s - search_s,
        a.out.display()
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn design(worst: f64, dominance: f64, delta: f64) -> Design {
        Design {
            genes: Vec::new(),
            law: LawParams::default(),
            eval: Evaluation {
                signals: Vec::new(),
                masses_kg: Vec::new(),
                cells: Vec::new(),
            },
            obj: Objectives {
                worst_seat_ratio: worst,
                mean_seat_ratio: worst,
                dominance,
                travel_mm: 50.0,
                air_nl_min: 50.0,
                delta_seat_pct: delta,
                endstop_mm: 0.0,
            },
        }
    }

    #[test]
    fn a_design_worse_anywhere_is_not_chosen_over_one_that_is_not() {
        // 0: best on average but one cell 20 % worse; 1: no cell worse; 2: no cell worse
        // and half the reference's Δ (40 %).
        let a = [
            design(0.5, 1.2, 10.0),
            design(0.7, 0.9, 30.0),
            design(0.8, 0.95, 15.0),
        ];
        let front = [0, 1, 2];
        assert_eq!(choose(LawKind::Paper, &a, &front, 40.0), Some(1));
        assert_eq!(choose(LawKind::Extended, &a, &front, 40.0), Some(2));
        // Δ of the reference so small that none halves it: the dominating rule alone.
        assert_eq!(choose(LawKind::Extended, &a, &front, 1.0), Some(1));
        // None dominates: the least loss anywhere.
        let b = [design(0.5, 1.2, 10.0), design(0.6, 1.1, 10.0)];
        assert_eq!(choose(LawKind::Paper, &b, &[0, 1], 40.0), Some(1));
        assert_eq!(choose(LawKind::Paper, &b, &[], 40.0), None);
    }
}
