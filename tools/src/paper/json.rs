//! paper.json: Tables 3 and 4 beside the paper's values, the seed scatter, Figs 3 and 7
//! and the run's settings.

use super::{
    FIG7_AMP_M, GOAL_SEAT_PCT, Mode, NOMINAL_MASS_KG, PaperResults, TABLE3, TABLE4, delta, disp_ok,
    err_pct,
};
use crate::calibrate::Stat;
use serde_json::{Value, json};

/// paper.json.
pub fn to_json(res: &PaperResults, command: &str) -> Value {
    let s = &res.settings;
    let t3 = table3(res);
    let t4 = table4(res);
    let scatter = seed_scatter(res);
    json!({
        "table3": t3,
        "table4": t4,
        "table4_delta_definition": "(max - min) over the masses / value at m = 100 kg x 100 %, of the seed-averaged SEAT and travel",
        "seed_scatter": scatter,
        "fig3": {"points": res.fig3, "passive_rms_seat_acc_m_s2": res.fig3_passive.0, "passive_max_rel_disp_mm": res.fig3_passive.1, "signal": "WNP", "mass_kg": NOMINAL_MASS_KG},
        "fig7": res.fig7.iter().map(|(f, m, pts)| {
            let fs: Vec<f64> = pts.iter().map(|p| p.force_n).collect();
            json!({"freq_hz": f, "mass_kg": m, "amplitude_m": FIG7_AMP_M,
                   "force_min_n": fs.iter().copied().fold(f64::INFINITY, f64::min),
                   "force_max_n": fs.iter().copied().fold(f64::NEG_INFINITY, f64::max)})
        }).collect::<Vec<_>>(),
        "run": {
            "duration_s": s.duration_s,
            "settle_s": s.settle_s,
            "travel_window_s": s.travel_window_s,
            "seeds": s.seeds,
            "fig3_seeds": s.fig3_seeds,
            "masses_kg": s.masses_kg,
            "quick": s.quick,
            "wall_time_s": res.wall_s,
            "threads": rayon::current_num_threads(),
            "command": command,
        },
        "plant": s.plant,
        "controller": s.controller,
    })
}

/// Table 3: SEAT and travel at m̄ beside the paper's, per signal and mode, and the
/// improvement active over passive.
fn table3(res: &PaperResults) -> serde_json::Map<String, Value> {
    let mut t3 = serde_json::Map::new();
    for (sig, ps, pd, as_, ad) in TABLE3 {
        let mut row = serde_json::Map::new();
        for (mode, paper_s, paper_d) in [(Mode::Passive, ps, pd), (Mode::Active, as_, ad)] {
            let Some(c) = res.cell(sig, mode, NOMINAL_MASS_KG) else {
                continue;
            };
            let st = &c.stats;
            row.insert(
                mode.key().into(),
                json!({
                    "seat": st.seat.mean,
                    "max_rel_disp_mm": st.travel_mm.mean,
                    "paper_seat": paper_s,
                    "paper_max_rel_disp_mm": paper_d,
                    "seat_err_pct": err_pct(st.seat.mean, paper_s),
                    "max_rel_disp_err_pct": err_pct(st.travel_mm.mean, paper_d),
                    "seat_ok": err_pct(st.seat.mean, paper_s).abs() <= GOAL_SEAT_PCT,
                    "max_rel_disp_ok": disp_ok(sig, st.travel_mm.mean, paper_d),
                    "seat_scatter": st.seat,
                    "seat_seed_cv_pct": st.seat.cv_pct(),
                    "seat_by_seed": c.seat_by_seed,
                    "max_rel_disp_scatter_mm": st.travel_mm,
                    "max_rel_disp_by_seed_mm": c.travel_by_seed_mm,
                    "rms_seat_acc_m_s2": st.rms_seat_acc_m_s2.mean,
                    "mean_offset_mm": st.mean_offset_mm.mean,
                    "air_nl_min": st.air_nl_min.mean,
                    "fault": st.fault,
                }),
            );
        }
        if let (Some(p), Some(a)) = (
            res.cell(sig, Mode::Passive, NOMINAL_MASS_KG),
            res.cell(sig, Mode::Active, NOMINAL_MASS_KG),
        ) {
            let imp = |p: f64, a: f64| (p - a) / p * 100.0;
            row.insert(
                "improvement".into(),
                json!({
                    "seat_pct": imp(p.stats.seat.mean, a.stats.seat.mean),
                    "max_rel_disp_pct": imp(p.stats.travel_mm.mean, a.stats.travel_mm.mean),
                    "paper_seat_pct": imp(ps, as_),
                    "paper_max_rel_disp_pct": imp(pd, ad),
                }),
            );
        }
        t3.insert(sig.into(), Value::Object(row));
    }
    t3
}

/// Table 4: Δ of SEAT and travel over the masses beside the paper's, per signal and mode.
fn table4(res: &PaperResults) -> serde_json::Map<String, Value> {
    let s = &res.settings;
    let mut t4 = serde_json::Map::new();
    for (sig, pps, ppd, pas, pad) in TABLE4 {
        let mut row = serde_json::Map::new();
        for (mode, paper_s, paper_d) in [(Mode::Passive, pps, ppd), (Mode::Active, pas, pad)] {
            let (ds, ds_sd) = delta(res, sig, mode, false);
            let (dd, dd_sd) = delta(res, sig, mode, true);
            let by_mass: Vec<Value> = s
                .masses_kg
                .iter()
                .filter_map(|&m| res.cell(sig, mode, m))
                .map(|c| {
                    json!({
                        "mass_kg": c.mass_kg,
                        "seat": c.stats.seat.mean,
                        "seat_std": c.stats.seat.std,
                        "max_rel_disp_mm": c.stats.travel_mm.mean,
                        "max_rel_disp_std_mm": c.stats.travel_mm.std,
                        "mean_offset_mm": c.stats.mean_offset_mm.mean,
                        "fault": c.stats.fault,
                    })
                })
                .collect();
            row.insert(
                mode.key().into(),
                json!({
                    "d_seat_pct": ds,
                    "d_disp_pct": dd,
                    "d_seat_pct_seed_std": ds_sd,
                    "d_disp_pct_seed_std": dd_sd,
                    "paper_d_seat_pct": paper_s,
                    "paper_d_disp_pct": paper_d,
                    "d_seat_err_pts": ds - paper_s,
                    "d_disp_err_pts": dd - paper_d,
                    "by_mass": by_mass,
                }),
            );
        }
        t4.insert(sig.into(), Value::Object(row));
    }
    t4
}

/// How SEAT and travel at m̄ scatter over the seeds for each prefix length.
fn seed_scatter(res: &PaperResults) -> Vec<Value> {
    let s = &res.settings;
    res
        .cells
        .iter()
        .filter(|c| c.mass_kg == NOMINAL_MASS_KG)
        .map(|c| {
            let lengths: Vec<Value> = s
                .prefix_lengths_s
                .iter()
                .enumerate()
                .map(|(j, &l)| {
                    let seat: Vec<f64> = c
                        .prefixes
                        .iter()
                        .filter_map(|p| p.get(j).map(|x| x.seat))
                        .collect();
                    let tr: Vec<f64> = c
                        .prefixes
                        .iter()
                        .filter_map(|p| p.get(j).map(|x| x.travel_mm))
                        .collect();
                    let st = Stat::of(&seat);
                    json!({
                        "length_s": l,
                        "seat": st,
                        "seat_seed_cv_pct": st.cv_pct(),
                        "seat_max_dev_pct": seat.iter().map(|v| ((v - st.mean) / st.mean * 100.0).abs()).fold(0.0, f64::max),
                        "travel_mm": Stat::of(&tr),
                    })
                })
                .collect();
            json!({"signal": c.signal, "mode": c.mode.key(), "by_length": lengths})
        })
        .collect()
}
