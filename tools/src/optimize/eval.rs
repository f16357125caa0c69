//! The objectives of `seat optimize` on the in-process seat: every design runs the same
//! scenarios (rig condition × signal × mass × seed, common random numbers: one floor
//! record per signal and seed, shared by every condition and mass), each through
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

/// A rig condition a scenario runs under (issue 26): the extra loop delay d of DESIGN.md's
/// s_k = Φ(s_{k−1}, u_{k−1−d}, …) and the valve time constant t_0 of the valve's
/// first-order lag (paper Eq 9; Table A1: 10 ms).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Condition {
    /// Extra loop delay, ticks.
    pub delay_ticks: usize,
    /// Valve time constant t_0, s.
    pub valve_time_constant_s: f64,
}

impl Condition {
    /// The plant's own valve and no extra delay.
    pub fn nominal(plant: &PlantParams) -> Condition {
        Condition {
            delay_ticks: 0,
            valve_time_constant_s: plant.valve.time_constant_s,
        }
    }

    /// `d=4 t0=20ms`.
    pub fn label(&self) -> String {
        format!(
            "d={} t0={}ms",
            self.delay_ticks,
            (self.valve_time_constant_s * 1e6).round() / 1e3
        )
    }

    /// Every delay × every valve time constant, delay-major.
    pub fn grid(delays: &[usize], valve_time_constants_s: &[f64]) -> Vec<Condition> {
        delays
            .iter()
            .flat_map(|&d| {
                valve_time_constants_s.iter().map(move |&t| Condition {
                    delay_ticks: d,
                    valve_time_constant_s: t,
                })
            })
            .collect()
    }
}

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
    /// The scenarios, condition-major, then signal, mass, seed.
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
    /// Rig conditions in order.
    pub conditions: Vec<Condition>,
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
    /// Plant at the nominal mass (its valve time constant is each condition's).
    pub plant: PlantParams,
    /// Rig conditions (at least one).
    pub conditions: &'a [Condition],
    /// Clearance the run must keep from each end stop, mm: `endstop_mm` counts the
    /// excursion beyond the stroke shortened by this at both ends (0: real contact).
    pub stroke_margin_mm: f64,
}

impl Scenarios {
    /// Every condition × signal × mass × seed of `g`, with the floors generated (once per
    /// signal and seed).
    pub fn new(g: &Grid<'_>) -> anyhow::Result<Scenarios> {
        if g.conditions.is_empty() {
            anyhow::bail!("scenarios: give at least one rig condition");
        }
        let n = ((g.settle_s + g.duration_s) * FS_HZ).round() as usize + 1;
        let mut floors = Vec::new();
        for signal in g.signals {
            let spec =
                SignalSpec::by_name(signal).map_err(|e| anyhow::anyhow!("signal {signal}: {e}"))?;
            for &seed in g.seeds {
                floors.push(Excitation::generate(&spec, seed, FS_HZ, n)?);
            }
        }
        let mut list = Vec::new();
        for c in g.conditions {
            for (si, signal) in g.signals.iter().enumerate() {
                for &mass_kg in g.masses_kg {
                    let mut plant = PlantParams { mass_kg, ..g.plant };
                    plant.valve.time_constant_s = c.valve_time_constant_s;
                    plant
                        .validate()
                        .map_err(|e| anyhow::anyhow!("mass {mass_kg} kg, {}: {e}", c.label()))?;
                    for (i, &seed) in g.seeds.iter().enumerate() {
                        list.push(Scenario {
                            signal: signal.clone(),
                            mass_kg,
                            seed,
                            delay_ticks: c.delay_ticks,
                            plant,
                            floor: si * g.seeds.len() + i,
                        });
                    }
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
            conditions: g.conditions.to_vec(),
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
        ScenarioOut {
            seat: m.seat,
            travel_mm: m.travel_mm.first().copied().unwrap_or(f64::NAN),
            air_nl_min: m.air_nl_min,
            mean_offset_mm: m.mean_offset_mm,
            endstop_mm: self.excursion_mm(i, &t.rel_disp_m),
        }
    }

    /// The largest excursion of `rel_disp_m` beyond the stroke of scenario `i` less the
    /// margin, mm (0 when none).
    fn excursion_mm(&self, i: usize, rel_disp_m: &[f64]) -> f64 {
        let (lo, hi) = SeatModel::new(self.list[i].plant).stroke_limits_m();
        let (lo, hi) = (
            lo + self.stroke_margin_mm * 1e-3,
            hi - self.stroke_margin_mm * 1e-3,
        );
        let excursion_m = rel_disp_m
            .iter()
            .map(|&z| (lo - z).max(z - hi))
            .fold(f64::NEG_INFINITY, f64::max);
        (excursion_m * 1e3).max(0.0)
    }

    /// The end-stop excursion of scenario `i` over its first `ticks` ticks only, mm. The
    /// loop is causal and deterministic, so this is exactly the full run's excursion over
    /// those ticks: a prefix in contact proves the full run in contact (the early
    /// rejection of [`Scenarios::evaluate_screened`]). A numeric fault counts as contact.
    pub fn prefix_excursion_mm(&self, i: usize, law: &LawParams, ticks: usize) -> f64 {
        let s = &self.list[i];
        let floor = &self.floors[s.floor];
        let n = ticks.clamp(1, floor.len());
        match crate::sim::simulate_traces(&s.plant, law, &floor[..n], s.delay_ticks) {
            Ok(t) => self.excursion_mm(i, &t.rel_disp_m),
            Err(_) => f64::INFINITY,
        }
    }

    /// Ticks of one full run.
    pub fn run_ticks(&self) -> usize {
        self.floors.first().map_or(0, Vec::len)
    }

    /// Every scenario with `law`, one after the other, rejected as soon as one scenario
    /// touches the shortened stroke: first a screen of every scenario's first
    /// `screen_ticks` ticks (0: no screen), the riskiest first (the last conditions, the
    /// largest delay and slowest valve, first), then the full runs in the same order. A
    /// rejected design has no evaluation, only the excursion that rejected it (a lower
    /// bound of its training excursion).
    pub fn evaluate_screened(&self, law: &LawParams, screen_ticks: usize) -> Screened {
        let order: Vec<usize> = (0..self.list.len()).rev().collect();
        let mut ticks = 0u64;
        if screen_ticks > 0 && screen_ticks < self.run_ticks() {
            for &i in &order {
                ticks += screen_ticks as u64;
                let e = self.prefix_excursion_mm(i, law, screen_ticks);
                if e > 0.0 {
                    return Screened {
                        eval: None,
                        excursion_mm: e,
                        stage: Stage::Screen,
                        sim_ticks: ticks,
                    };
                }
            }
        }
        let mut outs = vec![ScenarioOut::fault(); self.list.len()];
        for &i in &order {
            ticks += self.run_ticks() as u64;
            outs[i] = self.run(i, law);
            if outs[i].endstop_mm > 0.0 {
                return Screened {
                    eval: None,
                    excursion_mm: outs[i].endstop_mm,
                    stage: Stage::Full,
                    sim_ticks: ticks,
                };
            }
        }
        Screened {
            eval: Some(Evaluation::of(self, outs)),
            excursion_mm: 0.0,
            stage: Stage::Passed,
            sim_ticks: ticks,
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
}

/// Where a design's evaluation stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Stage {
    /// Rejected by the screen (a prefix of a run touched the shortened stroke).
    Screen,
    /// Rejected in a full run.
    Full,
    /// Every full run inside the shortened stroke.
    Passed,
}

/// The outcome of [`Scenarios::evaluate_screened`].
#[derive(Debug, Clone)]
pub struct Screened {
    /// The evaluation, when every run cleared the shortened stroke.
    pub eval: Option<Evaluation>,
    /// The excursion that rejected it, mm (0 when passed).
    pub excursion_mm: f64,
    /// Where it stopped.
    pub stage: Stage,
    /// Ticks simulated for it (the cost).
    pub sim_ticks: u64,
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
    /// Signals.
    pub signals: Vec<String>,
    /// Rig conditions.
    pub conditions: Vec<Condition>,
    /// Masses (columns of `cells`), kg.
    pub masses_kg: Vec<f64>,
    /// cells[row][mass], row = condition × signals + signal ([`Evaluation::row`]).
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
        let cells = (0..sc.signals.len() * sc.conditions.len())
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
            conditions: sc.conditions.clone(),
            masses_kg: sc.masses_kg.clone(),
            cells,
        }
    }

    /// The row of signal `si` under condition `ci`.
    pub fn row(&self, ci: usize, si: usize) -> usize {
        ci * self.signals.len() + si
    }

    /// Number of rows (conditions × signals).
    pub fn rows(&self) -> usize {
        self.cells.len()
    }

    /// The signal of a row, `EM3`, with its condition when there is more than one
    /// (`EM3 d=4 t0=20ms`).
    pub fn row_label(&self, r: usize) -> String {
        let sig = &self.signals[r % self.signals.len()];
        if self.conditions.len() == 1 {
            sig.clone()
        } else {
            format!("{sig} {}", self.conditions[r / self.signals.len()].label())
        }
    }

    /// The rows of condition `ci` alone.
    pub fn condition(&self, ci: usize) -> Evaluation {
        let ns = self.signals.len();
        Evaluation {
            signals: self.signals.clone(),
            conditions: vec![self.conditions[ci]],
            masses_kg: self.masses_kg.clone(),
            cells: self.cells[ci * ns..(ci + 1) * ns].to_vec(),
        }
    }

    /// Mean air of signal `si` over every condition and mass, Nl/min.
    pub fn signal_air_nl_min(&self, si: usize) -> f64 {
        let ns = self.signals.len();
        mean_of(
            (0..self.rows())
                .filter(|r| r % ns == si)
                .flat_map(|r| self.cells[r].iter().map(|c| c.air_nl_min)),
        )
    }

    /// Worst-case (largest) SEAT of a row over the masses.
    pub fn worst_seat(&self, si: usize) -> f64 {
        self.cells[si]
            .iter()
            .map(|c| c.seat)
            .fold(f64::NEG_INFINITY, f64::max)
    }

    /// Mean SEAT of a row over the masses.
    pub fn mean_seat(&self, si: usize) -> f64 {
        mean_of(self.cells[si].iter().map(|c| c.seat))
    }

    /// Δ SEAT of Table 4 of a row: (max − min) over the masses / value at m̄, %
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
