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

use indicatif::{ProgressBar, ProgressStyle};
use rayon::prelude::*;
use seat_controller::LawParams;
use seat_plant::excitation::{Excitation, SignalSpec};
use seat_plant::params::{PassiveParams, PlantParams};
use seat_run::report::FS_HZ;
use serde::Serialize;
use std::path::PathBuf;

mod nelder_mead;
mod run;

pub use nelder_mead::{NmResult, nelder_mead};
pub use run::run;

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
pub use seat_protocol::clock::DEFAULT_SETTLE_S;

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
    /// Every knob, in the order of [`PassiveParams`]'s fields.
    pub const ALL: [Knob; 7] = [
        Knob::DamperCompression,
        Knob::DamperRebound,
        Knob::Friction,
        Knob::FrictionSmoothing,
        Knob::Stroke,
        Knob::EndstopStiffness,
        Knob::EndstopDamping,
    ];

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
