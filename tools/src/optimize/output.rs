//! The run folder of `seat optimize`: `front.csv` / `front.md` (the Pareto front of each
//! law with the paper's gains as the first row), `front.svg`, `designs/*.toml` (one
//! config per front design; `seat simulate`, `seat paper` and `bridge run` accept them),
//! `chosen/*.toml`, `report.md`, `optimize.json`.

use super::eval::{Evaluation, Objectives, Scenarios};
use super::space::write_config;
use super::validate::{ValidatedDesign, Validation};
use super::{LawRun, Settings};
use anyhow::Context;
use seat_controller::LawParams;
use std::fmt::Write as _;

/// The columns of the front after `law,id`.
fn header(signals: &[String]) -> String {
    let mut h = String::from(
        "k1_v_s2_m,k2_v_s_m,k3_v_m,light_k1_scale,light_k2_scale,light_k3_scale,heavy_k1_scale,heavy_k2_scale,heavy_k3_scale,ki_v_m_s,limit_v,dead_band_v,worst_seat_ratio,mean_seat_ratio,dominance,travel_mm,air_nl_min,delta_seat_pct",
    );
    for s in signals {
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
    for si in 0..e.signals.len() {
        r.extend([e.worst_seat(si), e.mean_seat(si), e.delta_seat_pct(si)]);
    }
    r
}

/// front.csv, front.md and designs/*.toml.
fn write_front(s: &Settings, reference: &Evaluation, runs: &[LawRun]) -> anyhow::Result<()> {
    let out = &s.args.out;
    let ref_obj = Objectives::of(reference, reference);
    let mut csv = format!("law,id,{}\n", header(&reference.signals));
    let mut md = String::from("# Pareto fronts (training scenarios)\n\n");
    let cols: Vec<String> = header(&reference.signals)
        .split(',')
        .map(String::from)
        .collect();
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
            line(r.kind.key(), &i.to_string(), &row(&d.law, &d.eval, &d.obj));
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
pub fn write_all(
    s: &Settings,
    train: &Scenarios,
    reference: &Evaluation,
    runs: &[LawRun],
    val: &Validation,
    search_s: f64,
    wall_s: f64,
) -> anyhow::Result<()> {
    let out = &s.args.out;
    write_front(s, reference, runs)?;
    super::plot::front_svg(&out.join("front.svg"), reference, runs)?;
    let md = report_md(s, train, runs, val, search_s, wall_s);
    std::fs::write(out.join("report.md"), md).context("writing report.md")?;
    let json = serde_json::json!({
        "validation": val,
        "search": runs.iter().map(|r| serde_json::json!({
            "law": r.kind,
            "evaluations": r.archive.len(),
            "front": r.front,
            "chosen": r.chosen,
            "chosen_objectives": r.chosen.map(|i| r.archive[i].obj),
        })).collect::<Vec<_>>(),
        "search_wall_s": search_s,
        "wall_s": wall_s,
    });
    std::fs::write(
        out.join("optimize.json"),
        serde_json::to_string_pretty(&json)? + "\n",
    )
    .context("writing optimize.json")?;
    Ok(())
}

fn law_line(d: &ValidatedDesign) -> String {
    let l = &d.law;
    let mut t = format!(
        "K1 = {:.4} V·s²/m, K2 = {:.4} V·s/m, K3 = {:.4} V/m",
        l.k1_v_s2_m, l.k2_v_s_m, l.k3_v_m
    );
    if l.schedule.enabled {
        let c = &l.schedule;
        let _ = write!(
            t,
            "; schedule (beyond the paper) light ×({:.3}, {:.3}, {:.3}) at {:.0} Pa, heavy ×({:.3}, {:.3}, {:.3}) at {:.0} Pa",
            c.light_k1_scale,
            c.light_k2_scale,
            c.light_k3_scale,
            c.light_pressure_pa,
            c.heavy_k1_scale,
            c.heavy_k2_scale,
            c.heavy_k3_scale,
            c.heavy_pressure_pa
        );
    }
    if l.integral.enabled() {
        let _ = write!(
            t,
            "; integral (beyond the paper) K_I = {:.4} V/(m·s), limit {:.3} V",
            l.integral.ki_v_m_s, l.integral.limit_v
        );
    }
    if l.dead_band_v != 0.0 {
        let _ = write!(t, "; dead band (beyond the paper) {:.4} V", l.dead_band_v);
    }
    format!("- **{}** (`{}`): {t}", d.name, d.config.display())
}

/// Table 3 layout: SEAT and travel of every design per signal and mass.
fn table3(
    md: &mut String,
    title: &str,
    designs: &[&ValidatedDesign],
    pick: impl Fn(&ValidatedDesign) -> &Evaluation,
) {
    let _ = writeln!(md, "### {title}\n");
    let names: Vec<&str> = designs.iter().map(|d| d.name.as_str()).collect();
    let _ = writeln!(
        md,
        "| signal | mass, kg | {} | {} | {} |",
        names
            .iter()
            .map(|n| format!("SEAT {n}"))
            .collect::<Vec<_>>()
            .join(" | "),
        names
            .iter()
            .map(|n| format!("travel {n}, mm"))
            .collect::<Vec<_>>()
            .join(" | "),
        names
            .iter()
            .map(|n| format!("offset {n}, mm"))
            .collect::<Vec<_>>()
            .join(" | "),
    );
    let _ = writeln!(md, "|---|---|{}", "---|".repeat(3 * names.len()));
    let e0 = pick(designs[0]);
    for (si, sig) in e0.signals.iter().enumerate() {
        for (mi, m) in e0.masses_kg.iter().enumerate() {
            let c = |f: &dyn Fn(&super::CellOut) -> f64, p: usize| {
                designs
                    .iter()
                    .map(|d| format!("{:.*}", p, f(&pick(d).cells[si][mi])))
                    .collect::<Vec<_>>()
                    .join(" | ")
            };
            let _ = writeln!(
                md,
                "| {sig} | {m} | {} | {} | {} |",
                c(&|x| x.seat, 3),
                c(&|x| x.travel_mm, 1),
                c(&|x| x.mean_offset_mm, 1)
            );
        }
    }
    md.push('\n');
}

/// Summary per signal: worst-case SEAT, Δ SEAT, Δ travel, with the change against the
/// first design (the paper's gains); then travel, air and end-stop contact over all.
fn summary(
    md: &mut String,
    title: &str,
    designs: &[&ValidatedDesign],
    pick: impl Fn(&ValidatedDesign) -> &Evaluation,
) {
    let _ = writeln!(md, "### {title}\n");
    let _ = writeln!(
        md,
        "| design | signal | worst SEAT (vs paper) | mean SEAT | Δ SEAT % (Table 4) | Δ travel % | max travel, mm | air, Nl/min | end-stop contact, mm |"
    );
    let _ = writeln!(md, "|---|---|---|---|---|---|---|---|---|");
    let e0 = pick(designs[0]);
    for d in designs {
        let e = pick(d);
        for (si, sig) in e.signals.iter().enumerate() {
            let w = e.worst_seat(si);
            let travel: Vec<f64> = e.cells[si].iter().map(|c| c.travel_mm).collect();
            let nom = e
                .masses_kg
                .iter()
                .position(|&m| m == crate::paper::NOMINAL_MASS_KG)
                .unwrap_or(0);
            let _ = writeln!(
                md,
                "| {} | {sig} | {w:.3} ({:+.1} %) | {:.3} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} |",
                d.name,
                (w / e0.worst_seat(si) - 1.0) * 100.0,
                e.mean_seat(si),
                e.delta_seat_pct(si),
                seat_metrics::robustness_pct(&travel, travel[nom]),
                travel.iter().copied().fold(f64::NEG_INFINITY, f64::max),
                super::eval::mean_of(e.cells[si].iter().map(|c| c.air_nl_min)),
                e.cells[si].iter().map(|c| c.endstop_mm).fold(0.0, f64::max),
            );
        }
    }
    md.push('\n');
}

fn settings_md(md: &mut String, s: &Settings, train: &Scenarios, runs: &[LawRun]) {
    let a = &s.args;
    let _ = writeln!(md, "## Settings\n");
    let _ = writeln!(
        md,
        "- Training: signals {:?} × masses {:?} kg × seeds {:?}, {} s analysed after {} s settle: {} runs per evaluation.",
        a.signals,
        a.masses,
        a.train_seeds,
        a.duration,
        a.settle,
        train.list.len()
    );
    let _ = writeln!(
        md,
        "- Validation: held-out seeds {:?} (disjoint from training), {} s; classes {:?}; valve t_0 5 and 10 ms; extra loop delay {} ticks (1 + d = 5 ms budget).",
        a.validation_seeds,
        a.validation_duration,
        a.validation_classes,
        super::validate::BUDGET_DELAY_TICKS
    );
    let _ = writeln!(
        md,
        "- Optimiser: NSGA-II (`moors` 0.2.11), seed {}, population {}, budget {} evaluations; objectives (minimised): mean over signals of worst-case SEAT / paper's, mean SEAT ratio, largest SEAT ratio of any (signal, mass), max travel, mean air, mean Δ SEAT; constraint: no excursion within {} mm of either end stop; chosen: no (signal, mass) worse than the paper's gains, then the best worst-case SEAT (extended: first among those with half the paper's Δ).",
        a.seed, a.population, a.budget, a.stroke_margin_mm
    );
    for r in runs {
        let _ = writeln!(
            md,
            "- `{}`: {} evaluations, {} on the front, {} feasible.",
            r.kind.key(),
            r.archive.len(),
            r.front.len(),
            r.archive.iter().filter(|d| d.feasible()).count()
        );
    }
}

fn report_md(
    s: &Settings,
    train: &Scenarios,
    runs: &[LawRun],
    val: &Validation,
    search_s: f64,
    wall_s: f64,
) -> String {
    let mut md = String::from("# seat optimize: gains robust to the operator's mass\n\n");
    let command: Vec<String> = std::iter::once("seat".to_string())
        .chain(std::env::args().skip(1))
        .collect();
    let _ = writeln!(md, "Command: `{}`  ", command.join(" "));
    let _ = writeln!(
        md,
        "Wall time: search {search_s:.1} s, total {wall_s:.1} s on {} threads (the machine may have been shared: see the issue note).\n",
        rayon::current_num_threads()
    );
    settings_md(&mut md, s, train, runs);
    let _ = writeln!(md, "\n## Chosen designs\n");
    for d in &val.designs {
        let _ = writeln!(md, "{}", law_line(d));
    }
    md.push('\n');
    let designs: Vec<&ValidatedDesign> = val.designs.iter().collect();
    let _ = writeln!(md, "## Held-out seeds (Table 3 and Table 4 layouts)\n");
    summary(&mut md, "Summary per signal", &designs, |d| &d.heldout);
    table3(
        &mut md,
        "Every signal and mass (Table 3 layout)",
        &designs,
        |d| &d.heldout,
    );
    let _ = writeln!(md, "## Beyond the training set\n");
    summary(
        &mut md,
        "Classes not trained on (first held-out seed)",
        &designs,
        |d| &d.classes,
    );
    for (k, &t0) in super::validate::VALVE_TIME_CONSTANTS_S.iter().enumerate() {
        summary(
            &mut md,
            &format!("Valve time constant {} ms", t0 * 1e3),
            &designs,
            |d| &d.valve[k].1,
        );
    }
    summary(
        &mut md,
        "Extra loop delay of the 5 ms budget",
        &designs,
        |d| &d.delay,
    );
    lockstep_md(&mut md, val);
    md
}

fn lockstep_md(md: &mut String, val: &Validation) {
    let _ = writeln!(
        md,
        "## Three-process lockstep (`bridge run --mode lockstep --config chosen/NAME.toml`)\n"
    );
    let _ = writeln!(
        md,
        "| design | signal | mass, kg | seed | SEAT in-process | SEAT bridge | travel in-process, mm | travel bridge, mm | air in-process | air bridge | largest relative difference |"
    );
    let _ = writeln!(md, "|---|---|---|---|---|---|---|---|---|---|---|");
    let mut any = false;
    for d in &val.designs {
        for c in &d.lockstep {
            any = true;
            let (s, t, a) = c.in_process;
            match &c.bridge {
                Ok((bs, bt, ba)) => {
                    let diff = [(s, *bs), (t, *bt), (a, *ba)]
                        .iter()
                        .map(|(x, y)| ((x - y) / x).abs())
                        .fold(0.0, f64::max);
                    let _ = writeln!(
                        md,
                        "| {} | {} | {} | {} | {s:.6} | {bs:.6} | {t:.3} | {bt:.3} | {a:.3} | {ba:.3} | {diff:.1e} |",
                        d.name, c.signal, c.mass_kg, c.seed
                    );
                }
                Err(e) => {
                    let _ = writeln!(
                        md,
                        "| {} | {} | {} | {} | {s:.6} | not run: {} | {t:.3} | | {a:.3} | | |",
                        d.name,
                        c.signal,
                        c.mass_kg,
                        c.seed,
                        e.replace('|', "/")
                    );
                }
            }
        }
    }
    if !any {
        let _ = writeln!(md, "| (skipped: --no-bridge) | | | | | | | | | | |");
    }
    md.push('\n');
}
