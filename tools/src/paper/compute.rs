//! The runs of `seat paper`: the jobs (signal × mode × mass × seed for Tables 3–4 and
//! Figs 6, 8–10; the gain grid of Fig 3; the prescribed sines of Fig 7), run in
//! parallel, and their results gathered into [`PaperResults`].

use super::{
    Cell, FIG3_K1, FIG3_K2_K3, FIG7_AMP_M, FIG7_FREQ_HZ, FIG7_MASSES_KG, Fig3Point, ForcePoint,
    Mode, NOMINAL_MASS_KG, PaperResults, Prefix, SEGMENT, SIGNALS, Settings, Spectra,
    prescribed_sine,
};
use crate::calibrate::{CellStats, RunMetrics, RunSpec, Stat, progress};
use crate::sim::Traces;
use rayon::prelude::*;
use seat_controller::LawParams;
use seat_plant::params::PlantParams;
use seat_run::report::FS_HZ;

/// One job: a run, and what to extract beyond the metrics.
#[derive(Debug, Clone)]
struct Job {
    run: RunSpec,
    spectra: bool,
    prefixes: Vec<f64>,
}

#[derive(Debug, Clone, Default)]
struct JobOut {
    metrics: RunMetrics,
    spectra: Option<Spectra>,
    prefixes: Vec<Prefix>,
}

fn band(f: &[f64], v: &[f64], lo: f64, hi: f64) -> Vec<(f64, f64)> {
    f.iter()
        .zip(v)
        .filter(|(f, v)| **f >= lo && **f <= hi && v.is_finite() && **v > 0.0)
        .map(|(f, v)| (*f, *v))
        .collect()
}

impl Job {
    fn execute(&self) -> JobOut {
        let t = match self.run.traces() {
            Ok(t) => t,
            Err(_) => {
                return JobOut {
                    metrics: self.run.run(),
                    ..JobOut::default()
                };
            }
        };
        let settle = self.run.settle_samples();
        JobOut {
            metrics: self.run.metrics(&t),
            spectra: self.spectra.then(|| spectra_of(&t, settle)),
            prefixes: prefixes_of(&t, settle, &self.prefixes),
        }
    }
}

/// Floor and seat PSD and the masked |H1| of the analysed part (from `settle` samples).
fn spectra_of(t: &Traces, settle: usize) -> Spectra {
    {
        let fl = &t.floor_acc_m_s2[settle..];
        let se = &t.seat_acc_m_s2[settle..];
        let seg = SEGMENT.min(fl.len() / 2).max(256);
        let pf = seat_metrics::welch_psd(fl, FS_HZ, seg);
        let ps = seat_metrics::welch_psd(se, FS_HZ, seg);
        let h = seat_metrics::transmissibility_h1(fl, se, FS_HZ, seg);
        // |H1| is meaningless where the floor carries no power: bins whose floor PSD is
        // below 1e-4 of its in-band peak are not drawn.
        let peak = band(&pf.freq_hz, &pf.value, 0.5, 20.0)
            .iter()
            .map(|p| p.1)
            .fold(0.0, f64::max);
        let h_masked: Vec<f64> = h
            .value
            .iter()
            .zip(&pf.value)
            .map(|(&v, &g)| if g >= 1e-4 * peak { v } else { f64::NAN })
            .collect();
        Spectra {
            floor_psd: band(&pf.freq_hz, &pf.value, 0.5, 20.0),
            seat_psd: band(&ps.freq_hz, &ps.value, 0.5, 20.0),
            transmissibility: band(&h.freq_hz, &h_masked, 0.5, 20.0),
        }
    }
}

/// SEAT and travel of the first `lengths` seconds after `settle` samples (the lengths
/// the run is long enough for).
fn prefixes_of(t: &Traces, settle: usize, lengths: &[f64]) -> Vec<Prefix> {
    if lengths.is_empty() {
        Vec::new()
    } else {
        let ws = seat_metrics::wk_weighted(&t.seat_acc_m_s2, FS_HZ);
        let wf = seat_metrics::wk_weighted(&t.floor_acc_m_s2, FS_HZ);
        lengths
            .iter()
            .filter_map(|&l| {
                let end = settle + (l * FS_HZ).round() as usize;
                (end <= ws.len()).then(|| Prefix {
                    length_s: l,
                    seat: seat_metrics::rms(&ws[settle..end]) / seat_metrics::rms(&wf[settle..end]),
                    travel_mm: seat_metrics::peak_to_peak(&t.rel_disp_m[settle..end]) * 1e3,
                })
            })
            .collect()
    }
}

/// The jobs of Tables 3–4 (cells) and of Fig 3 (gain grid), in that order in `jobs`.
struct Plan {
    /// Signal, mode and mass of each cell; its seeds' jobs are consecutive.
    keys: Vec<(&'static str, Mode, f64)>,
    /// (K1, K2, K3) of each Fig 3 point; its seeds' jobs follow the cells'.
    fig3_keys: Vec<(f64, f64, f64)>,
    jobs: Vec<Job>,
    /// Number of cell jobs (the Fig 3 jobs start here).
    n_cell_jobs: usize,
}

impl Plan {
    /// Cells: signal × mode × mass × seed; Fig 3: WNP, m̄, K1 × (K2, K3) × seed.
    fn of(s: &Settings) -> Plan {
        let spec = |signal: &str, law: LawParams, mass: f64, seed: u64| RunSpec {
            plant: PlantParams {
                mass_kg: mass,
                ..s.plant
            },
            law,
            signal: signal.to_string(),
            seed,
            settle_s: s.settle_s,
            duration_s: s.duration_s,
            window_s: s.travel_window_s,
        };
        let law_of = |m: Mode| match m {
            Mode::Passive => s.controller.without_gains(),
            Mode::Active => s.controller,
        };
        // Cells: signal × mode × mass × seed.
        let mut keys = Vec::new();
        let mut jobs = Vec::new();
        for sig in SIGNALS {
            for mode in [Mode::Passive, Mode::Active] {
                for &mass in &s.masses_kg {
                    keys.push((sig, mode, mass));
                    for (i, &seed) in s.seeds.iter().enumerate() {
                        jobs.push(Job {
                            run: spec(sig, law_of(mode), mass, seed),
                            spectra: i == 0 && FIG7_MASSES_KG.contains(&mass),
                            prefixes: if mass == NOMINAL_MASS_KG {
                                s.prefix_lengths_s.clone()
                            } else {
                                Vec::new()
                            },
                        });
                    }
                }
            }
        }
        let n_cell_jobs = jobs.len();
        // Fig 3: WNP, m̄, K1 × (K2, K3), plus the passive reference.
        let mut fig3_keys = Vec::new();
        for &(k2, k3) in &FIG3_K2_K3 {
            for &k1 in &FIG3_K1 {
                fig3_keys.push((k1, k2, k3));
                for &seed in &s.fig3_seeds {
                    let law = LawParams {
                        k1_v_s2_m: k1,
                        k2_v_s_m: k2,
                        k3_v_m: k3,
                        ..s.controller
                    };
                    jobs.push(Job {
                        run: spec("WNP", law, NOMINAL_MASS_KG, seed),
                        spectra: false,
                        prefixes: Vec::new(),
                    });
                }
            }
        }
        Plan {
            keys,
            fig3_keys,
            jobs,
            n_cell_jobs,
        }
    }

    /// One [`Cell`] per key from the outputs of its seeds.
    fn cells(&self, s: &Settings, outs: &[JobOut]) -> Vec<Cell> {
        let n = s.seeds.len();
        self.keys
            .iter()
            .enumerate()
            .map(|(i, &(signal, mode, mass_kg))| {
                let o = &outs[i * n..(i + 1) * n];
                let runs: Vec<RunMetrics> = o.iter().map(|x| x.metrics.clone()).collect();
                Cell {
                    signal,
                    mode,
                    mass_kg,
                    stats: CellStats::of(&runs),
                    seat_by_seed: runs.iter().map(|r| r.seat).collect(),
                    travel_by_seed_mm: runs.iter().map(|r| Stat::of(&r.travel_mm).mean).collect(),
                    spectra: o[0].spectra.clone(),
                    prefixes: o.iter().map(|x| x.prefixes.clone()).collect(),
                }
            })
            .collect()
    }

    /// One [`Fig3Point`] per gain triple from the outputs of its seeds.
    fn fig3(&self, s: &Settings, outs: &[JobOut]) -> Vec<Fig3Point> {
        let n_cell_jobs = self.n_cell_jobs;
        let m3 = s.fig3_seeds.len();
        self.fig3_keys
            .iter()
            .enumerate()
            .map(|(i, &(k1, k2, k3))| {
                let o = &outs[n_cell_jobs + i * m3..n_cell_jobs + (i + 1) * m3];
                let runs: Vec<RunMetrics> = o.iter().map(|x| x.metrics.clone()).collect();
                let st = CellStats::of(&runs);
                Fig3Point {
                    k1,
                    k2,
                    k3,
                    rms_seat_acc_m_s2: st.rms_seat_acc_m_s2.mean,
                    max_rel_disp_mm: st.travel_mm.mean,
                    seat: st.seat.mean,
                    fault: st.fault,
                }
            })
            .collect()
    }
}

/// Fig 7: the spring force over a prescribed sine at each (frequency, mass) of `keys`.
fn fig7(
    s: &Settings,
    keys: &[(f64, f64)],
    pb: &indicatif::ProgressBar,
) -> Vec<(f64, f64, Vec<ForcePoint>)> {
    keys.par_iter()
        .map(|&(f, m)| {
            let plant = PlantParams {
                mass_kg: m,
                ..s.plant
            };
            let pts = prescribed_sine(
                &plant,
                f,
                FIG7_AMP_M,
                3,
                s.fig7_steps_per_period,
                (s.fig7_steps_per_period / 1000).max(1),
            );
            pb.inc(1);
            (f, m, pts)
        })
        .collect()
}

/// Computes everything (no files written).
pub fn compute(s: &Settings) -> PaperResults {
    let t0 = std::time::Instant::now();
    let plan = Plan::of(s);
    let fig7_keys: Vec<(f64, f64)> = FIG7_FREQ_HZ
        .iter()
        .flat_map(|&f| FIG7_MASSES_KG.iter().map(move |&m| (f, m)))
        .collect();
    let pb = progress((plan.jobs.len() + fig7_keys.len()) as u64, "paper");
    let outs: Vec<JobOut> = plan
        .jobs
        .par_iter()
        .map(|j| {
            let o = j.execute();
            pb.inc(1);
            o
        })
        .collect();
    let fig7 = fig7(s, &fig7_keys, &pb);
    pb.finish_and_clear();

    let cells = plan.cells(s, &outs);
    let fig3 = plan.fig3(s, &outs);
    let mut res = PaperResults {
        settings: s.clone(),
        cells,
        fig3,
        fig3_passive: (f64::NAN, f64::NAN),
        fig7,
        wall_s: 0.0,
    };
    if let Some(c) = res.cell("WNP", Mode::Passive, NOMINAL_MASS_KG) {
        res.fig3_passive = (c.stats.rms_seat_acc_m_s2.mean, c.stats.travel_mm.mean);
    }
    res.wall_s = t0.elapsed().as_secs_f64();
    res
}
