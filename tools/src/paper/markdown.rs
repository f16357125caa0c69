//! paper.md of `seat paper`: the settings, Tables 3 and 4 beside the paper's, the seed
//! scatter, the cells outside the goal and the list of figures.

use super::{
    FIG3_K2_K3, FIG7_AMP_M, GOAL_DELTA_PTS, GOAL_DISP_MM_EM6, GOAL_DISP_PCT, GOAL_SEAT_PCT, Mode,
    NOMINAL_MASS_KG, PaperResults, SIGNALS, TABLE3, TABLE4, delta, disp_ok, err_pct,
};
use serde_json::Value;
use std::fmt::Write as _;

fn mark(ok: bool) -> &'static str {
    if ok { "✓" } else { "✗" }
}

/// The title, the command, the wall time and the settings of the runs.
fn settings(md: &mut String, res: &PaperResults, command: &str, wall_s: f64) {
    let s = &res.settings;
    let _ = writeln!(md, "# seat paper: Table 3, Table 4, Figs 3 and 6–10\n");
    let _ = writeln!(md, "Command: `{command}`  ");
    let _ = writeln!(
        md,
        "Wall time: {wall_s:.1} s on {} threads.{}\n",
        rayon::current_num_threads(),
        if s.quick {
            " **--quick: short runs, numbers not converged.**"
        } else {
            ""
        }
    );
    let _ = writeln!(md, "## Settings\n");
    let _ = writeln!(
        md,
        "- Each run: {} s settle (dropped) + **{} s analysed**, 1 kHz, BS3 (the paper's solver and step).",
        s.settle_s, s.duration_s
    );
    let _ = writeln!(
        md,
        "- **{} seeds** per cell ({}…{}; the calibration used 1…8, so the passive column is out of sample). SEAT: mean over seeds of the whole analysed run.",
        s.seeds.len(),
        s.seeds.first().unwrap_or(&0),
        s.seeds.last().unwrap_or(&0)
    );
    let n_win = (s.duration_s / s.travel_window_s).floor() as usize;
    let _ = writeln!(
        md,
        "- Maximum relative displacement: peak-to-peak of x − x_s over **{} s windows** ({} per run, {} per cell), mean over the windows; ± is the window-to-window standard deviation (the scatter of one {} s test).",
        s.travel_window_s,
        n_win,
        n_win * s.seeds.len(),
        s.travel_window_s
    );
    let p = &s.plant.passive;
    let _ = writeln!(
        md,
        "- Plant: Table A1 with the passive forces from `seat calibrate` (passive column of Table 3 only): damper {} / {} N·s/m (compression / rebound), friction {} N (tanh, {} m/s), stroke {} m, end-stops {} N/m, {} N·s/m. Active law: K1 = {}, K2 = {}, K3 = {} (Table A1).",
        p.damper_compression_n_s_m,
        p.damper_rebound_n_s_m,
        p.friction_n,
        p.friction_smoothing_m_s,
        p.stroke_m,
        p.endstop_stiffness_n_m,
        p.endstop_damping_n_s_m,
        s.controller.k1_v_s2_m,
        s.controller.k2_v_s_m,
        s.controller.k3_v_m
    );
    let _ = writeln!(
        md,
        "- The active column, Table 4 and all figures are predictions: nothing was tuned on them.\n"
    );
}

/// Table 3 at m̄ beside the paper's, with the cells outside the goal added to `misses`.
fn table3(md: &mut String, res: &PaperResults, misses: &mut Vec<String>) {
    let _ = writeln!(md, "## Table 3 (m = 100 kg)\n");
    let _ = writeln!(
        md,
        "Goal: SEAT within ±{GOAL_SEAT_PCT} %, displacement within ±{GOAL_DISP_PCT} % (or ±{GOAL_DISP_MM_EM6} mm for EM6).\n"
    );
    let _ = writeln!(
        md,
        "| signal | mode | SEAT ours (seed sd) | SEAT paper | err | | (x−x_s)_max ours, mm (± window sd) | paper | err | | mean offset from set height, mm | air, Nl/min |"
    );
    let _ = writeln!(md, "|---|---|---|---|---|---|---|---|---|---|---|---|");
    for (sig, ps, pd, as_, ad) in TABLE3 {
        for (mode, rs, rd) in [(Mode::Passive, ps, pd), (Mode::Active, as_, ad)] {
            let Some(c) = res.cell(sig, mode, NOMINAL_MASS_KG) else {
                continue;
            };
            let (seat, d) = (c.stats.seat.mean, c.stats.travel_mm.mean);
            let ok_s = err_pct(seat, rs).abs() <= GOAL_SEAT_PCT;
            let ok_d = disp_ok(sig, d, rd);
            if !ok_s {
                misses.push(format!(
                    "Table 3 {sig} {} SEAT {:+.1} %",
                    mode.key(),
                    err_pct(seat, rs)
                ));
            }
            if !ok_d {
                misses.push(format!(
                    "Table 3 {sig} {} displacement {:+.1} % ({:+.1} mm)",
                    mode.key(),
                    err_pct(d, rd),
                    d - rd
                ));
            }
            let _ = writeln!(
                md,
                "| {sig} | {} | {:.3} ({:.3}) | {rs:.3} | {:+.1} % | {} | {:.1} ± {:.1} | {rd:.0} | {:+.1} % ({:+.1} mm) | {} | {:+.1} | {:.0} |",
                mode.key(),
                seat,
                c.stats.seat.std,
                err_pct(seat, rs),
                mark(ok_s),
                d,
                c.stats.travel_mm.std,
                err_pct(d, rd),
                d - rd,
                mark(ok_d),
                c.stats.mean_offset_mm.mean,
                c.stats.air_nl_min.mean
            );
        }
    }
}

/// The air consumption note and the improvement active over passive, ours vs the paper's.
fn table3_improvement(md: &mut String, json: &Value) {
    let _ = writeln!(
        md,
        "\nThe paper quotes an air consumption of about 50 Nl/min for the active seat (Section 3)."
    );
    let _ = writeln!(
        md,
        "\nImprovement (passive − active)/passive, ours vs paper:\n"
    );
    let _ = writeln!(
        md,
        "| signal | SEAT ours | SEAT paper | displacement ours | displacement paper |"
    );
    let _ = writeln!(md, "|---|---|---|---|---|");
    for sig in SIGNALS {
        let i = &json["table3"][sig]["improvement"];
        let _ = writeln!(
            md,
            "| {sig} | {:.0} % | {:.0} % | {:.0} % | {:.0} % |",
            i["seat_pct"].as_f64().unwrap_or(f64::NAN),
            i["paper_seat_pct"].as_f64().unwrap_or(f64::NAN),
            i["max_rel_disp_pct"].as_f64().unwrap_or(f64::NAN),
            i["paper_max_rel_disp_pct"].as_f64().unwrap_or(f64::NAN)
        );
    }
}

/// Table 4 (Δ over the masses) beside the paper's, with the cells outside the goal added
/// to `misses`.
fn table4(md: &mut String, res: &PaperResults, misses: &mut Vec<String>) {
    let s = &res.settings;
    let _ = writeln!(
        md,
        "\n## Table 4 (masses {} kg)\n",
        s.masses_kg
            .iter()
            .map(|m| format!("{m}"))
            .collect::<Vec<_>>()
            .join(", ")
    );
    let _ = writeln!(
        md,
        "Δ = (max − min over the masses) / value at m̄ = 100 kg × 100 %, of the seed-averaged SEAT and travel; ± is the seed-to-seed sd of Δ computed seed by seed. Goal: each Δ within ±{GOAL_DELTA_PTS} points, and the same passive-vs-active ordering as the paper.\n"
    );
    let _ = writeln!(
        md,
        "| signal | index | passive ours | passive paper | err | active ours | active paper | err | ordering (P vs A) |"
    );
    let _ = writeln!(md, "|---|---|---|---|---|---|---|---|---|");
    for (sig, pps, ppd, pas, pad) in TABLE4 {
        for (name, travel, rp, ra) in [("ΔSEAT", false, pps, pas), ("Δdisp", true, ppd, pad)] {
            let (dp, dp_sd) = delta(res, sig, Mode::Passive, travel);
            let (da, da_sd) = delta(res, sig, Mode::Active, travel);
            let ok_p = (dp - rp).abs() <= GOAL_DELTA_PTS;
            let ok_a = (da - ra).abs() <= GOAL_DELTA_PTS;
            let order_ok = (dp > da) == (rp > ra);
            for (ok, mode, e) in [(ok_p, "passive", dp - rp), (ok_a, "active", da - ra)] {
                if !ok {
                    misses.push(format!("Table 4 {sig} {mode} {name} {e:+.0} points"));
                }
            }
            if !order_ok {
                misses.push(format!(
                    "Table 4 {sig} {name}: passive/active ordering reversed"
                ));
            }
            let _ = writeln!(
                md,
                "| {sig} | {name} | {dp:.0} ± {dp_sd:.0} % | {rp:.0} % | {:+.0} {} | {da:.0} ± {da_sd:.0} % | {ra:.0} % | {:+.0} {} | {} {} |",
                dp - rp,
                mark(ok_p),
                da - ra,
                mark(ok_a),
                if dp > da { "P > A" } else { "P ≤ A" },
                mark(order_ok)
            );
        }
    }
}

/// SEAT, travel and offset of every cell by mass.
fn values_by_mass(md: &mut String, res: &PaperResults) {
    let s = &res.settings;
    let _ = writeln!(
        md,
        "\nValues by mass (seed means; offset = mean x − x_s minus the set height):\n"
    );
    let _ = writeln!(
        md,
        "| signal | mode | {} |",
        s.masses_kg
            .iter()
            .map(|m| format!("{m} kg: SEAT / mm / offset mm"))
            .collect::<Vec<_>>()
            .join(" | ")
    );
    let _ = writeln!(md, "|---|---|{}", "---|".repeat(s.masses_kg.len()));
    for sig in SIGNALS {
        for mode in [Mode::Passive, Mode::Active] {
            let row: Vec<String> = s
                .masses_kg
                .iter()
                .filter_map(|&m| res.cell(sig, mode, m))
                .map(|c| {
                    format!(
                        "{:.3} / {:.1} / {:+.1}",
                        c.stats.seat.mean, c.stats.travel_mm.mean, c.stats.mean_offset_mm.mean
                    )
                })
                .collect();
            let _ = writeln!(md, "| {sig} | {} | {} |", mode.key(), row.join(" | "));
        }
    }
}

/// The seed scatter of SEAT and travel against the run length.
fn seed_scatter(md: &mut String, res: &PaperResults, json: &Value) {
    let s = &res.settings;
    let _ = writeln!(md, "\n## Seed scatter against run length (m = 100 kg)\n");
    let _ = writeln!(
        md,
        "SEAT and peak-to-peak travel over the first L seconds (after settle) of each of the {} seeds' runs. SEAT cv = seed-to-seed sd / mean (the change of SEAT from changing the seed); travel grows with L (an extreme value), so it is compared at the stated window, not at the longest L.\n",
        s.seeds.len()
    );
    let _ = writeln!(
        md,
        "| signal | mode | {} |",
        s.prefix_lengths_s
            .iter()
            .map(|l| format!("L = {l} s: SEAT cv / max dev / travel mm"))
            .collect::<Vec<_>>()
            .join(" | ")
    );
    let _ = writeln!(md, "|---|---|{}", "---|".repeat(s.prefix_lengths_s.len()));
    let mut worst_cv: f64 = 0.0;
    if let Some(arr) = json["seed_scatter"].as_array() {
        for c in arr {
            let by = c["by_length"].as_array().cloned().unwrap_or_default();
            let cells: Vec<String> = by
                .iter()
                .map(|b| {
                    format!(
                        "{:.2} % / {:.2} % / {:.0} ± {:.0}",
                        b["seat_seed_cv_pct"].as_f64().unwrap_or(f64::NAN),
                        b["seat_max_dev_pct"].as_f64().unwrap_or(f64::NAN),
                        b["travel_mm"]["mean"].as_f64().unwrap_or(f64::NAN),
                        b["travel_mm"]["std"].as_f64().unwrap_or(f64::NAN)
                    )
                })
                .collect();
            if let Some(last) = by.last() {
                worst_cv = worst_cv.max(last["seat_seed_cv_pct"].as_f64().unwrap_or(f64::NAN));
            }
            let _ = writeln!(
                md,
                "| {} | {} | {} |",
                c["signal"].as_str().unwrap_or(""),
                c["mode"].as_str().unwrap_or(""),
                cells.join(" | ")
            );
        }
    }
    let _ = writeln!(
        md,
        "\nAt the chosen length L = {} s the largest seed-to-seed SEAT cv over the six cells is **{worst_cv:.2} %** ({}); the seed mean of {} seeds has a standard error {:.2} %.",
        s.duration_s,
        if worst_cv < 1.0 {
            "under 1 %"
        } else {
            "NOT under 1 %: lengthen --duration"
        },
        s.seeds.len(),
        worst_cv / (s.seeds.len() as f64).sqrt()
    );
}

/// The cells outside the goal.
fn misses_section(md: &mut String, misses: &[String]) {
    let _ = writeln!(md, "\n## Cells outside the goal\n");
    if misses.is_empty() {
        let _ = writeln!(md, "None.");
    } else {
        for m in misses {
            let _ = writeln!(md, "- {m}");
        }
    }
}

/// What each figure file shows, and the Fig 7 force range.
fn figures(md: &mut String, res: &PaperResults) {
    let s = &res.settings;
    let _ = writeln!(md, "\n## Figures\n");
    let _ = writeln!(
        md,
        "- Fig 3: `fig3_rms_seat_acc.svg`, `fig3_max_rel_disp.svg` — WNP, m = 100 kg, K1 0.2…0.6 for (K2, K3) = {}; {} seeds; the passive value as a flat line.",
        FIG3_K2_K3
            .iter()
            .map(|(a, b)| format!("({a}, {b})"))
            .collect::<Vec<_>>()
            .join(", "),
        s.fig3_seeds.len()
    );
    let _ = writeln!(
        md,
        "- Fig 6: `fig6_<signal>_psd.svg`, `fig6_<signal>_transmissibility.svg` — floor and seat PSD, |H1|, passive vs active, m = 100 kg (first seed, Welch {} samples).",
        super::SEGMENT
    );
    let _ = writeln!(
        md,
        "- Fig 7: `fig7_0.001hz.svg`, `fig7_1hz.svg` — air-spring force against x − x_s for a prescribed ±{FIG7_AMP_M} m (0.1 m peak to peak) sine around the set height, valves closed, m = 50 / 100 / 150 kg (last of 3 periods; only the air states integrated)."
    );
    let _ = writeln!(
        md,
        "- Fig 8 / Fig 9: `fig8_<signal>_*.svg` (passive), `fig9_<signal>_*.svg` (active) — PSD and |H1| at Δm = −0.5 and +0.5."
    );
    let _ = writeln!(
        md,
        "- Fig 10: `fig10_<signal>_seat.svg`, `fig10_<signal>_max_rel_disp.svg` — SEAT and travel against mass, passive and active."
    );
    let _ = writeln!(md, "\nFig 7 force range (N):\n");
    let _ = writeln!(md, "| f (Hz) | m (kg) | F min | F max |");
    let _ = writeln!(md, "|---|---|---|---|");
    for (f, m, pts) in &res.fig7 {
        let lo = pts.iter().map(|p| p.force_n).fold(f64::INFINITY, f64::min);
        let hi = pts
            .iter()
            .map(|p| p.force_n)
            .fold(f64::NEG_INFINITY, f64::max);
        let _ = writeln!(md, "| {f} | {m} | {lo:.0} | {hi:.0} |");
    }
}

/// paper.md.
pub fn markdown(res: &PaperResults, json: &Value, command: &str, wall_s: f64) -> String {
    let mut md = String::new();
    let mut misses = Vec::new();
    settings(&mut md, res, command, wall_s);
    table3(&mut md, res, &mut misses);
    table3_improvement(&mut md, json);
    table4(&mut md, res, &mut misses);
    values_by_mass(&mut md, res);
    seed_scatter(&mut md, res, json);
    misses_section(&mut md, &misses);
    figures(&mut md, res);
    md
}
