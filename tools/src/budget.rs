//! `seat budget`: what the 5 ms actuation budget buys. The in-process seat with an
//! extra loop delay d (u_{k−1−d} drives step k) for d = 0, 1, 2, 5, 10, 20 ms and valve
//! time constants t_0 = 5 and 10 ms (Eq 9), SEAT and travel against delay for EM3 and
//! WNP, averaged over seeds; and the delay at which SEAT is 5 % worse than with none.

use crate::sim::{seat_and_travel, simulate_traces};
use anyhow::bail;
use rayon::prelude::*;
use seat_controller::LawParams;
use seat_plant::excitation::{Excitation, SignalSpec};
use seat_plant::params::PlantParams;
use seat_run::plot::{Series, line_plot_svg};
use seat_run::report::FS_HZ;
use serde::Serialize;
use std::fmt::Write as _;
use std::path::PathBuf;

/// `seat budget`.
#[derive(Debug, Clone, clap::Args)]
pub struct BudgetArgs {
    /// Extra loop delays, ms (ticks).
    #[arg(long, value_delimiter = ',', default_value = "0,1,2,5,10,20,30,50")]
    pub delays_ms: Vec<u32>,
    /// Valve time constants t_0, ms.
    #[arg(long, value_delimiter = ',', default_value = "5,10")]
    pub valve_ms: Vec<f64>,
    /// Excitations.
    #[arg(long, value_delimiter = ',', default_value = "EM3,WNP")]
    pub excitations: Vec<String>,
    /// Run length, s.
    #[arg(long, default_value_t = 120.0)]
    pub duration: f64,
    /// Seeds averaged per point.
    #[arg(long, default_value_t = 4)]
    pub seeds: u64,
    /// Config file ([plant], [controller]).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Output folder.
    #[arg(long)]
    pub out: PathBuf,
}

/// One point of the study.
#[derive(Debug, Clone, Serialize)]
pub struct Point {
    /// Excitation.
    pub excitation: String,
    /// Valve time constant, ms.
    pub valve_ms: f64,
    /// Extra delay, ms.
    pub delay_ms: u32,
    /// Mean SEAT over seeds.
    pub seat: f64,
    /// Mean peak-to-peak travel over seeds, mm.
    pub max_rel_disp_mm: f64,
    /// SEAT relative to d = 0 of the same signal and valve, %.
    pub seat_change_pct: f64,
}

/// The flags' ranges; the first bad one is reported.
fn check_args(a: &BudgetArgs) -> anyhow::Result<()> {
    if a.delays_ms.is_empty() || a.delays_ms.iter().any(|d| *d > 1000) {
        bail!(
            "--delays-ms {:?}: give 1 or more delays in [0, 1000] ms",
            a.delays_ms
        );
    }
    if a.valve_ms
        .iter()
        .any(|v| !(v.is_finite() && *v > 0.1 && *v <= 1000.0))
    {
        bail!(
            "--valve-ms {:?}: each must be in (0.1, 1000] ms",
            a.valve_ms
        );
    }
    if !(a.duration.is_finite() && a.duration >= 10.0 && a.duration <= 3600.0) {
        bail!("--duration {}: must be in [10, 3600] s", a.duration);
    }
    if a.seeds == 0 || a.seeds > 100 {
        bail!("--seeds {}: must be in [1, 100]", a.seeds);
    }
    Ok(())
}

/// SEAT and travel of one run: (floor index, valve ms, delay ms, SEAT, travel mm).
type Outcome = (usize, f64, u32, f64, f64);

/// One floor record of `n + 1` samples per excitation and seed: (name, seed, samples).
type Floor = (String, u64, Vec<f64>);

/// The floor records of every excitation × seed.
fn floors(a: &BudgetArgs, n: usize) -> anyhow::Result<Vec<Floor>> {
    let mut floors = Vec::new();
    for name in &a.excitations {
        let spec =
            SignalSpec::by_name(name).map_err(|e| anyhow::anyhow!("--excitations {name}: {e}"))?;
        for seed in 1..=a.seeds {
            let mut ex = Excitation::new(&spec, seed, FS_HZ)?;
            floors.push((
                name.clone(),
                seed,
                (0..=n).map(|_| ex.next_acc()).collect::<Vec<f64>>(),
            ));
        }
    }
    Ok(floors)
}

/// SEAT and travel of every floor × valve × delay, in parallel: (floor index, valve ms,
/// delay ms, SEAT, travel mm).
fn simulate_all(
    a: &BudgetArgs,
    floors: &[Floor],
    plant0: PlantParams,
    law: LawParams,
    settle: usize,
) -> anyhow::Result<Vec<Outcome>> {
    let mut jobs = Vec::new();
    for (fi, _) in floors.iter().enumerate() {
        for &v in &a.valve_ms {
            for &d in &a.delays_ms {
                jobs.push((fi, v, d));
            }
        }
    }
    jobs.par_iter()
        .map(|&(fi, v, d)| {
            let mut plant: PlantParams = plant0;
            plant.valve.time_constant_s = v * 1e-3;
            let law: LawParams = law;
            let t = simulate_traces(&plant, &law, &floors[fi].2, d as usize)
                .map_err(|e| anyhow::anyhow!("{} delay {d} ms: {e}", floors[fi].0))?;
            let (s, disp) = seat_and_travel(&t, settle);
            Ok((fi, v, d, s, disp))
        })
        .collect::<anyhow::Result<_>>()
}

/// The seed means per excitation × valve × delay, with the SEAT change against the
/// first delay (d = 0) of the same excitation and valve.
fn average(a: &BudgetArgs, floors: &[Floor], results: &[Outcome]) -> Vec<Point> {
    let mut points = Vec::new();
    for name in &a.excitations {
        for &v in &a.valve_ms {
            let mut base = f64::NAN;
            for &d in &a.delays_ms {
                let sel: Vec<_> = results
                    .iter()
                    .filter(|r| floors[r.0].0 == *name && r.1 == v && r.2 == d)
                    .collect();
                let seat = sel.iter().map(|r| r.3).sum::<f64>() / sel.len() as f64;
                let disp = sel.iter().map(|r| r.4).sum::<f64>() / sel.len() as f64;
                if d == 0 || base.is_nan() {
                    base = seat;
                }
                points.push(Point {
                    excitation: name.clone(),
                    valve_ms: v,
                    delay_ms: d,
                    seat,
                    max_rel_disp_mm: disp,
                    seat_change_pct: (seat / base - 1.0) * 100.0,
                });
            }
        }
    }
    points
}

/// Per excitation × valve, the delay at which SEAT is 5 % worse than with none (linear
/// interpolation; null when not reached).
fn thresholds(a: &BudgetArgs, points: &[Point]) -> Vec<serde_json::Value> {
    let mut thresholds = Vec::new();
    for name in &a.excitations {
        for &v in &a.valve_ms {
            let curve: Vec<&Point> = points
                .iter()
                .filter(|p| p.excitation == *name && p.valve_ms == v)
                .collect();
            let mut at = None;
            for w in curve.windows(2) {
                if w[0].seat_change_pct < 5.0 && w[1].seat_change_pct >= 5.0 {
                    let f = (5.0 - w[0].seat_change_pct)
                        / (w[1].seat_change_pct - w[0].seat_change_pct);
                    at = Some(
                        w[0].delay_ms as f64 + f * (w[1].delay_ms as f64 - w[0].delay_ms as f64),
                    );
                    break;
                }
            }
            thresholds.push(serde_json::json!({"excitation": name, "valve_ms": v, "delay_ms_at_5pct_worse_seat": at}));
        }
    }
    thresholds
}

/// budget.md: the table of the points and the thresholds.
fn markdown(
    a: &BudgetArgs,
    mass_kg: f64,
    points: &[Point],
    thresholds: &[serde_json::Value],
) -> String {
    let mut md = String::new();
    let _ = writeln!(
        md,
        "# seat budget\n\nIn-process seat, active (Table A1 gains), m = {} kg, {} s runs × {} seeds, first 5 s dropped.\n\n| excitation | t_0 (ms) | delay (ms) | SEAT | Δ SEAT (%) | travel (mm) |\n|---|---|---|---|---|---|",
        mass_kg, a.duration, a.seeds
    );
    for p in points {
        let _ = writeln!(
            md,
            "| {} | {} | {} | {:.4} | {:+.1} | {:.1} |",
            p.excitation, p.valve_ms, p.delay_ms, p.seat, p.seat_change_pct, p.max_rel_disp_mm
        );
    }
    let _ = writeln!(
        md,
        "\n| excitation | t_0 (ms) | delay where SEAT is 5 % worse |\n|---|---|---|"
    );
    for t in thresholds {
        let at = t["delay_ms_at_5pct_worse_seat"]
            .as_f64()
            .map(|d| format!("{d:.1} ms"))
            .unwrap_or_else(|| "not reached in the delays run".into());
        let _ = writeln!(
            md,
            "| {} | {} | {at} |",
            t["excitation"].as_str().unwrap_or(""),
            t["valve_ms"]
        );
    }
    let _ = writeln!(md, "\n![SEAT against delay](budget.svg)");
    md
}

/// budget.svg: SEAT against delay, one line per excitation × valve.
fn plot(a: &BudgetArgs, points: &[Point]) -> anyhow::Result<()> {
    let labels: Vec<String> = a
        .excitations
        .iter()
        .flat_map(|e| a.valve_ms.iter().map(move |v| format!("{e}, t0 = {v} ms")))
        .collect();
    let series: Vec<Series<'_>> = labels
        .iter()
        .map(|l| {
            let (e, v) = l.split_once(", t0 = ").unwrap();
            let v: f64 = v.trim_end_matches(" ms").parse().unwrap();
            Series {
                name: l,
                points: points
                    .iter()
                    .filter(|p| p.excitation == e && p.valve_ms == v)
                    .map(|p| (p.delay_ms as f64, p.seat))
                    .collect(),
            }
        })
        .collect();
    line_plot_svg(
        &a.out.join("budget.svg"),
        "SEAT against extra loop delay",
        "extra delay (ms)",
        "SEAT",
        &series,
        false,
        false,
    )?;
    Ok(())
}

/// Runs `seat budget`.
pub fn run(a: &BudgetArgs) -> anyhow::Result<()> {
    check_args(a)?;
    let (plant0, law) = seat_run::inputs::load_config(a.config.as_deref())?;
    let n = (a.duration * FS_HZ) as usize;
    let settle = (5.0 * FS_HZ) as usize;
    let floors = floors(a, n)?;
    let results = simulate_all(a, &floors, plant0, law, settle)?;
    let points = average(a, &floors, &results);
    let thresholds = thresholds(a, &points);
    std::fs::create_dir_all(&a.out)?;
    let md = markdown(a, plant0.mass_kg, &points, &thresholds);
    print!("{md}");
    std::fs::write(a.out.join("budget.md"), &md)?;
    std::fs::write(
        a.out.join("budget.json"),
        serde_json::to_string_pretty(&serde_json::json!({
            "command": std::env::args().collect::<Vec<_>>().join(" "),
            "points": points,
            "thresholds": thresholds,
        }))? + "\n",
    )?;
    plot(a, &points)
}
