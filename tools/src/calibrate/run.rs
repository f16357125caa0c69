//! `seat calibrate` end to end: the flags checked, the search in log-parameters, and
//! calibration.json with the fitted values and the table of the cells.

use super::{
    CalibrateArgs, CellFit, Evaluator, Knob, NmResult, START, TRAVEL_WINDOW_S, nelder_mead,
    progress, round_sig, toml_snippet,
};
use anyhow::{Context, bail};
use seat_plant::params::PassiveParams;
use serde_json::json;

/// Parses `--start field=value,…` over [`START`].
fn start_point(items: &[String]) -> anyhow::Result<PassiveParams> {
    let mut p = START;
    let knobs = Knob::ALL;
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

/// The flags' ranges; the first bad one is reported.
fn check_args(a: &CalibrateArgs) -> anyhow::Result<()> {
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
    Ok(())
}

/// The search over `knobs` (in ln of each) from `start`, with every evaluation in the
/// history; `x` outside a knob's bounds costs 1e6.
struct Search<'a> {
    ev: &'a Evaluator,
    knobs: &'a [Knob],
    start: PassiveParams,
}

impl Search<'_> {
    /// The parameters at log-point `x` (None outside the bounds).
    fn to_params(&self, x: &[f64]) -> Option<PassiveParams> {
        let mut p = self.start;
        for (k, &xi) in self.knobs.iter().zip(x) {
            let v = xi.exp();
            let (lo, hi) = k.bounds();
            if !(lo..=hi).contains(&v) {
                return None;
            }
            k.set(&mut p, v);
        }
        Some(p)
    }

    /// Nelder–Mead over at most `max_evals` evaluations; the result and the history.
    fn run(&self, max_evals: usize) -> (NmResult, Vec<serde_json::Value>) {
        let knobs = self.knobs;
        let x0: Vec<f64> = knobs.iter().map(|k| k.get(&self.start).ln()).collect();
        let step = vec![0.5_f64; knobs.len()]; // ×1.65 per coordinate.
        let pb = progress(max_evals.max(1) as u64, "calibrate");
        let mut best = f64::INFINITY;
        let mut history: Vec<serde_json::Value> = Vec::new();
        let nm = if max_evals == 0 {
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
                    let c = match self.to_params(x) {
                        Some(p) => self.ev.evaluate(&p).0,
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
                max_evals,
                1e-4,
                1e-3,
            )
        };
        pb.finish_and_clear();
        (nm, history)
    }
}

/// The command that reproduces this run with every flag spelled out.
fn canonical_command(a: &CalibrateArgs) -> String {
    format!(
        "seat calibrate --duration {} --seeds {} --max-evals {} --fit {} --settle {}{} --out {}",
        a.duration,
        a.seeds,
        a.max_evals,
        a.fit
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
    )
}

/// The table of the fitted cells on stdout.
fn print_cells(cells: &[CellFit]) {
    println!(
        "{:<5} {:>7} {:>7} {:>7}   {:>8} {:>8} {:>7}",
        "", "SEAT", "paper", "err%", "travel", "paper", "err%"
    );
    for c in cells {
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
}

/// Runs `seat calibrate`.
pub fn run(a: &CalibrateArgs) -> anyhow::Result<()> {
    check_args(a)?;
    let start = start_point(&a.start)?;
    std::fs::create_dir_all(&a.out).with_context(|| format!("--out {}", a.out.display()))?;

    let ev = Evaluator {
        seeds: (1..=a.seeds as u64).collect(),
        duration_s: a.duration,
        settle_s: a.settle,
    };
    let knobs = a.fit.clone();
    let search = Search {
        ev: &ev,
        knobs: &knobs,
        start,
    };
    let t0 = std::time::Instant::now();
    let (nm, history) = search.run(a.max_evals);
    // Round what goes into Default to 4 significant digits and report the cost there.
    let mut fitted = search.to_params(&nm.x).unwrap_or(start);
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
    let fixed: Vec<&str> = Knob::ALL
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
        "canonical_command": canonical_command(a),
    });
    let path = a.out.join("calibration.json");
    std::fs::write(&path, serde_json::to_string_pretty(&doc)? + "\n")
        .with_context(|| format!("writing {}", path.display()))?;

    println!(
        "calibrate: cost {cost:.4} (start {start_cost:.4}) after {} evaluations{} in {elapsed:.0} s",
        nm.evals,
        if nm.converged { ", converged" } else { "" }
    );
    print_cells(&cells);
    println!("\n{}", toml_snippet(&fitted));
    println!("→ {}", path.display());
    Ok(())
}
