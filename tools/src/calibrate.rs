//! `seat calibrate`: identifies the passive forces the paper leaves open (damper,
//! friction, end-stops; standards.md §5) on the **passive column of Table 3 only**
//! (SEAT 0.484 / 0.766 / 0.389 and maximum relative displacement 71 / 84 / 10 mm for
//! WNP / EM3 / EM6 at m = 100 kg). The active column and Table 4 are never used: they
//! are what `seat paper` predicts.
//!
//! The cost weighs each cell's relative error by its acceptance band,
//!
//! ```text
//! J = (1/6)·Σ_signals [ (e_SEAT / 0.05)² + (e_travel / tol_travel)² ],
//! e = (ours − paper) / paper,   tol_travel = max(0.10, 2 mm / paper travel)
//! ```
//!
//! so a cell term below 1 is inside the goal of `seat paper` (SEAT ±5 %, travel ±10 %,
//! or ±2 mm for the 10 mm of EM6). "Ours" is the mean over `--seeds` fixed seeds: SEAT
//! from the whole analysed run, travel as the mean peak-to-peak over consecutive windows
//! of [`TRAVEL_WINDOW_S`] (an extreme value; standards.md §5). The same seeds are used at
//! every evaluation (common random numbers), so the cost is a deterministic function of
//! the parameters and the optimiser, a small Nelder–Mead in log-parameters, sees no
//! noise. Runs are spread over the cores with rayon in a fixed order, so the result does
//! not depend on the thread count.

use anyhow::{Context, bail};
use indicatif::{ProgressBar, ProgressStyle};
use rayon::prelude::*;
use seat_bridge::report::FS_HZ;
use seat_controller::LawParams;
use seat_plant::excitation::{Excitation, SignalSpec};
use seat_plant::params::{PassiveParams, PlantParams};
use serde::Serialize;
use serde_json::json;
use std::path::PathBuf;

/// The passive column of the paper's Table 3 (m = 100 kg): (signal, SEAT, travel mm).
pub const TABLE3_PASSIVE: [(&str, f64, f64); 3] = [
    ("WNP", 0.484, 71.0),
    ("EM3", 0.766, 84.0),
    ("EM6", 0.389, 10.0),
];

/// Relative SEAT tolerance of the goal (±5 %).
pub const SEAT_TOL: f64 = 0.05;
/// Relative travel tolerance of the goal (±10 %) …
pub const TRAVEL_TOL: f64 = 0.10;
/// … or this absolute one, whichever is wider (±2 mm, for the 10 mm of EM6).
pub const TRAVEL_TOL_MM: f64 = 2.0;

/// Length of the window over which one peak-to-peak travel is taken, s (an ISO 7096
/// test run is of the order of a minute or two; standards.md §5).
pub const TRAVEL_WINDOW_S: f64 = 120.0;

/// Time dropped at the start of each run (the seat starts at rest, the Wk filter from
/// zero state), s.
pub const DEFAULT_SETTLE_S: f64 = 5.0;

/// The point the search starts from and the values of the parameters it does not fit —
/// the placeholders the model was written with. A constant, not `PassiveParams::default()`,
/// so that the same command gives the same fit after the defaults are replaced by it.
pub const START: PassiveParams = PassiveParams {
    damper_compression_n_s_m: 400.0,
    damper_rebound_n_s_m: 600.0,
    friction_n: 20.0,
    friction_smoothing_m_s: 0.01,
    stroke_m: 0.12,
    endstop_stiffness_n_m: 2.0e5,
    endstop_damping_n_s_m: 1.0e3,
};

/// One run's definition.
#[derive(Debug, Clone)]
pub struct RunSpec {
    /// Plant parameters (mass included).
    pub plant: PlantParams,
    /// Control law (all gains zero: passive).
    pub law: LawParams,
    /// Excitation name (`SignalSpec::by_name`).
    pub signal: String,
    /// Noise seed.
    pub seed: u64,
    /// Dropped at the start, s.
    pub settle_s: f64,
    /// Analysed length after `settle_s`, s.
    pub duration_s: f64,
    /// Travel window, s (at most `duration_s`).
    pub window_s: f64,
}

/// What one run gives.
#[derive(Debug, Clone, Default, Serialize)]
pub struct RunMetrics {
    /// SEAT over the analysed part.
    pub seat: f64,
    /// Peak-to-peak travel of each consecutive window, mm.
    pub travel_mm: Vec<f64>,
    /// Unweighted rms of the seat acceleration over the analysed part, m/s².
    pub rms_seat_acc_m_s2: f64,
    /// Mean of x − x_s over the analysed part minus the set height, mm (the operating
    /// point: passive sag, or the standing offset of the active levelling loop).
    pub mean_offset_mm: f64,
    /// Compressed-air consumption over the analysed part, normal litres per minute
    /// (inflow mass / ρ_norm).
    pub air_nl_min: f64,
    /// Set when the run stopped at a numerical fault.
    pub fault: Option<String>,
}

impl RunSpec {
    /// Number of samples settle + analysed (ticks 0..=N).
    pub fn n_ticks(&self) -> usize {
        ((self.settle_s + self.duration_s) * FS_HZ).round() as usize
    }

    /// Settle samples.
    pub fn settle_samples(&self) -> usize {
        (self.settle_s * FS_HZ).round() as usize
    }

    /// Runs the seat and returns its traces.
    pub fn traces(&self) -> anyhow::Result<crate::sim::Traces> {
        let spec = SignalSpec::by_name(&self.signal)?;
        let floor = Excitation::generate(&spec, self.seed, FS_HZ, self.n_ticks() + 1)?;
        crate::sim::simulate_traces(&self.plant, &self.law, &floor, 0)
            .map_err(|f| anyhow::anyhow!("{} seed {}: {f}", self.signal, self.seed))
    }

    /// Runs and computes the metrics; a numerical fault is reported in `fault`.
    pub fn run(&self) -> RunMetrics {
        match self.traces() {
            Ok(t) => self.metrics(&t),
            Err(e) => RunMetrics {
                seat: f64::NAN,
                travel_mm: vec![f64::NAN],
                rms_seat_acc_m_s2: f64::NAN,
                mean_offset_mm: f64::NAN,
                air_nl_min: f64::NAN,
                fault: Some(e.to_string()),
            },
        }
    }

    /// The metrics of traces of this run.
    pub fn metrics(&self, t: &crate::sim::Traces) -> RunMetrics {
        let settle = self.settle_samples().min(t.seat_acc_m_s2.len());
        let seat = seat_metrics::seat_factor(&t.seat_acc_m_s2, &t.floor_acc_m_s2, FS_HZ, settle);
        let z = &t.rel_disp_m[settle..];
        let w = ((self.window_s.min(self.duration_s) * FS_HZ).round() as usize).max(1);
        let travel_mm = z
            .chunks(w)
            .filter(|c| c.len() * 10 >= w * 9)
            .map(|c| seat_metrics::peak_to_peak(c) * 1e3)
            .collect();
        RunMetrics {
            seat,
            travel_mm,
            rms_seat_acc_m_s2: seat_metrics::rms(&t.seat_acc_m_s2[settle..]),
            mean_offset_mm: (z.iter().sum::<f64>() / z.len().max(1) as f64
                - self.plant.set_height_m)
                * 1e3,
            air_nl_min: {
                let m = &t.m_in_total_kg;
                let (a, b) = (m[settle.min(m.len() - 1)], m[m.len() - 1]);
                let minutes = (m.len() - 1 - settle.min(m.len() - 1)) as f64 / FS_HZ / 60.0;
                (b - a) / self.plant.valve.norm_density_kg_m3 * 1e3 / minutes.max(1e-12)
            },
            fault: None,
        }
    }
}

/// Mean, sample standard deviation, min and max.
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct Stat {
    /// Mean.
    pub mean: f64,
    /// Sample standard deviation (0 for one value).
    pub std: f64,
    /// Smallest value.
    pub min: f64,
    /// Largest value.
    pub max: f64,
    /// Number of values.
    pub n: usize,
}

impl Stat {
    /// Statistics of `v`.
    pub fn of(v: &[f64]) -> Stat {
        let n = v.len();
        if n == 0 {
            return Stat {
                mean: f64::NAN,
                std: f64::NAN,
                min: f64::NAN,
                max: f64::NAN,
                n,
            };
        }
        let mean = v.iter().sum::<f64>() / n as f64;
        let std = if n > 1 {
            (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1) as f64).sqrt()
        } else {
            0.0
        };
        Stat {
            mean,
            std,
            min: v.iter().copied().fold(f64::INFINITY, f64::min),
            max: v.iter().copied().fold(f64::NEG_INFINITY, f64::max),
            n,
        }
    }

    /// Standard deviation relative to the mean, %.
    pub fn cv_pct(&self) -> f64 {
        self.std / self.mean.abs() * 100.0
    }
}

/// A cell (one signal, one configuration) over several seeds.
#[derive(Debug, Clone, Default, Serialize)]
pub struct CellStats {
    /// SEAT over the seeds (one value per seed).
    pub seat: Stat,
    /// Travel over all windows of all seeds, mm.
    pub travel_mm: Stat,
    /// Unweighted rms seat acceleration over the seeds, m/s².
    pub rms_seat_acc_m_s2: Stat,
    /// Operating-point offset over the seeds, mm.
    pub mean_offset_mm: Stat,
    /// Air consumption over the seeds, Nl/min.
    pub air_nl_min: Stat,
    /// The first fault, if any run had one.
    pub fault: Option<String>,
}

impl CellStats {
    /// Folds the runs of one cell.
    pub fn of(runs: &[RunMetrics]) -> CellStats {
        let seat: Vec<f64> = runs.iter().map(|r| r.seat).collect();
        let travel: Vec<f64> = runs.iter().flat_map(|r| r.travel_mm.clone()).collect();
        let rms: Vec<f64> = runs.iter().map(|r| r.rms_seat_acc_m_s2).collect();
        let off: Vec<f64> = runs.iter().map(|r| r.mean_offset_mm).collect();
        let air: Vec<f64> = runs.iter().map(|r| r.air_nl_min).collect();
        CellStats {
            seat: Stat::of(&seat),
            travel_mm: Stat::of(&travel),
            rms_seat_acc_m_s2: Stat::of(&rms),
            mean_offset_mm: Stat::of(&off),
            air_nl_min: Stat::of(&air),
            fault: runs.iter().find_map(|r| r.fault.clone()),
        }
    }
}

/// Runs `specs` over the cores (rayon), results in the order of `specs`, ticking `pb`.
pub fn run_all(specs: &[RunSpec], pb: Option<&ProgressBar>) -> Vec<RunMetrics> {
    specs
        .par_iter()
        .map(|s| {
            let m = s.run();
            if let Some(pb) = pb {
                pb.inc(1);
            }
            m
        })
        .collect()
}

/// A progress bar on stderr (hidden when stderr is not a terminal).
pub fn progress(len: u64, what: &str) -> ProgressBar {
    let pb = ProgressBar::new(len);
    pb.set_style(
        ProgressStyle::with_template(
            "{prefix} [{elapsed_precise}] {wide_bar} {pos}/{len} (eta {eta}) {msg}",
        )
        .expect("static template"),
    );
    pb.set_prefix(what.to_string());
    pb
}

/// A passive parameter the search may fit.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Knob {
    /// `damper_compression_n_s_m`.
    DamperCompression,
    /// `damper_rebound_n_s_m`.
    DamperRebound,
    /// `friction_n`.
    Friction,
    /// `friction_smoothing_m_s`.
    FrictionSmoothing,
    /// `stroke_m`.
    Stroke,
    /// `endstop_stiffness_n_m`.
    EndstopStiffness,
    /// `endstop_damping_n_s_m`.
    EndstopDamping,
}

impl Knob {
    /// The field of `PassiveParams`.
    pub fn field(self) -> &'static str {
        match self {
            Knob::DamperCompression => "damper_compression_n_s_m",
            Knob::DamperRebound => "damper_rebound_n_s_m",
            Knob::Friction => "friction_n",
            Knob::FrictionSmoothing => "friction_smoothing_m_s",
            Knob::Stroke => "stroke_m",
            Knob::EndstopStiffness => "endstop_stiffness_n_m",
            Knob::EndstopDamping => "endstop_damping_n_s_m",
        }
    }

    /// Search bounds (physical plausibility; all positive, the search is in log).
    pub fn bounds(self) -> (f64, f64) {
        match self {
            Knob::DamperCompression | Knob::DamperRebound => (10.0, 2.0e4),
            Knob::Friction => (0.1, 1000.0),
            Knob::FrictionSmoothing => (1e-3, 0.2),
            Knob::Stroke => (0.06, 0.20),
            Knob::EndstopStiffness => (1.0e3, 1.0e7),
            Knob::EndstopDamping => (1.0, 1.0e5),
        }
    }

    /// Reads the value from `p`.
    pub fn get(self, p: &PassiveParams) -> f64 {
        match self {
            Knob::DamperCompression => p.damper_compression_n_s_m,
            Knob::DamperRebound => p.damper_rebound_n_s_m,
            Knob::Friction => p.friction_n,
            Knob::FrictionSmoothing => p.friction_smoothing_m_s,
            Knob::Stroke => p.stroke_m,
            Knob::EndstopStiffness => p.endstop_stiffness_n_m,
            Knob::EndstopDamping => p.endstop_damping_n_s_m,
        }
    }

    /// Writes the value into `p`.
    pub fn set(self, p: &mut PassiveParams, v: f64) {
        match self {
            Knob::DamperCompression => p.damper_compression_n_s_m = v,
            Knob::DamperRebound => p.damper_rebound_n_s_m = v,
            Knob::Friction => p.friction_n = v,
            Knob::FrictionSmoothing => p.friction_smoothing_m_s = v,
            Knob::Stroke => p.stroke_m = v,
            Knob::EndstopStiffness => p.endstop_stiffness_n_m = v,
            Knob::EndstopDamping => p.endstop_damping_n_s_m = v,
        }
    }

    /// The clap name (kebab-case).
    pub fn flag_name(self) -> String {
        clap::ValueEnum::to_possible_value(&self)
            .map(|v| v.get_name().to_string())
            .unwrap_or_default()
    }
}

/// The parameters fitted by default (see [`CalibrateArgs::fit`]).
pub const DEFAULT_FIT: &[Knob] = &[Knob::DamperCompression, Knob::DamperRebound, Knob::Friction];

/// `seat calibrate`.
#[derive(Debug, Clone, clap::Args)]
pub struct CalibrateArgs {
    /// Analysed length of each run, s (after --settle). Travel is the mean peak-to-peak
    /// over consecutive 120 s windows (or the whole run if shorter).
    #[arg(long, default_value_t = 120.0)]
    pub duration: f64,
    /// Number of fixed seeds averaged per cell (seeds 1..=N).
    #[arg(long, default_value_t = 8)]
    pub seeds: usize,
    /// Largest number of cost evaluations (0: evaluate the start point only).
    #[arg(long, default_value_t = 250)]
    pub max_evals: usize,
    /// Parameters to fit, comma-separated; the others stay at the start values.
    #[arg(long, value_delimiter = ',', default_values_t = DEFAULT_FIT.to_vec())]
    pub fit: Vec<Knob>,
    /// Start values, comma-separated `field=value` (fields of [plant.passive]); default:
    /// the model's original placeholders (400, 600, 20, 0.01, 0.12, 2e5, 1e3).
    #[arg(long, value_delimiter = ',')]
    pub start: Vec<String>,
    /// Time dropped at the start of each run, s.
    #[arg(long, default_value_t = DEFAULT_SETTLE_S)]
    pub settle: f64,
    /// Output folder (calibration.json).
    #[arg(long)]
    pub out: PathBuf,
}

impl std::fmt::Display for Knob {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.flag_name())
    }
}

/// One cell of the fit against the paper.
#[derive(Debug, Clone, Serialize)]
pub struct CellFit {
    /// Signal.
    pub signal: String,
    /// Paper SEAT.
    pub paper_seat: f64,
    /// Our SEAT over the seeds.
    pub seat: Stat,
    /// Relative SEAT error, %.
    pub seat_err_pct: f64,
    /// Paper travel, mm.
    pub paper_travel_mm: f64,
    /// Our travel over the windows of all seeds, mm.
    pub travel_mm: Stat,
    /// Relative travel error, %.
    pub travel_err_pct: f64,
    /// Travel tolerance used in the cost, %.
    pub travel_tol_pct: f64,
    /// This cell's contribution (e_SEAT/tol)² + (e_travel/tol)².
    pub cost_term: f64,
}

/// Evaluates the passive column of Table 3 at `passive`.
pub struct Evaluator {
    /// Seeds.
    pub seeds: Vec<u64>,
    /// Analysed length, s.
    pub duration_s: f64,
    /// Dropped at the start, s.
    pub settle_s: f64,
}

impl Evaluator {
    /// The runs of one evaluation: 3 signals × seeds, passive, m = 100 kg.
    pub fn specs(&self, passive: &PassiveParams) -> Vec<RunSpec> {
        let plant = PlantParams {
            passive: *passive,
            ..PlantParams::default()
        };
        let mut v = Vec::new();
        for (sig, _, _) in TABLE3_PASSIVE {
            for &seed in &self.seeds {
                v.push(RunSpec {
                    plant,
                    law: LawParams::passive(),
                    signal: sig.to_string(),
                    seed,
                    settle_s: self.settle_s,
                    duration_s: self.duration_s,
                    window_s: TRAVEL_WINDOW_S,
                });
            }
        }
        v
    }

    /// Cost and per-cell table at `passive`; faults and invalid parameters cost 1e6.
    pub fn evaluate(&self, passive: &PassiveParams) -> (f64, Vec<CellFit>) {
        let plant = PlantParams {
            passive: *passive,
            ..PlantParams::default()
        };
        if plant.validate().is_err() {
            return (1e6, Vec::new());
        }
        let runs = run_all(&self.specs(passive), None);
        let n = self.seeds.len();
        let mut cells = Vec::new();
        let mut cost = 0.0;
        for (i, (sig, s_ref, d_ref)) in TABLE3_PASSIVE.iter().enumerate() {
            let st = CellStats::of(&runs[i * n..(i + 1) * n]);
            if st.fault.is_some() || !st.seat.mean.is_finite() || !st.travel_mm.mean.is_finite() {
                return (1e6, Vec::new());
            }
            let es = (st.seat.mean - s_ref) / s_ref;
            let ed = (st.travel_mm.mean - d_ref) / d_ref;
            let tol_d = TRAVEL_TOL.max(TRAVEL_TOL_MM / d_ref);
            let term = (es / SEAT_TOL).powi(2) + (ed / tol_d).powi(2);
            cost += term / TABLE3_PASSIVE.len() as f64;
            cells.push(CellFit {
                signal: sig.to_string(),
                paper_seat: *s_ref,
                seat: st.seat,
                seat_err_pct: es * 100.0,
                paper_travel_mm: *d_ref,
                travel_mm: st.travel_mm,
                travel_err_pct: ed * 100.0,
                travel_tol_pct: tol_d * 100.0,
                cost_term: term,
            });
        }
        (cost, cells)
    }
}

/// Result of [`nelder_mead`].
#[derive(Debug, Clone)]
pub struct NmResult {
    /// Best point.
    pub x: Vec<f64>,
    /// Cost there.
    pub f: f64,
    /// Evaluations used.
    pub evals: usize,
    /// Iterations.
    pub iterations: usize,
    /// Whether the tolerance was met (else the budget ran out).
    pub converged: bool,
}

/// Nelder–Mead simplex minimisation (Lagarias et al. 1998 coefficients: reflection 1,
/// expansion 2, contraction ½, shrink ½) from `x0` with initial steps `step` per
/// coordinate. Stops after `max_evals` evaluations, or when both the spread of the cost
/// over the simplex is below `f_tol` and every vertex is within `x_tol` of the best in
/// every coordinate.
pub fn nelder_mead(
    mut f: impl FnMut(&[f64]) -> f64,
    x0: &[f64],
    step: &[f64],
    max_evals: usize,
    f_tol: f64,
    x_tol: f64,
) -> NmResult {
    let n = x0.len();
    let mut evals = 0usize;
    let mut eval = |x: &[f64], evals: &mut usize| {
        *evals += 1;
        f(x)
    };
    let mut simplex: Vec<(Vec<f64>, f64)> = Vec::with_capacity(n + 1);
    let f0 = eval(x0, &mut evals);
    simplex.push((x0.to_vec(), f0));
    for i in 0..n {
        if evals >= max_evals {
            break;
        }
        let mut x = x0.to_vec();
        x[i] += step[i];
        let fx = eval(&x, &mut evals);
        simplex.push((x, fx));
    }
    let sort = |s: &mut Vec<(Vec<f64>, f64)>| s.sort_by(|a, b| a.1.total_cmp(&b.1));
    sort(&mut simplex);
    let mut iterations = 0;
    let mut converged = false;
    let lin = |a: &[f64], b: &[f64], t: f64| -> Vec<f64> {
        a.iter().zip(b).map(|(a, b)| a + t * (b - a)).collect()
    };
    while simplex.len() == n + 1 && evals < max_evals {
        let best = simplex[0].1;
        let worst = simplex[n].1;
        let spread_x = simplex[1..]
            .iter()
            .flat_map(|(x, _)| x.iter().zip(&simplex[0].0).map(|(a, b)| (a - b).abs()))
            .fold(0.0, f64::max);
        if worst - best <= f_tol && spread_x <= x_tol {
            converged = true;
            break;
        }
        iterations += 1;
        // Centroid of all but the worst.
        let mut c = vec![0.0; n];
        for (x, _) in &simplex[..n] {
            for (ci, xi) in c.iter_mut().zip(x) {
                *ci += xi / n as f64;
            }
        }
        let xw = simplex[n].0.clone();
        let xr = lin(&c, &xw, -1.0);
        let fr = eval(&xr, &mut evals);
        if fr < simplex[0].1 {
            let xe = lin(&c, &xw, -2.0);
            let fe = if evals < max_evals {
                eval(&xe, &mut evals)
            } else {
                f64::INFINITY
            };
            simplex[n] = if fe < fr { (xe, fe) } else { (xr, fr) };
        } else if fr < simplex[n - 1].1 {
            simplex[n] = (xr, fr);
        } else {
            // Contraction: outside if the reflection improved on the worst, else inside.
            let (xc, fc) = if fr < simplex[n].1 {
                let xc = lin(&c, &xw, -0.5);
                let fc = eval(&xc, &mut evals);
                (xc, fc)
            } else {
                let xc = lin(&c, &xw, 0.5);
                let fc = eval(&xc, &mut evals);
                (xc, fc)
            };
            if fc < fr.min(simplex[n].1) {
                simplex[n] = (xc, fc);
            } else {
                let x_best = simplex[0].0.clone();
                for v in simplex.iter_mut().skip(1) {
                    if evals >= max_evals {
                        break;
                    }
                    let x = lin(&x_best, &v.0, 0.5);
                    let fx = eval(&x, &mut evals);
                    *v = (x, fx);
                }
            }
        }
        sort(&mut simplex);
    }
    sort(&mut simplex);
    NmResult {
        x: simplex[0].0.clone(),
        f: simplex[0].1,
        evals,
        iterations,
        converged,
    }
}

/// Parses `--start field=value,…` over [`START`].
fn start_point(items: &[String]) -> anyhow::Result<PassiveParams> {
    let mut p = START;
    let knobs = [
        Knob::DamperCompression,
        Knob::DamperRebound,
        Knob::Friction,
        Knob::FrictionSmoothing,
        Knob::Stroke,
        Knob::EndstopStiffness,
        Knob::EndstopDamping,
    ];
    for it in items {
        let Some((k, v)) = it.split_once('=') else {
            bail!("--start {it}: expected field=value");
        };
        let Some(knob) = knobs
            .iter()
            .find(|n| n.field() == k.trim() || n.flag_name() == k.trim())
        else {
            bail!(
                "--start {it}: unknown field `{k}`; allowed: {}",
                knobs.map(|n| n.field()).join(", ")
            );
        };
        let v: f64 = v
            .trim()
            .parse()
            .map_err(|_| anyhow::anyhow!("--start {it}: `{v}` is not a number"))?;
        let (lo, hi) = knob.bounds();
        if !(v.is_finite() && v >= lo && v <= hi) {
            bail!("--start {it}: must be in [{lo}, {hi}]");
        }
        knob.set(&mut p, v);
    }
    Ok(p)
}

/// The TOML snippet of `p`.
pub fn toml_snippet(p: &PassiveParams) -> String {
    format!(
        "[plant.passive]\n\
         damper_compression_n_s_m = {}\n\
         damper_rebound_n_s_m = {}\n\
         friction_n = {}\n\
         friction_smoothing_m_s = {}\n\
         stroke_m = {}\n\
         endstop_stiffness_n_m = {}\n\
         endstop_damping_n_s_m = {}\n",
        p.damper_compression_n_s_m,
        p.damper_rebound_n_s_m,
        p.friction_n,
        p.friction_smoothing_m_s,
        p.stroke_m,
        p.endstop_stiffness_n_m,
        p.endstop_damping_n_s_m
    )
}

/// Rounds to 4 significant digits (what the fit resolves, and what goes into Default).
pub fn round_sig(v: f64, digits: i32) -> f64 {
    if v == 0.0 || !v.is_finite() {
        return v;
    }
    let e = v.abs().log10().floor() as i32;
    let scale = 10f64.powi(digits - 1 - e);
    (v * scale).round() / scale
}

/// Runs `seat calibrate`.
pub fn run(a: &CalibrateArgs) -> anyhow::Result<()> {
    if !(a.duration.is_finite() && (10.0..=3600.0).contains(&a.duration)) {
        bail!("--duration {}: must be in [10, 3600] s", a.duration);
    }
    if !(1..=64).contains(&a.seeds) {
        bail!("--seeds {}: must be in [1, 64]", a.seeds);
    }
    if a.max_evals > 10_000 {
        bail!("--max-evals {}: must be in [0, 10000]", a.max_evals);
    }
    if !(a.settle.is_finite() && (0.0..=60.0).contains(&a.settle)) {
        bail!("--settle {}: must be in [0, 60] s", a.settle);
    }
    if a.fit.is_empty() {
        bail!("--fit: name at least one parameter");
    }
    for (i, k) in a.fit.iter().enumerate() {
        if a.fit[..i].contains(k) {
            bail!("--fit: `{k}` given twice");
        }
    }
    let start = start_point(&a.start)?;
    std::fs::create_dir_all(&a.out).with_context(|| format!("--out {}", a.out.display()))?;

    let ev = Evaluator {
        seeds: (1..=a.seeds as u64).collect(),
        duration_s: a.duration,
        settle_s: a.settle,
    };
    let knobs = a.fit.clone();
    let to_params = |x: &[f64]| -> Option<PassiveParams> {
        let mut p = start;
        for (k, &xi) in knobs.iter().zip(x) {
            let v = xi.exp();
            let (lo, hi) = k.bounds();
            if !(lo..=hi).contains(&v) {
                return None;
            }
            k.set(&mut p, v);
        }
        Some(p)
    };
    let x0: Vec<f64> = knobs.iter().map(|k| k.get(&start).ln()).collect();
    let step = vec![0.5_f64; knobs.len()]; // ×1.65 per coordinate.
    let pb = progress(a.max_evals.max(1) as u64, "calibrate");
    let t0 = std::time::Instant::now();
    let mut best = f64::INFINITY;
    let mut history: Vec<serde_json::Value> = Vec::new();
    let nm = if a.max_evals == 0 {
        NmResult {
            x: x0.clone(),
            f: f64::NAN,
            evals: 0,
            iterations: 0,
            converged: false,
        }
    } else {
        nelder_mead(
            |x| {
                let c = match to_params(x) {
                    Some(p) => ev.evaluate(&p).0,
                    None => 1e6,
                };
                if c < best {
                    best = c;
                    pb.set_message(format!("best cost {best:.4}"));
                }
                history.push(json!({
                    "x": knobs.iter().zip(x).map(|(k, v)| (k.field().to_string(), json!(v.exp()))).collect::<serde_json::Map<_, _>>(),
                    "cost": c,
                }));
                pb.inc(1);
                c
            },
            &x0,
            &step,
            a.max_evals,
            1e-4,
            1e-3,
        )
    };
    pb.finish_and_clear();
    // Round what goes into Default to 4 significant digits and report the cost there.
    let mut fitted = to_params(&nm.x).unwrap_or(start);
    for k in &knobs {
        let v = round_sig(k.get(&fitted), 4);
        k.set(&mut fitted, v);
    }
    let (cost, cells) = ev.evaluate(&fitted);
    let (start_cost, start_cells) = ev.evaluate(&start);
    let elapsed = t0.elapsed().as_secs_f64();

    let invoked: Vec<String> = std::iter::once("seat".to_string())
        .chain(std::env::args().skip(1))
        .collect();
    let canonical = format!(
        "seat calibrate --duration {} --seeds {} --max-evals {} --fit {} --settle {}{} --out {}",
        a.duration,
        a.seeds,
        a.max_evals,
        knobs
            .iter()
            .map(|k| k.flag_name())
            .collect::<Vec<_>>()
            .join(","),
        a.settle,
        if a.start.is_empty() {
            String::new()
        } else {
            format!(" --start {}", a.start.join(","))
        },
        a.out.display()
    );
    let fixed: Vec<&str> = [
        Knob::DamperCompression,
        Knob::DamperRebound,
        Knob::Friction,
        Knob::FrictionSmoothing,
        Knob::Stroke,
        Knob::EndstopStiffness,
        Knob::EndstopDamping,
    ]
    .iter()
    .filter(|k| !knobs.contains(k))
    .map(|k| k.field())
    .collect();
    let doc = json!({
        "fitted": fitted,
        "fitted_fields": knobs.iter().map(|k| k.field()).collect::<Vec<_>>(),
        "fixed_fields": fixed,
        "start": start,
        "cost": cost,
        "cost_definition": "mean over WNP/EM3/EM6 of (e_SEAT/0.05)^2 + (e_travel/max(0.10, 2 mm/paper))^2, e = (ours - paper)/paper; ours = mean over seeds",
        "start_cost": start_cost,
        "cells": cells,
        "start_cells": start_cells,
        "target": "passive column of Table 3, m = 100 kg (never the active column or Table 4)",
        "seeds": ev.seeds,
        "duration_s": a.duration,
        "settle_s": a.settle,
        "travel_window_s": TRAVEL_WINDOW_S.min(a.duration),
        "optimiser": {
            "method": "Nelder-Mead in ln(parameter), initial step 0.5",
            "evals": nm.evals,
            "iterations": nm.iterations,
            "converged": nm.converged,
            "cost_unrounded": nm.f,
        },
        "history": history,
        "wall_time_s": elapsed,
        "command": invoked.join(" "),
        "canonical_command": canonical,
    });
    let path = a.out.join("calibration.json");
    std::fs::write(&path, serde_json::to_string_pretty(&doc)? + "\n")
        .with_context(|| format!("writing {}", path.display()))?;

    println!(
        "calibrate: cost {cost:.4} (start {start_cost:.4}) after {} evaluations{} in {elapsed:.0} s",
        nm.evals,
        if nm.converged { ", converged" } else { "" }
    );
    println!(
        "{:<5} {:>7} {:>7} {:>7}   {:>8} {:>8} {:>7}",
        "", "SEAT", "paper", "err%", "travel", "paper", "err%"
    );
    for c in &cells {
        println!(
            "{:<5} {:>7.3} {:>7.3} {:>+7.1}   {:>8.1} {:>8.1} {:>+7.1}   (SEAT sd {:.3}, travel sd {:.1} mm)",
            c.signal,
            c.seat.mean,
            c.paper_seat,
            c.seat_err_pct,
            c.travel_mm.mean,
            c.paper_travel_mm,
            c.travel_err_pct,
            c.seat.std,
            c.travel_mm.std
        );
    }
    println!("\n{}", toml_snippet(&fitted));
    println!("→ {}", path.display());
    Ok(())
}
