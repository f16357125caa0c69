//! The run folder of `seat optimize`: `front.csv` / `front.md` (the Pareto front of each
//! law with the paper's gains as the first row), `front.svg`, `designs/*.toml` (one
//! config per front design; `seat simulate`, `seat paper` and `bridge run` accept them),
//! `chosen/*.toml`, `report.md`, `optimize.json`.

use super::eval::Evaluation;
use super::objectives::Objectives;
use super::space::write_config;
use super::{LawRun, Settings};
use anyhow::Context;
use seat_controller::LawParams;
use std::fmt::Write as _;

/// The columns of the front after `law,id`.
fn header(rows: &[String]) -> String {
    let mut h = String::from(
        "k1_v_s2_m,k2_v_s_m,k3_v_m,light_k1_scale,light_k2_scale,light_k3_scale,heavy_k1_scale,heavy_k2_scale,heavy_k3_scale,ki_v_m_s,limit_v,dead_band_v,worst_seat_ratio,mean_seat_ratio,dominance,travel_mm,air_nl_min,delta_seat_pct",
    );
    for s in rows {
        let _ = write!(h, ",{s}_worst_seat,{s}_mean_seat,{s}_delta_seat_pct");
    }
    h
}

fn row(law: &LawParams, e: &Evaluation, o: &Objectives) -> Vec<f64> {
    let sc = &law.schedule;
    let on = |v: f64| if sc.enabled { v } else { 1.0 };
    let mut r = vec![
        law.k1_v_s2_m,
        law.k2_v_s_m,
        law.k3_v_m,
        on(sc.light_k1_scale),
        on(sc.light_k2_scale),
        on(sc.light_k3_scale),
        on(sc.heavy_k1_scale),
        on(sc.heavy_k2_scale),
        on(sc.heavy_k3_scale),
        law.integral.ki_v_m_s,
        law.integral.limit_v,
        law.dead_band_v,
        o.worst_seat_ratio,
        o.mean_seat_ratio,
        o.dominance,
        o.travel_mm,
        o.air_nl_min,
        o.delta_seat_pct,
    ];
    for si in 0..e.rows() {
        r.extend([e.worst_seat(si), e.mean_seat(si), e.delta_seat_pct(si)]);
    }
    r
}

/// The row labels of front.csv (condition × signal, `EM3 d=4 t0=20ms` → `EM3_d4_t20ms`).
fn row_names(e: &Evaluation) -> Vec<String> {
    (0..e.rows())
        .map(|r| {
            e.row_label(r)
                .replace(" d=", "_d")
                .replace(" t0=", "_t")
                .replace(' ', "_")
        })
        .collect()
}

/// front.csv, front.md and designs/*.toml.
fn write_front(s: &Settings, reference: &Evaluation, runs: &[LawRun]) -> anyhow::Result<()> {
    let out = &s.args.out;
    let ref_obj = Objectives::of(reference, reference, &s.air_budget_nl_min);
    let names = row_names(reference);
    let mut csv = format!("law,id,{}\n", header(&names));
    let mut md = String::from("# Pareto fronts (training scenarios)\n\n");
    let cols: Vec<String> = header(&names).split(',').map(String::from).collect();
    let _ = writeln!(md, "| law | id | {} |", cols.join(" | "));
    let _ = writeln!(md, "|{}", "---|".repeat(cols.len() + 2));
    let mut line = |law: &str, id: &str, r: &[f64]| {
        let v: Vec<String> = r.iter().map(|x| format!("{x:.6}")).collect();
        let _ = writeln!(csv, "{law},{id},{}", v.join(","));
        let v: Vec<String> = r.iter().map(|x| format!("{x:.3}")).collect();
        let _ = writeln!(md, "| {law} | {id} | {} |", v.join(" | "));
    };
    line(
        "paper",
        "reference",
        &row(&s.reference, reference, &ref_obj),
    );
    for r in runs {
        for &i in &r.front {
            let d = &r.archive[i];
            let Some(e) = &d.eval else { continue };
            line(r.kind.key(), &i.to_string(), &row(&d.law, e, &d.obj));
            let p = out
                .join("designs")
                .join(format!("{}-{i}.toml", r.kind.key()));
            write_config(&p, &s.plant, &d.law, &format!("{}-{i}", r.kind.key()))?;
        }
    }
    std::fs::write(out.join("front.csv"), csv).context("writing front.csv")?;
    std::fs::write(out.join("front.md"), md).context("writing front.md")?;
    Ok(())
}

/// Writes every output file.
pub fn write_all(s: &Settings, o: &super::report::Outputs<'_>) -> anyhow::Result<()> {
    let out = &s.args.out;
    write_front(s, o.reference, o.runs)?;
    super::plot::front_svg(&out.join("front.svg"), o.reference, o.runs)?;
    let md = super::report::report_md(s, o);
    std::fs::write(out.join("report.md"), md).context("writing report.md")?;
    let json = serde_json::json!({
        "validation": o.val,
        "air_budget_nl_min": s.air_budget_nl_min,
        "train_conditions": s.train_conditions,
        "validation_conditions": s.validation_conditions,
        "search": o.runs.iter().map(|r| serde_json::json!({
            "law": r.kind,
            "evaluations": r.archive.len(),
            "front": r.front,
            "chosen": r.chosen,
            "chosen_objectives": r.chosen.map(|i| r.archive[i].obj),
            "tried": r.tried,
            "cost": super::report::Cost::of(r, o.train),
        })).collect::<Vec<_>>(),
        "lab": o.lab,
        "em6": o.em6,
        "search_wall_s": o.search_s,
        "wall_s": o.wall_s,
        "search_cpu_s": o.search_cpu_s,
        "cpu_s": o.cpu_s,
    });
    std::fs::write(
        out.join("optimize.json"),
        serde_json::to_string_pretty(&json)? + "\n",
    )
    .context("writing optimize.json")?;
    Ok(())
}
