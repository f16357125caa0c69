//! The objectives of `seat optimize` on the in-process seat: every design runs the same
//! scenarios (signal × mass × seed, common random numbers), each through
//! [`crate::sim::simulate_traces`] and the metrics of [`crate::calibrate::RunSpec`]
//! (SEAT, peak-to-peak travel, air as `seat paper` computes them), plus the end-stop
//! excursion beyond the stroke.

use crate::calibrate::RunSpec;
use rayon::prelude::*;
use seat_controller::LawParams;
use seat_plant::excitation::{Excitation, SignalSpec};
use seat_plant::model::SeatModel;
use seat_plant::params::PlantParams;
use seat_run::report::FS_HZ;
use serde::Serialize;

/// One scenario: a signal at a mass with a seed, under given plant and tick conditions.
#[derive(Debug, Clone)]
pub struct Scenario {
    /// Signal name.
    pub signal: String,
    /// Mass, kg.
    pub mass_kg: f64,
    /// Seed of the floor record.
    pub seed: u64,
    /// Extra loop delay, ticks.
    pub delay_ticks: usize,
    /// The plant (mass applied).
    pub plant: PlantParams,
    /// Index of its floor record in [`Scenarios::floors`].
    floor: usize,
}

/// A set of scenarios with their floor records generated once.
#[derive(Debug, Clone)]
pub struct Scenarios {
    /// The scenarios, signal-major, then mass, then seed.
    pub list: Vec<Scenario>,
    /// Floor records, one per (signal, seed).
    floors: Vec<Vec<f64>>,
    /// Settle time, s.
    pub settle_s: f64,
    /// Analysed length, s.
    pub duration_s: f64,
    /// Signals in order.
    pub signals: Vec<String>,
    /// Masses in order, kg.
    pub masses_kg: Vec<f64>,
    /// Seeds in order.
    pub seeds: Vec<u64>,
    /// Clearance kept from each end stop, mm (see [`Grid::stroke_margin_mm`]).
    pub stroke_margin_mm: f64,
}

/// What the grid is made of.
#[derive(Debug, Clone)]
pub struct Grid<'a> {
    /// Signals.
    pub signals: &'a [String],
    /// Masses, kg.
    pub masses_kg: &'a [f64],
    /// Seeds.
    pub seeds: &'a [u64],
    /// Settle, s.
    pub settle_s: f64,
    /// Analysed length, s.
    pub duration_s: f64,
    /// Plant at the nominal mass.
    pub plant: PlantParams,
    /// Extra loop delay, ticks.
    pub delay_ticks: usize,
    /// Clearance the run must keep from each end stop, mm: `endstop_mm` counts the
    /// excursion beyond the stroke shortened by this at both ends (0: real contact).
    pub stroke_margin_mm: f64,
}

impl Scenarios {
    /// Every signal × mass × seed of `g`, with the floors generated.
    pub fn new(g: &Grid<'_>) -> anyhow::Result<Scenarios> {
        let n = ((g.settle_s + g.duration_s) * FS_HZ).round() as usize + 1;
        let mut floors = Vec::new();
        let mut list = Vec::new();
        for signal in g.signals {
            let spec =
                SignalSpec::by_name(signal).map_err(|e| anyhow::anyhow!("signal {signal}: {e}"))?;
            let first = floors.len();
            for &seed in g.seeds {
                floors.push(Excitation::generate(&spec, seed, FS_HZ, n)?);
            }
            for &mass_kg in g.masses_kg {
                let plant = PlantParams { mass_kg, ..g.plant };
                plant
                    .validate()
                    .map_err(|e| anyhow::anyhow!("mass {mass_kg} kg: {e}"))?;
                for (i, &seed) in g.seeds.iter().enumerate() {
                    list.push(Scenario {
                        signal: signal.clone(),
                        mass_kg,
                        seed,
                        delay_ticks: g.delay_ticks,
                        plant,
                        floor: first + i,
                    });
                }
            }
        }
        Ok(Scenarios {
            list,
            floors,
            settle_s: g.settle_s,
            duration_s: g.duration_s,
            signals: g.signals.to_vec(),
            masses_kg: g.masses_kg.to_vec(),
            seeds: g.seeds.to_vec(),
            stroke_margin_mm: g.stroke_margin_mm,
        })
    }

    /// Runs one scenario with `law`.
    pub fn run(&self, i: usize, law: &LawParams) -> ScenarioOut {
        let s = &self.list[i];
        let spec = RunSpec {
            plant: s.plant,
            law: *law,
            signal: s.signal.clone(),
            seed: s.seed,
            settle_s: self.settle_s,
            duration_s: self.duration_s,
            window_s: self.duration_s,
        };
        let t = match crate::sim::simulate_traces(
            &s.plant,
            law,
            &self.floors[s.floor],
            s.delay_ticks,
        ) {
            Ok(t) => t,
            Err(_) => return ScenarioOut::fault(),
        };
        let m = spec.metrics(&t);
        let (lo, hi) = SeatModel::new(s.plant).stroke_limits_m();
        let (lo, hi) = (
            lo + self.stroke_margin_mm * 1e-3,
            hi - self.stroke_margin_mm * 1e-3,
        );
        let excursion_m = t
            .rel_disp_m
            .iter()
            .map(|&z| (lo - z).max(z - hi))
            .fold(f64::NEG_INFINITY, f64::max);
        ScenarioOut {
            seat: m.seat,
            travel_mm: m.travel_mm.first().copied().unwrap_or(f64::NAN),
            air_nl_min: m.air_nl_min,
            mean_offset_mm: m.mean_offset_mm,
            endstop_mm: (excursion_m * 1e3).max(0.0),
        }
    }

    /// Every scenario with `law` (in parallel, results in order).
    pub fn evaluate(&self, law: &LawParams) -> Evaluation {
        let outs: Vec<ScenarioOut> = (0..self.list.len())
            .into_par_iter()
            .map(|i| self.run(i, law))
            .collect();
        Evaluation::of(self, outs)
    }

    /// Every scenario with `law`, one after the other (for callers already parallel).
    pub fn evaluate_serial(&self, law: &LawParams) -> Evaluation {
        let outs = (0..self.list.len()).map(|i| self.run(i, law)).collect();
        Evaluation::of(self, outs)
    }
}

/// What one scenario gives.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct ScenarioOut {
    /// SEAT over the analysed part.
    pub seat: f64,
    /// Peak-to-peak travel over the analysed part, mm.
    pub travel_mm: f64,
    /// Air consumption, Nl/min.
    pub air_nl_min: f64,
    /// Mean ride height above the set height, mm.
    pub mean_offset_mm: f64,
    /// Largest excursion beyond the stroke less the scenarios' margin (end-stop
    /// contact when the margin is 0), mm; 0 when none.
    pub endstop_mm: f64,
}

impl ScenarioOut {
    fn fault() -> ScenarioOut {
        ScenarioOut {
            seat: f64::NAN,
            travel_mm: f64::NAN,
            air_nl_min: f64::NAN,
            mean_offset_mm: f64::NAN,
            endstop_mm: f64::INFINITY,
        }
    }
}

/// One (signal, mass) over the seeds: means.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct CellOut {
    /// Mean SEAT.
    pub seat: f64,
    /// Mean travel, mm.
    pub travel_mm: f64,
    /// Mean air, Nl/min.
    pub air_nl_min: f64,
    /// Mean ride-height offset, mm.
    pub mean_offset_mm: f64,
    /// Largest end-stop excursion over the seeds, mm.
    pub endstop_mm: f64,
}

/// A design's results over a scenario set.
#[derive(Debug, Clone, Serialize)]
pub struct Evaluation {
    /// Signals (rows of `cells`).
    pub signals: Vec<String>,
    /// Masses (columns of `cells`), kg.
    pub masses_kg: Vec<f64>,
    /// cells[signal][mass].
    pub cells: Vec<Vec<CellOut>>,
}

/// Mean of the values (NaN-propagating; 0 values: NaN).
pub fn mean_of(v: impl Iterator<Item = f64>) -> f64 {
    let (s, n) = v.fold((0.0, 0usize), |(s, n), x| (s + x, n + 1));
    s / n as f64
}

impl Evaluation {
    fn of(sc: &Scenarios, outs: Vec<ScenarioOut>) -> Evaluation {
        let ns = sc.seeds.len();
        let nm = sc.masses_kg.len();
        let cells = (0..sc.signals.len())
            .map(|si| {
                (0..nm)
                    .map(|mi| {
                        let o = &outs[(si * nm + mi) * ns..(si * nm + mi + 1) * ns];
                        CellOut {
                            seat: mean_of(o.iter().map(|x| x.seat)),
                            travel_mm: mean_of(o.iter().map(|x| x.travel_mm)),
                            air_nl_min: mean_of(o.iter().map(|x| x.air_nl_min)),
                            mean_offset_mm: mean_of(o.iter().map(|x| x.mean_offset_mm)),
                            endstop_mm: o.iter().map(|x| x.endstop_mm).fold(0.0, f64::max),
                        }
                    })
                    .collect()
            })
            .collect();
        Evaluation {
            signals: sc.signals.clone(),
            masses_kg: sc.masses_kg.clone(),
            cells,
        }
    }

    /// Worst-case (largest) SEAT of a signal over the masses.
    pub fn worst_seat(&self, si: usize) -> f64 {
        self.cells[si]
            .iter()
            .map(|c| c.seat)
            .fold(f64::NEG_INFINITY, f64::max)
    }

    /// Mean SEAT of a signal over the masses.
    pub fn mean_seat(&self, si: usize) -> f64 {
        mean_of(self.cells[si].iter().map(|c| c.seat))
    }

    /// Δ SEAT of Table 4 of a signal: (max − min) over the masses / value at m̄, %
    /// ([`seat_metrics::robustness_pct`]); m̄ = the mass nearest 100 kg.
    pub fn delta_seat_pct(&self, si: usize) -> f64 {
        let v: Vec<f64> = self.cells[si].iter().map(|c| c.seat).collect();
        let nom = self
            .masses_kg
            .iter()
            .enumerate()
            .min_by(|a, b| {
                (a.1 - crate::paper::NOMINAL_MASS_KG)
                    .abs()
                    .total_cmp(&(b.1 - crate::paper::NOMINAL_MASS_KG).abs())
            })
            .map(|(i, _)| i)
            .unwrap_or(0);
        seat_metrics::robustness_pct(&v, v[nom])
    }

    /// Largest travel over every cell, mm.
    pub fn max_travel_mm(&self) -> f64 {
        self.all()
            .map(|c| c.travel_mm)
            .fold(f64::NEG_INFINITY, f64::max)
    }

    /// Mean air consumption over every cell, Nl/min.
    pub fn mean_air_nl_min(&self) -> f64 {
        mean_of(self.all().map(|c| c.air_nl_min))
    }

    /// Largest end-stop excursion, mm (0: no contact).
    pub fn endstop_mm(&self) -> f64 {
        self.all().map(|c| c.endstop_mm).fold(0.0, f64::max)
    }

    /// True when a run faulted or produced a non-finite figure.
    pub fn faulted(&self) -> bool {
        self.all()
            .any(|c| !(c.seat.is_finite() && c.travel_mm.is_finite() && c.air_nl_min.is_finite()))
    }

    fn all(&self) -> impl Iterator<Item = &CellOut> {
        self.cells.iter().flatten()
    }
}

/// The objectives (all minimised) of a design against the reference (the paper's gains
/// on the same scenarios).
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Objectives {
    /// Mean over the signals of worst-case SEAT over the masses / the reference's.
    pub worst_seat_ratio: f64,
    /// Mean over signals and masses of SEAT / the reference's.
    pub mean_seat_ratio: f64,
    /// Largest SEAT / reference SEAT over every (signal, mass): ≤ 1 means no cell is
    /// worse than the reference's (dominance in SEAT).
    pub dominance: f64,
    /// Largest peak-to-peak travel, mm.
    pub travel_mm: f64,
    /// Mean air consumption, Nl/min.
    pub air_nl_min: f64,
    /// Mean over the signals of Δ SEAT (Table 4), %.
    pub delta_seat_pct: f64,
    /// End-stop excursion, mm (the hard constraint: must be 0).
    pub endstop_mm: f64,
}

/// Number of objectives handed to the optimiser.
pub const N_OBJECTIVES: usize = 6;

impl Objectives {
    /// The objectives of `e` against `reference` (same scenarios).
    pub fn of(e: &Evaluation, reference: &Evaluation) -> Objectives {
        let ns = e.signals.len();
        let ratio = |a: f64, b: f64| a / b;
        let worst = mean_of((0..ns).map(|s| ratio(e.worst_seat(s), reference.worst_seat(s))));
        let cell_ratios: Vec<f64> = (0..ns)
            .flat_map(|s| {
                (0..e.masses_kg.len())
                    .map(move |m| ratio(e.cells[s][m].seat, reference.cells[s][m].seat))
            })
            .collect();
        let bad = e.faulted();
        let or_inf = |v: f64| {
            if bad || !v.is_finite() {
                f64::INFINITY
            } else {
                v
            }
        };
        Objectives {
            worst_seat_ratio: or_inf(worst),
            mean_seat_ratio: or_inf(mean_of(cell_ratios.iter().copied())),
            dominance: or_inf(
                cell_ratios
                    .iter()
                    .copied()
                    .fold(f64::NEG_INFINITY, f64::max),
            ),
            travel_mm: or_inf(e.max_travel_mm()),
            air_nl_min: or_inf(e.mean_air_nl_min()),
            delta_seat_pct: or_inf(mean_of((0..ns).map(|s| e.delta_seat_pct(s)))),
            endstop_mm: if bad { f64::INFINITY } else { e.endstop_mm() },
        }
    }

    /// As the optimiser sees them (large finite values for a faulted design).
    pub fn as_array(&self) -> [f64; N_OBJECTIVES] {
        [
            self.worst_seat_ratio,
            self.mean_seat_ratio,
            self.dominance,
            self.travel_mm,
            self.air_nl_min,
            self.delta_seat_pct,
        ]
        .map(|v| if v.is_finite() { v } else { 1e9 })
    }
}
