//! The choice of a law's design (issue 26): every design of the law's archive within all
//! three constraints of the search on the training set (no end-stop contact, no training
//! cell (condition × signal × mass) worse than the reference, the paper's gains, and air
//! within the budget of every signal) and better than the reference in at least one cell
//! is a candidate, the reference itself excepted; best worst-case SEAT first (the extended
//! law first among those that also halve the reference's Δ SEAT). Each is tried on the
//! in-run validation set (its own seeds, every validation condition, longer runs) and the
//! first that holds there is chosen: no validation cell worse than the reference's, no
//! end-stop contact, air within the budget. None holding: no choice (the paper's gains
//! stay), at any budget. The candidates come from the whole archive, not only the
//! end-stop front: the search's constraints put most of its designs near their boundary,
//! where a design can be dominated in the six objectives by one that breaks a constraint.

use super::eval::{Grid, Scenarios};
use super::objectives::Objectives;
use super::search::Design;
use super::{LawKind, Settings};
use seat_controller::LawParams;
use serde::Serialize;

/// The in-run validation set: every validation condition × signal × mass ×
/// `--validation-seeds`, `--validation-duration` long, real contact (margin 0), with the
/// reference's results on it.
pub struct ValidationSet {
    /// The scenarios.
    pub scenarios: Scenarios,
    /// The reference's results.
    pub reference: super::Evaluation,
}

/// Builds the validation set of `s` and evaluates the reference on it.
pub fn validation_set(s: &Settings) -> anyhow::Result<ValidationSet> {
    let a = &s.args;
    let scenarios = Scenarios::new(&Grid {
        signals: &a.signals,
        masses_kg: &a.masses,
        seeds: &a.validation_seeds,
        settle_s: a.settle,
        duration_s: a.validation_duration,
        plant: s.plant,
        conditions: &s.validation_conditions,
        stroke_margin_mm: 0.0,
    })?;
    let reference = scenarios.evaluate(&s.reference);
    Ok(ValidationSet {
        scenarios,
        reference,
    })
}

/// One candidate tried on the validation set.
#[derive(Debug, Clone, Serialize)]
pub struct Tried {
    /// Index in the law's archive.
    pub index: usize,
    /// Its training objectives.
    pub train: Objectives,
    /// Its objectives on the validation set (margin 0: real contact).
    pub validation: Objectives,
    /// It held: validation dominance ≤ 1, no contact, air ratio ≤ 1.
    pub holds: bool,
}

/// True when `o` is no worse than the reference anywhere, clear of the stops and within
/// the air budget: within every constraint of the search ([`Objectives::violation`] 0).
pub fn holds(o: &Objectives) -> bool {
    o.violation() == 0.0
}

/// The paper's own gains (`reference`) under another name: K1–K3 within 1e-9 of its,
/// everything else equal (the search's seed maps back to them through the genes).
fn is_reference(law: &LawParams, reference: &LawParams) -> bool {
    let close = |a: f64, b: f64| (a - b).abs() <= 1e-9 * b.abs().max(1e-12);
    close(law.k1_v_s2_m, reference.k1_v_s2_m)
        && close(law.k2_v_s_m, reference.k2_v_s_m)
        && close(law.k3_v_m, reference.k3_v_m)
        && LawParams {
            k1_v_s2_m: reference.k1_v_s2_m,
            k2_v_s_m: reference.k2_v_s_m,
            k3_v_m: reference.k3_v_m,
            ..*law
        } == *reference
}

/// The candidates of a law's archive in the order they are tried: every design within
/// the three training constraints ([`holds`]), better than `reference` in at least one
/// training cell (mean SEAT ratio below 1), not `reference` itself; by worst-case SEAT,
/// for the extended law first those that also halve the reference's Δ SEAT (its purpose
/// is robustness to the mass).
pub fn candidates(
    kind: LawKind,
    archive: &[Design],
    reference: &LawParams,
    reference_delta: f64,
) -> Vec<usize> {
    let mut pool: Vec<usize> = (0..archive.len())
        .filter(|&i| {
            let d = &archive[i];
            holds(&d.obj) && d.obj.mean_seat_ratio < 1.0 && !is_reference(&d.law, reference)
        })
        .collect();
    let robust = |i: usize| {
        kind == LawKind::Extended && archive[i].obj.delta_seat_pct <= 0.5 * reference_delta
    };
    pool.sort_by(|&a, &b| {
        robust(b).cmp(&robust(a)).then(
            archive[a]
                .obj
                .worst_seat_ratio
                .total_cmp(&archive[b].obj.worst_seat_ratio),
        )
    });
    pool
}

/// Tries the first `--candidates` of `order` on `v`; returns the first that holds and
/// every one tried.
pub fn select(
    s: &Settings,
    v: &ValidationSet,
    archive: &[Design],
    order: &[usize],
) -> (Option<usize>, Vec<Tried>) {
    let mut tried = Vec::new();
    for &i in order.iter().take(s.args.candidates) {
        let e = v.scenarios.evaluate(&archive[i].law);
        let validation = Objectives::of(&e, &v.reference, &s.air_budget_nl_min);
        let ok = holds(&validation);
        tried.push(Tried {
            index: i,
            train: archive[i].obj,
            validation,
            holds: ok,
        });
        if ok {
            return (Some(i), tried);
        }
    }
    (None, tried)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::optimize::Stage;

    fn design(worst: f64, dominance: f64, delta: f64, air_ratio: f64) -> Design {
        Design {
            genes: Vec::new(),
            law: LawParams {
                k1_v_s2_m: 0.5,
                ..LawParams::default()
            },
            eval: None,
            obj: Objectives {
                worst_seat_ratio: worst,
                mean_seat_ratio: worst,
                dominance,
                travel_mm: 50.0,
                air_nl_min: 50.0 * air_ratio,
                delta_seat_pct: delta,
                endstop_mm: 0.0,
                air_ratio,
            },
            stage: Stage::Passed,
            sim_ticks: 0,
        }
    }

    #[test]
    fn a_design_worse_anywhere_is_not_a_candidate() {
        // 0: best on average but one cell 20 % worse; 1: no cell worse; 2: no cell worse
        // and half the reference's Δ (40 %).
        let a = [
            design(0.5, 1.2, 10.0, 0.9),
            design(0.7, 0.9, 30.0, 0.9),
            design(0.8, 0.95, 15.0, 0.9),
        ];
        let paper = LawParams::default();
        assert_eq!(candidates(LawKind::Paper, &a, &paper, 40.0), vec![1, 2]);
        assert_eq!(candidates(LawKind::Extended, &a, &paper, 40.0), vec![2, 1]);
        // Δ of the reference so small that none halves it: SEAT order alone.
        assert_eq!(candidates(LawKind::Extended, &a, &paper, 1.0), vec![1, 2]);
        // None dominates: no candidate, so no choice (the paper's gains stay).
        let b = [design(0.5, 1.2, 10.0, 0.9), design(0.6, 1.1, 10.0, 0.9)];
        assert!(candidates(LawKind::Paper, &b, &paper, 40.0).is_empty());
    }

    #[test]
    fn the_paper_gains_are_not_a_candidate() {
        let paper = LawParams::default();
        // 0: the search's seed, the paper's gains through the genes (K1 off by rounding);
        // 1: no cell better nor worse; 2: better somewhere, worse nowhere.
        let mut a = [
            design(0.9, 1.0, 10.0, 0.8),
            design(1.0, 1.0, 10.0, 0.8),
            design(0.95, 1.0, 10.0, 0.8),
        ];
        a[0].law = LawParams {
            k1_v_s2_m: paper.k1_v_s2_m * (1.0 + 1e-13),
            ..paper
        };
        assert!(holds(&a[0].obj) && holds(&a[1].obj));
        assert_eq!(candidates(LawKind::Paper, &a, &paper, 40.0), vec![2]);
    }

    #[test]
    fn the_air_budget_is_respected_by_the_choice() {
        // 0 is the best in SEAT and dominates, but uses 30 % more air than its budget on
        // one signal; 1 is within it.
        let a = [design(0.5, 0.8, 10.0, 1.3), design(0.7, 0.9, 10.0, 1.0)];
        for kind in [LawKind::Paper, LawKind::Extended] {
            let paper = LawParams::default();
            assert_eq!(candidates(kind, &a, &paper, 40.0), vec![1], "{kind:?}");
        }
        // Over the budget on the validation set only: it does not hold.
        let over = Objectives {
            air_ratio: 1.01,
            ..a[1].obj
        };
        assert!(holds(&a[1].obj) && !holds(&over));
    }
}
