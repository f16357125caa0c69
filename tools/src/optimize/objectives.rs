//! The objectives of a design against the reference (the paper's gains on the same
//! scenarios), the air budget, and the constraints of the search (issue 26): the choice's
//! requirements (no end-stop contact, no cell worse than the reference, air within the
//! budget) as constraints, so the search steers into the region the choice takes from.

use super::eval::{Evaluation, mean_of};
use serde::Serialize;

/// The objectives (all minimised) of a design against the reference (the paper's gains
/// on the same scenarios).
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Objectives {
    /// Mean over the rows (condition × signal) of worst-case SEAT over the masses / the
    /// reference's.
    pub worst_seat_ratio: f64,
    /// Mean over signals and masses of SEAT / the reference's.
    pub mean_seat_ratio: f64,
    /// Largest SEAT / reference SEAT over every (condition, signal, mass): ≤ 1 means no
    /// cell is worse than the reference's (dominance in SEAT).
    pub dominance: f64,
    /// Largest peak-to-peak travel, mm.
    pub travel_mm: f64,
    /// Mean air consumption, Nl/min.
    pub air_nl_min: f64,
    /// Mean over the rows of Δ SEAT (Table 4), %.
    pub delta_seat_pct: f64,
    /// End-stop excursion, mm (the hard constraint: must be 0).
    pub endstop_mm: f64,
    /// Largest air of any signal (mean over its conditions and masses) / that signal's
    /// budget (`--air-budget-nl-min`): ≤ 1 is within the budget; 0 with no budget.
    pub air_ratio: f64,
}

/// Number of objectives handed to the optimiser.
pub const N_OBJECTIVES: usize = 6;

/// Number of constraints handed to the optimiser: end stop, dominance, air.
pub const N_CONSTRAINTS: usize = 3;

/// End-stop excursion that counts as one unit of violation, mm: 1 mm beyond the shortened
/// stroke weighs as much as a cell 10 % worse than the reference or 10 % over the air
/// budget (the weights only order infeasible designs among themselves).
pub const ENDSTOP_SCALE_MM: f64 = 10.0;

/// Largest violation of one constraint (an unknown or infinite one: a design rejected at
/// the end stop has no dominance or air, so it counts as this on both and stays behind
/// every design evaluated in full).
pub const VIOLATION_CAP: f64 = 100.0;

/// What the optimiser sees of a constraint-infeasible design on every objective: this
/// plus its violation, above any feasible design's objective (issue 26; see
/// [`Objectives::for_search`]).
pub const INFEASIBLE_OBJECTIVE: f64 = 1e6;

impl Objectives {
    /// The objectives of `e` against `reference` (same scenarios), with the air budget
    /// per signal `air_budget_nl_min` (empty: none).
    pub fn of(e: &Evaluation, reference: &Evaluation, air_budget_nl_min: &[f64]) -> Objectives {
        let ns = e.rows();
        let ratio = |a: f64, b: f64| a / b;
        let worst = mean_of((0..ns).map(|s| ratio(e.worst_seat(s), reference.worst_seat(s))));
        let air_ratio = air_budget_nl_min
            .iter()
            .enumerate()
            .map(|(si, b)| e.signal_air_nl_min(si) / b)
            .fold(0.0, f64::max);
        let cell_ratios: Vec<f64> = (0..ns)
            .flat_map(|s| {
                (0..e.masses_kg.len())
                    .map(move |m| ratio(e.cells[s][m].seat, reference.cells[s][m].seat))
            })
            .collect();
        let bad = e.faulted();
        let or_inf = |v: f64| {
            if bad || !v.is_finite() {
                f64::INFINITY
            } else {
                v
            }
        };
        Objectives {
            worst_seat_ratio: or_inf(worst),
            mean_seat_ratio: or_inf(mean_of(cell_ratios.iter().copied())),
            dominance: or_inf(
                cell_ratios
                    .iter()
                    .copied()
                    .fold(f64::NEG_INFINITY, f64::max),
            ),
            travel_mm: or_inf(e.max_travel_mm()),
            air_nl_min: or_inf(e.mean_air_nl_min()),
            delta_seat_pct: or_inf(mean_of((0..ns).map(|s| e.delta_seat_pct(s)))),
            endstop_mm: if bad { f64::INFINITY } else { e.endstop_mm() },
            air_ratio: or_inf(air_ratio),
        }
    }

    /// A design rejected early by an excursion of `endstop_mm` (a lower bound of its
    /// training excursion): every objective infinite.
    pub fn rejected(endstop_mm: f64) -> Objectives {
        let inf = f64::INFINITY;
        Objectives {
            worst_seat_ratio: inf,
            mean_seat_ratio: inf,
            dominance: inf,
            travel_mm: inf,
            air_nl_min: inf,
            delta_seat_pct: inf,
            endstop_mm,
            air_ratio: inf,
        }
    }

    /// The constraints (≤ 0: satisfied), each normalised and capped at
    /// [`VIOLATION_CAP`]: the end-stop excursion / [`ENDSTOP_SCALE_MM`], the largest cell
    /// ratio − 1 (`dominance`), the air ratio − 1 (`air_ratio`). Issue 26: the choice's
    /// requirements, so the search is steered where the choice takes its candidates from.
    pub fn constraints(&self) -> [f64; N_CONSTRAINTS] {
        let c = |v: f64| {
            if v.is_finite() {
                v.min(VIOLATION_CAP)
            } else {
                VIOLATION_CAP
            }
        };
        [
            c(self.endstop_mm / ENDSTOP_SCALE_MM),
            c(self.dominance - 1.0),
            c(self.air_ratio - 1.0),
        ]
    }

    /// The total violation: the sum of the positive parts of [`Objectives::constraints`]
    /// (what `moors` sums for a multi-column constraint); 0 exactly when no end-stop
    /// contact, no cell worse than the reference and the air within the budget.
    pub fn violation(&self) -> f64 {
        self.constraints().iter().map(|v| v.max(0.0)).sum()
    }

    /// The objectives as the optimiser's survival sees them (issue 26). `moors` 0.2.11
    /// ranks survivors on the objectives alone (its constraint handling is in the mating
    /// tournament only), so a constraint-infeasible design is shown as
    /// [`INFEASIBLE_OBJECTIVE`] + its violation on every objective: every feasible design
    /// dominates it, and of two infeasible ones the less violating dominates, which is
    /// Deb's constraint-domination (feasible before infeasible, less violation first).
    pub fn for_search(&self) -> [f64; N_OBJECTIVES] {
        let v = self.violation();
        if v > 0.0 {
            [INFEASIBLE_OBJECTIVE + v; N_OBJECTIVES]
        } else {
            self.as_array().map(|x| x.min(INFEASIBLE_OBJECTIVE))
        }
    }

    /// As the optimiser sees them (large finite values for a faulted design).
    pub fn as_array(&self) -> [f64; N_OBJECTIVES] {
        [
            self.worst_seat_ratio,
            self.mean_seat_ratio,
            self.dominance,
            self.travel_mm,
            self.air_nl_min,
            self.delta_seat_pct,
        ]
        .map(|v| if v.is_finite() { v } else { 1e9 })
    }
}
