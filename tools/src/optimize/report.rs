//! report.md of `seat optimize`: the chosen designs and how they were chosen, their
//! figures on the test seeds under every rig condition beside the paper's gains, the air
//! budget and the front's knee between SEAT and air, the EM6 study, the lab's ISO 7096
//! test and the lockstep check.

use super::eval::{Evaluation, Scenarios, Stage};
use super::validate::{ValidatedDesign, Validation};
use super::{LawRun, Settings};
use serde::Serialize;
use std::fmt::Write as _;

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
        for si in 0..e.rows() {
            let sig = e.row_label(si);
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

/// Everything a run produced, for the outputs.
pub struct Outputs<'a> {
    /// The training scenarios.
    pub train: &'a Scenarios,
    /// The reference's results on them.
    pub reference: &'a Evaluation,
    /// Each law's search.
    pub runs: &'a [LawRun],
    /// The report's figures of the chosen designs.
    pub val: &'a Validation,
    /// The lab tests.
    pub lab: &'a [super::lab::LabResult],
    /// The EM6 study.
    pub em6: &'a super::em6::Em6,
    /// Search wall time, s.
    pub search_s: f64,
    /// Total wall time, s.
    pub wall_s: f64,
    /// CPU time of the process (user + system) at the end of the search, s.
    pub search_cpu_s: f64,
    /// CPU time of the process at the end, s.
    pub cpu_s: f64,
}

/// What a law's search cost, with the early rejection.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Cost {
    /// Designs evaluated.
    pub designs: usize,
    /// Rejected by the screen (a run's first --screen-s).
    pub rejected_screen: usize,
    /// Rejected in a full run.
    pub rejected_full: usize,
    /// Evaluated in full.
    pub passed: usize,
    /// Ticks simulated.
    pub sim_ticks: u64,
    /// Ticks every design's full evaluation would have taken.
    pub full_ticks: u64,
}

impl Cost {
    /// The cost of `r` on `train`.
    pub fn of(r: &LawRun, train: &Scenarios) -> Cost {
        let n = |st: Stage| r.archive.iter().filter(|d| d.stage == st).count();
        Cost {
            designs: r.archive.len(),
            rejected_screen: n(Stage::Screen),
            rejected_full: n(Stage::Full),
            passed: n(Stage::Passed),
            sim_ticks: r.archive.iter().map(|d| d.sim_ticks).sum(),
            full_ticks: (r.archive.len() * train.list.len() * train.run_ticks()) as u64,
        }
    }
}

fn cost_md(md: &mut String, o: &Outputs<'_>) {
    let _ = writeln!(md, "## Cost of the search\n");
    let _ = writeln!(
        md,
        "| law | designs | rejected by the screen | rejected in a full run | evaluated in full | simulated, s | all in full, s | saved |"
    );
    let _ = writeln!(md, "|---|---|---|---|---|---|---|---|");
    for r in o.runs {
        let c = Cost::of(r, o.train);
        let _ = writeln!(
            md,
            "| {} | {} | {} | {} | {} | {:.0} | {:.0} | {:.1} % |",
            r.kind.key(),
            c.designs,
            c.rejected_screen,
            c.rejected_full,
            c.passed,
            c.sim_ticks as f64 * 1e-3,
            c.full_ticks as f64 * 1e-3,
            (1.0 - c.sim_ticks as f64 / c.full_ticks.max(1) as f64) * 100.0
        );
    }
    md.push('\n');
}

fn choice_md(md: &mut String, o: &Outputs<'_>) {
    let _ = writeln!(
        md,
        "## The choice: candidates tried on the validation set\n"
    );
    let _ = writeln!(
        md,
        "The candidates come from every design the search evaluated (its archive), not only its Pareto front (front.csv, front.md: the end-stop-feasible designs non-dominated in the six objectives; the design column says whether a candidate is on it): each within all three constraints of the search on the training set (no end-stop contact, no training cell worse than the paper's gains, air within the budget), better than the paper's gains in at least one cell, and not the paper's gains themselves. The first (best worst-case SEAT; for the extended law first those that halve the paper's Δ SEAT) that also holds on the validation set (no cell worse, no end-stop contact, air within the budget) is chosen.\n"
    );
    let _ = writeln!(
        md,
        "| law | design | train worst SEAT ratio | train largest cell ratio | train air / budget | validation worst SEAT ratio | validation largest cell ratio | validation end-stop, mm | validation air / budget | holds |"
    );
    let _ = writeln!(md, "|---|---|---|---|---|---|---|---|---|---|");
    for r in o.runs {
        if r.tried.is_empty() {
            let _ = writeln!(
                md,
                "| {} | (no candidate: no evaluated design is within the three constraints and better than the paper's gains somewhere) | | | | | | | | |",
                r.kind.key()
            );
        }
        for t in &r.tried {
            let _ = writeln!(
                md,
                "| {} | {}-{} ({}) | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} | {:.1} | {:.3} | {} |",
                r.kind.key(),
                r.kind.key(),
                t.index,
                if r.front.contains(&t.index) {
                    "on the front"
                } else {
                    "off the front"
                },
                t.train.worst_seat_ratio,
                t.train.dominance,
                t.train.air_ratio,
                t.validation.worst_seat_ratio,
                t.validation.dominance,
                t.validation.endstop_mm,
                t.validation.air_ratio,
                if t.holds { "**yes: chosen**" } else { "no" }
            );
        }
        if r.chosen.is_none() {
            let _ = writeln!(
                md,
                "| {} | none held: no design is chosen, the paper's gains stay | | | | | | | | |",
                r.kind.key()
            );
        }
    }
    md.push('\n');
}

/// Worst-case SEAT per signal under each condition, every design beside the paper's.
fn conditions_md(md: &mut String, val: &Validation) {
    let e0 = &val.designs[0].heldout;
    let _ = writeln!(
        md,
        "### Worst-case SEAT over the masses per signal and rig condition (test seeds)\n"
    );
    let labels: Vec<String> = e0.conditions.iter().map(|c| c.label()).collect();
    let _ = writeln!(
        md,
        "| design | signal | {} | largest cell ratio (any mass and condition) |",
        labels.join(" | ")
    );
    let _ = writeln!(md, "|---|---|{}---|", "---|".repeat(labels.len()));
    for d in &val.designs {
        let e = &d.heldout;
        for (si, sig) in e.signals.iter().enumerate() {
            let mut cells = Vec::new();
            let mut largest = f64::NEG_INFINITY;
            for ci in 0..e.conditions.len() {
                let r = e.row(ci, si);
                let w = e.worst_seat(r);
                cells.push(format!(
                    "{w:.3} ({:+.1} %)",
                    (w / e0.worst_seat(r) - 1.0) * 100.0
                ));
                for (c, c0) in e.cells[r].iter().zip(&e0.cells[r]) {
                    largest = largest.max(c.seat / c0.seat);
                }
            }
            let _ = writeln!(
                md,
                "| {} | {sig} | {} | {largest:.3} |",
                d.name,
                cells.join(" | ")
            );
        }
    }
    md.push('\n');
}

fn air_md(md: &mut String, s: &Settings, val: &Validation) {
    let _ = writeln!(
        md,
        "### Air per signal (test seeds, mean over masses and conditions) against the budget\n"
    );
    let _ = writeln!(
        md,
        "| design | signal | air, Nl/min | budget, Nl/min | within |"
    );
    let _ = writeln!(md, "|---|---|---|---|---|");
    for d in &val.designs {
        for (si, sig) in d.heldout.signals.iter().enumerate() {
            let air = d.heldout.signal_air_nl_min(si);
            let b = s.air_budget_nl_min[si];
            let _ = writeln!(
                md,
                "| {} | {sig} | {air:.1} | {b:.1} | {} |",
                d.name,
                if air <= b { "yes" } else { "no" }
            );
        }
    }
    md.push('\n');
}

/// The SEAT–air front of a law's feasible designs with no training cell worse than the
/// paper's gains: (air, worst SEAT ratio) non-dominated, by air.
pub fn seat_air_front(r: &LawRun) -> Vec<(f64, f64)> {
    let mut p: Vec<(f64, f64)> = r
        .archive
        .iter()
        .filter(|d| d.feasible() && d.obj.dominance <= 1.0)
        .map(|d| (d.obj.air_nl_min, d.obj.worst_seat_ratio))
        .filter(|(a, w)| a.is_finite() && w.is_finite())
        .collect();
    p.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.total_cmp(&b.1)));
    let mut front: Vec<(f64, f64)> = Vec::new();
    for q in p {
        if front.last().is_none_or(|l| q.1 < l.1) {
            front.push(q);
        }
    }
    front
}

/// The knee of a front: the point farthest from the chord between its ends (both axes
/// scaled to their span).
pub fn knee(front: &[(f64, f64)]) -> Option<usize> {
    let (a, b) = (front.first()?, front.last()?);
    let (sx, sy) = ((b.0 - a.0).max(1e-12), (a.1 - b.1).max(1e-12));
    (0..front.len()).max_by(|&i, &j| {
        let d = |k: usize| {
            let (x, y) = ((front[k].0 - a.0) / sx, (a.1 - front[k].1) / sy);
            y - x
        };
        d(i).total_cmp(&d(j))
    })
}

fn knee_md(md: &mut String, s: &Settings, o: &Outputs<'_>) {
    let _ = writeln!(
        md,
        "## What each Nl/min buys: the front between SEAT and air\n"
    );
    let budget = super::eval::mean_of(s.air_budget_nl_min.iter().copied());
    let _ = writeln!(
        md,
        "Feasible designs with no training cell worse than the paper's gains, non-dominated in (mean air, worst-case SEAT ratio), training set; at most 12 rows per law, the knee (farthest from the chord between the ends) marked. Mean budget over the signals: {budget:.1} Nl/min.\n"
    );
    let _ = writeln!(
        md,
        "| law | mean air, Nl/min | worst SEAT ratio | SEAT ratio per extra Nl/min (vs the row before) | |"
    );
    let _ = writeln!(md, "|---|---|---|---|---|");
    for r in o.runs {
        let f = seat_air_front(r);
        let k = knee(&f);
        let step = (f.len() as f64 / 12.0).ceil().max(1.0) as usize;
        let mut prev: Option<(f64, f64)> = None;
        for (i, p) in f.iter().enumerate() {
            if i % step != 0 && Some(i) != k && i + 1 != f.len() {
                continue;
            }
            let slope = prev.map_or(String::new(), |q| {
                format!("{:.5}", (p.1 - q.1) / (p.0 - q.0).max(1e-12))
            });
            let _ = writeln!(
                md,
                "| {} | {:.1} | {:.3} | {slope} | {} |",
                r.kind.key(),
                p.0,
                p.1,
                if Some(i) == k { "**knee**" } else { "" }
            );
            prev = Some(*p);
        }
    }
    md.push('\n');
}

fn settings_md(md: &mut String, s: &Settings, o: &Outputs<'_>) {
    let a = &s.args;
    let labels =
        |c: &[super::Condition]| c.iter().map(|c| c.label()).collect::<Vec<_>>().join(", ");
    let _ = writeln!(md, "## Settings\n");
    let _ = writeln!(
        md,
        "- Training: rig conditions [{}] × signals {:?} × masses {:?} kg × seeds {:?}, {} s analysed after {} s settle: {} runs per evaluation; early rejection: every run's first {} s first.",
        labels(&s.train_conditions),
        a.signals,
        a.masses,
        a.train_seeds,
        a.duration,
        a.settle,
        o.train.list.len(),
        a.screen_s
    );
    let _ = writeln!(
        md,
        "- Validation set of the choice: seeds {:?}, conditions [{}], {} s, at most {} candidates per law. Report's held-out figures: test seeds {:?} (used by neither search nor choice), the same conditions; classes {:?} (nominal condition).",
        a.validation_seeds,
        labels(&s.validation_conditions),
        a.validation_duration,
        a.candidates,
        a.test_seeds,
        a.validation_classes,
    );
    let budget: Vec<String> = a
        .signals
        .iter()
        .zip(&s.air_budget_nl_min)
        .map(|(sig, b)| format!("{sig} {b:.1}"))
        .collect();
    let _ = writeln!(
        md,
        "- Air budget, Nl/min ({}): {}.",
        if a.air_budget_nl_min.is_some() {
            "--air-budget-nl-min"
        } else {
            "the paper's gains' training air + 25 %"
        },
        budget.join(", ")
    );
    let _ = writeln!(
        md,
        "- Optimiser: NSGA-II (`moors` 0.2.11), seed {}, population {}, budget {} evaluations; objectives (minimised): mean over signals × conditions of worst-case SEAT / paper's, mean SEAT ratio, largest SEAT ratio of any (condition, signal, mass), max travel, mean air, mean Δ SEAT; constraints (constraint-domination: feasible before infeasible, less violation first): no excursion within {} mm of either end stop, no (condition, signal, mass) cell with SEAT worse than the paper's gains, air within the budget of every signal.",
        a.seed, a.population, a.budget, a.stroke_margin_mm
    );
    for r in o.runs {
        let _ = writeln!(
            md,
            "- `{}`: {} evaluations, {} on the front, {} clear of the end stops, {} within all three constraints{}.",
            r.kind.key(),
            r.archive.len(),
            r.front.len(),
            r.archive.iter().filter(|d| d.feasible()).count(),
            r.archive.iter().filter(|d| d.within_constraints()).count(),
            if r.started_from > 0 {
                format!(
                    "; its initial population started from the paper's gains and the {} best candidates of the paper-law search (neutral extensions)",
                    r.started_from
                )
            } else {
                String::new()
            }
        );
    }
}

/// The whole report.
pub fn report_md(s: &Settings, o: &Outputs<'_>) -> String {
    let mut md = String::from("# seat optimize: gains that survive the rig\n\n");
    let command: Vec<String> = std::iter::once("seat".to_string())
        .chain(std::env::args().skip(1))
        .collect();
    let _ = writeln!(md, "Command: `{}`  ", command.join(" "));
    let _ = writeln!(
        md,
        "Wall time: search {:.1} s, total {:.1} s on {} threads; CPU time (user + system): search {:.1} s, total {:.1} s (the machine may have been shared: see the issue note).\n",
        o.search_s,
        o.wall_s,
        rayon::current_num_threads(),
        o.search_cpu_s,
        o.cpu_s
    );
    settings_md(&mut md, s, o);
    let _ = writeln!(md, "\n## Chosen designs\n");
    for d in &o.val.designs {
        let _ = writeln!(md, "{}", law_line(d));
    }
    md.push('\n');
    choice_md(&mut md, o);
    cost_md(&mut md, o);
    let designs: Vec<&ValidatedDesign> = o.val.designs.iter().collect();
    let _ = writeln!(md, "## Test seeds under every rig condition\n");
    conditions_md(&mut md, o.val);
    air_md(&mut md, s, o.val);
    summary(&mut md, "Summary per signal and condition", &designs, |d| {
        &d.heldout
    });
    let nominal: Vec<ValidatedDesign> = o
        .val
        .designs
        .iter()
        .map(|d| ValidatedDesign {
            heldout: d.heldout.condition(0),
            ..d.clone()
        })
        .collect();
    let nominal: Vec<&ValidatedDesign> = nominal.iter().collect();
    let label = o.val.designs[0].heldout.conditions[0].label();
    table3(
        &mut md,
        &format!("Every signal and mass, {label} (Table 3 layout)"),
        &nominal,
        |d| &d.heldout,
    );
    knee_md(&mut md, s, o);
    let _ = writeln!(md, "## Beyond the training set\n");
    summary(
        &mut md,
        "Classes not trained on (first test seed)",
        &designs,
        |d| &d.classes,
    );
    super::em6::md(&mut md, o.em6);
    super::lab::md(&mut md, o.lab);
    lockstep_md(&mut md, o.val);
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
