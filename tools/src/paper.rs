//! `seat paper`: reproduces the paper's simulation results with the calibrated model —
//! Table 3 (SEAT and maximum relative displacement, passive and active, WNP / EM3 / EM6
//! at m̄ = 100 kg), Table 4 (their variation over m = 50…150 kg), and Figs 3, 6–10 as SVG.
//!
//! Only the passive column of Table 3 was used to identify the model (`seat calibrate`);
//! the active column, Table 4 and the figures are predictions.
//!
//! Definitions (standards.md §3, §5):
//! - SEAT of a run: Wk-weighted rms seat over floor acceleration after the settle time,
//!   averaged over the seeds.
//! - Maximum relative displacement: peak-to-peak of x − x_s over consecutive windows of
//!   `--travel-window` seconds (120 s by default; an ISO 7096 test run is a minute or two),
//!   averaged over all windows of all seeds. It is an extreme value: it grows with the
//!   window and scatters from window to window, so the window is stated and the scatter
//!   reported.
//! - Δ of Table 4: (max − min) over the masses / value at m̄ × 100 %
//!   ([`seat_metrics::robustness_pct`]).
//!
//! The seeds (1001…) differ from the calibration's (1…), so the passive column is an
//! out-of-sample check of the fit as well.

mod compute;
mod json;
mod kinematic;
mod markdown;
mod report;

pub use compute::compute;
pub use json::to_json;
pub use kinematic::{ForcePoint, prescribed_sine};

use crate::calibrate::{CellStats, Stat};
use anyhow::{Context, bail};
use seat_controller::LawParams;
use seat_plant::params::PlantParams;
use serde::Serialize;
use std::path::PathBuf;

/// The three signals of the paper.
pub const SIGNALS: [&str; 3] = ["WNP", "EM3", "EM6"];

/// The paper's Table 3: (signal, passive SEAT, passive mm, active SEAT, active mm).
pub const TABLE3: [(&str, f64, f64, f64, f64); 3] = [
    ("WNP", 0.484, 71.0, 0.356, 69.0),
    ("EM3", 0.766, 84.0, 0.491, 74.0),
    ("EM6", 0.389, 10.0, 0.349, 13.0),
];

/// The paper's Table 4: (signal, passive ΔSEAT %, passive Δdisp %, active ΔSEAT %,
/// active Δdisp %).
pub const TABLE4: [(&str, f64, f64, f64, f64); 3] = [
    ("WNP", 61.0, 78.0, 25.0, 16.0),
    ("EM3", 27.0, 51.0, 7.0, 24.0),
    ("EM6", 94.0, 20.0, 57.0, 33.0),
];

/// Nominal mass m̄, kg.
pub const NOMINAL_MASS_KG: f64 = 100.0;

/// Masses of Table 4 / Fig 10 (m̄·(1 + Δm), Δm = −0.5, −0.25, 0, 0.25, 0.5), kg.
pub const MASSES_KG: [f64; 5] = [50.0, 75.0, 100.0, 125.0, 150.0];

/// Fig 3: K1 values (the paper's 0.2…0.6 V·s²/m).
pub const FIG3_K1: [f64; 5] = [0.2, 0.3, 0.4, 0.5, 0.6];

/// Fig 3: (K2, K3) pairs inside the paper's ranges (K2 1–5 V·s/m, K3 1–7 V/m), the middle
/// one the paper's choice.
pub const FIG3_K2_K3: [(f64, f64); 3] = [(1.0, 2.0), (2.222, 4.444), (5.0, 7.0)];

/// Fig 7: prescribed amplitude ±0.05 m (0.1 m peak to peak, the paper's "0.1 m"; ±0.1 m
/// would leave the ≈ 0.12 m stroke), frequencies and masses.
pub const FIG7_AMP_M: f64 = 0.05;
/// Fig 7 frequencies, Hz.
pub const FIG7_FREQ_HZ: [f64; 2] = [0.001, 1.0];
/// Fig 7 masses, kg.
pub const FIG7_MASSES_KG: [f64; 3] = [50.0, 100.0, 150.0];

/// Welch segment for the spectra (8.192 s, 0.12 Hz bins).
pub const SEGMENT: usize = 8192;

/// Table 3 goal: SEAT within ±5 %.
pub const GOAL_SEAT_PCT: f64 = 5.0;
/// Table 3 goal: displacement within ±10 % …
pub const GOAL_DISP_PCT: f64 = 10.0;
/// … or ±2 mm for EM6.
pub const GOAL_DISP_MM_EM6: f64 = 2.0;
/// Table 4 goal: each Δ within ±10 points.
pub const GOAL_DELTA_PTS: f64 = 10.0;

/// `seat paper`.
#[derive(Debug, Clone, clap::Args)]
pub struct PaperArgs {
    /// Output folder (paper.json, paper.md, SVG figures).
    #[arg(long)]
    pub out: PathBuf,
    /// Analysed length of each run after --settle, s (SEAT over all of it).
    #[arg(long, default_value_t = 1200.0)]
    pub duration: f64,
    /// Seeds averaged per cell (1001…1000+N).
    #[arg(long, default_value_t = 8)]
    pub seeds: usize,
    /// Window of one peak-to-peak travel, s.
    #[arg(long, default_value_t = 120.0)]
    pub travel_window: f64,
    /// Time dropped at the start of each run, s.
    #[arg(long, default_value_t = crate::calibrate::DEFAULT_SETTLE_S)]
    pub settle: f64,
    /// A TOML file with [plant] / [controller] (default: the built-in defaults).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Short runs (20 s, 2 seeds, masses 50/100/150, coarse Fig 7) for smoke tests;
    /// overrides --duration, --seeds and --travel-window.
    #[arg(long)]
    pub quick: bool,
}

/// Resolved settings.
#[derive(Debug, Clone, Serialize)]
pub struct Settings {
    /// Analysed length of a run, s.
    pub duration_s: f64,
    /// Settle time, s.
    pub settle_s: f64,
    /// Travel window, s.
    pub travel_window_s: f64,
    /// Seeds.
    pub seeds: Vec<u64>,
    /// Seeds of Fig 3.
    pub fig3_seeds: Vec<u64>,
    /// Masses of Table 4, kg.
    pub masses_kg: Vec<f64>,
    /// Quick mode.
    pub quick: bool,
    /// Plant at m̄.
    pub plant: PlantParams,
    /// Active law.
    pub controller: LawParams,
    /// Steps per period of Fig 7.
    pub fig7_steps_per_period: usize,
    /// Prefix lengths of the scatter study, s.
    pub prefix_lengths_s: Vec<f64>,
}

/// Spectra of one run (analysed part).
#[derive(Debug, Clone, Default)]
pub struct Spectra {
    /// Floor PSD, (m/s²)²/Hz.
    pub floor_psd: Vec<(f64, f64)>,
    /// Seat PSD, (m/s²)²/Hz.
    pub seat_psd: Vec<(f64, f64)>,
    /// |H1| seat / floor.
    pub transmissibility: Vec<(f64, f64)>,
}

/// SEAT and travel of the first `length_s` seconds after the settle time.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Prefix {
    /// Length, s.
    pub length_s: f64,
    /// SEAT over it.
    pub seat: f64,
    /// Peak-to-peak travel over it, mm.
    pub travel_mm: f64,
}

/// Passive or active.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// All gains zero.
    Passive,
    /// The law of Table A1.
    Active,
}

impl Mode {
    /// Key in paper.json.
    pub fn key(self) -> &'static str {
        match self {
            Mode::Passive => "passive",
            Mode::Active => "active",
        }
    }
}

/// One (signal, mode, mass) over the seeds.
#[derive(Debug, Clone)]
pub struct Cell {
    /// Signal.
    pub signal: &'static str,
    /// Mode.
    pub mode: Mode,
    /// Mass, kg.
    pub mass_kg: f64,
    /// The seeds' statistics.
    pub stats: CellStats,
    /// Per-seed SEAT.
    pub seat_by_seed: Vec<f64>,
    /// Per-seed mean travel over its windows, mm.
    pub travel_by_seed_mm: Vec<f64>,
    /// Spectra of the first seed (m = 50, 100, 150 only).
    pub spectra: Option<Spectra>,
    /// Prefix study per seed (m̄ only).
    pub prefixes: Vec<Vec<Prefix>>,
}

/// A Fig 3 point.
#[derive(Debug, Clone, Serialize)]
pub struct Fig3Point {
    /// K1, V·s²/m.
    pub k1: f64,
    /// K2, V·s/m.
    pub k2: f64,
    /// K3, V/m.
    pub k3: f64,
    /// Unweighted rms seat acceleration, m/s² (mean over seeds).
    pub rms_seat_acc_m_s2: f64,
    /// Mean travel, mm.
    pub max_rel_disp_mm: f64,
    /// SEAT.
    pub seat: f64,
    /// Fault, if any.
    pub fault: Option<String>,
}

/// Everything `seat paper` computed.
#[derive(Debug, Clone)]
pub struct PaperResults {
    /// Settings.
    pub settings: Settings,
    /// All cells.
    pub cells: Vec<Cell>,
    /// Fig 3.
    pub fig3: Vec<Fig3Point>,
    /// Fig 3 passive reference (rms m/s², travel mm).
    pub fig3_passive: (f64, f64),
    /// Fig 7: (freq, mass, last period).
    pub fig7: Vec<(f64, f64, Vec<ForcePoint>)>,
    /// Wall time of the computation, s.
    pub wall_s: f64,
}

impl PaperResults {
    /// The cell of (signal, mode, mass).
    pub fn cell(&self, signal: &str, mode: Mode, mass_kg: f64) -> Option<&Cell> {
        self.cells
            .iter()
            .find(|c| c.signal == signal && c.mode == mode && c.mass_kg == mass_kg)
    }
}

fn resolve(a: &PaperArgs) -> anyhow::Result<Settings> {
    let (mut duration, mut seeds, mut window) = (a.duration, a.seeds, a.travel_window);
    if !(duration.is_finite() && (10.0..=7200.0).contains(&duration)) {
        bail!("--duration {duration}: must be in [10, 7200] s");
    }
    if !(1..=64).contains(&seeds) {
        bail!("--seeds {seeds}: must be in [1, 64]");
    }
    if !(window.is_finite() && window >= 5.0 && window <= duration) {
        bail!("--travel-window {window}: must be in [5, --duration = {duration}] s");
    }
    if !(a.settle.is_finite() && (0.0..=60.0).contains(&a.settle)) {
        bail!("--settle {}: must be in [0, 60] s", a.settle);
    }
    let (plant, law) = match &a.config {
        Some(p) => {
            let text = seat_protocol::files::read_config_file("--config", p)
                .map_err(anyhow::Error::msg)?;
            let plant = PlantParams::from_toml_str(&text)
                .with_context(|| format!("--config {}", p.display()))?;
            let law = LawParams::from_toml_str(&text)
                .with_context(|| format!("--config {}", p.display()))?;
            (plant, law)
        }
        None => (PlantParams::default(), LawParams::default()),
    };
    if law.is_passive() {
        bail!("--config: the [controller] gains are all zero; the active column needs a law");
    }
    let mut masses = MASSES_KG.to_vec();
    let mut steps = 100_000;
    if a.quick {
        duration = 20.0;
        seeds = 2;
        window = 20.0;
        masses = vec![50.0, 100.0, 150.0];
        steps = 4_000;
    }
    let plant = PlantParams {
        mass_kg: NOMINAL_MASS_KG,
        ..plant
    };
    for &m in &masses {
        PlantParams {
            mass_kg: m,
            ..plant
        }
        .validate()
        .map_err(|e| anyhow::anyhow!("mass {m} kg: {e}"))?;
    }
    let mut prefix_lengths: Vec<f64> = [30.0, 60.0, 120.0, 300.0, 600.0, 1200.0, 2400.0]
        .into_iter()
        .filter(|&l| l < duration)
        .collect();
    prefix_lengths.push(duration);
    let seeds: Vec<u64> = (1001..1001 + seeds as u64).collect();
    Ok(Settings {
        duration_s: duration,
        settle_s: a.settle,
        travel_window_s: window,
        fig3_seeds: seeds.iter().copied().take(2).collect(),
        seeds,
        masses_kg: masses,
        quick: a.quick,
        plant,
        controller: law,
        fig7_steps_per_period: steps,
        prefix_lengths_s: prefix_lengths,
    })
}

/// Percentage error of `ours` against `paper`.
pub fn err_pct(ours: f64, paper: f64) -> f64 {
    (ours - paper) / paper * 100.0
}

/// Table 3 goal for one displacement cell.
pub fn disp_ok(signal: &str, ours: f64, paper: f64) -> bool {
    err_pct(ours, paper).abs() <= GOAL_DISP_PCT
        || (signal == "EM6" && (ours - paper).abs() <= GOAL_DISP_MM_EM6)
}

/// Δ of one index over the masses (mean over seeds at each mass), and its scatter over
/// seeds (Δ computed seed by seed).
pub fn delta(res: &PaperResults, signal: &str, mode: Mode, travel: bool) -> (f64, f64) {
    let masses = &res.settings.masses_kg;
    let cells: Vec<&Cell> = masses
        .iter()
        .filter_map(|&m| res.cell(signal, mode, m))
        .collect();
    let i_nom = masses
        .iter()
        .position(|&m| m == NOMINAL_MASS_KG)
        .unwrap_or(0);
    let pick = |c: &Cell| {
        if travel {
            c.stats.travel_mm.mean
        } else {
            c.stats.seat.mean
        }
    };
    let vals: Vec<f64> = cells.iter().map(|c| pick(c)).collect();
    let d = seat_metrics::robustness_pct(&vals, vals.get(i_nom).copied().unwrap_or(f64::NAN));
    let per_seed: Vec<f64> = (0..res.settings.seeds.len())
        .map(|k| {
            let v: Vec<f64> = cells
                .iter()
                .map(|c| {
                    if travel {
                        c.travel_by_seed_mm[k]
                    } else {
                        c.seat_by_seed[k]
                    }
                })
                .collect();
            seat_metrics::robustness_pct(&v, v[i_nom])
        })
        .collect();
    (d, Stat::of(&per_seed).std)
}

/// Runs `seat paper`.
pub fn run(a: &PaperArgs) -> anyhow::Result<()> {
    let t0 = std::time::Instant::now();
    let settings = resolve(a)?;
    std::fs::create_dir_all(&a.out).with_context(|| format!("--out {}", a.out.display()))?;
    let res = compute(&settings);
    let command: String = std::iter::once("seat".to_string())
        .chain(std::env::args().skip(1))
        .collect::<Vec<_>>()
        .join(" ");
    report::write_figures(&a.out, &res)?;
    let json = to_json(&res, &command);
    let path = a.out.join("paper.json");
    std::fs::write(&path, serde_json::to_string_pretty(&json)? + "\n")
        .with_context(|| format!("writing {}", path.display()))?;
    let md = markdown::markdown(&res, &json, &command, t0.elapsed().as_secs_f64());
    std::fs::write(a.out.join("paper.md"), &md)
        .with_context(|| format!("writing {}", a.out.join("paper.md").display()))?;
    print!("{}", report::summary(&res));
    println!(
        "paper: {} runs of {} s in {:.1} s → {}",
        res.cells.len() * settings.seeds.len() + res.fig3.len() * settings.fig3_seeds.len(),
        settings.duration_s + settings.settle_s,
        t0.elapsed().as_secs_f64(),
        a.out.display()
    );
    Ok(())
}
