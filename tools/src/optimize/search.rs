//! The search: NSGA-II of the `moors` crate (Deb et al. 2002: rank + crowding
//! survival, binary tournaments, SBX crossover, Gaussian mutation) over the genes of a
//! [`Space`], seeded; each generation's designs are evaluated in parallel (rayon, results
//! in order, so the run does not depend on the thread count). A design is rejected at the
//! first training run (or the screen's prefix of one) that touches the shortened stroke
//! ([`Scenarios::evaluate_screened`]).
//!
//! Constraints (issue 26): the choice's requirements on the training set, one column each
//! ([`Objectives::constraints`], ≤ 0 satisfied): no end-stop contact, no (condition,
//! signal, mass) cell with SEAT worse than the reference's, air within the budget of
//! every signal. They are handled by constraint-domination (feasible before infeasible,
//! less violation first): in the mating tournament by `moors` itself (it sums the
//! positive parts of the columns), in the survival through the objectives the optimiser
//! sees ([`Objectives::for_search`]), since `moors` 0.2.11 sorts survivors on the
//! objectives alone. Every evaluated design is kept in an archive (`keep_infeasible`),
//! from which the Pareto front is taken (end-stop-feasible designs, by their true
//! objectives) and the choice's candidates (every design within all three constraints).

use super::eval::{Evaluation, Scenarios, Stage};
use super::objectives::{N_CONSTRAINTS, N_OBJECTIVES, Objectives};
use super::space::Space;
use indicatif::ProgressBar;
use moors::ConstraintsFn;
use moors::algorithms::Nsga2Builder;
use moors::duplicates::CloseDuplicatesCleaner;
use moors::operators::{GaussianMutation, SamplingOperator, SimulatedBinaryCrossover};
use moors::random::RandomGenerator;
use ndarray::{Array1, Array2};
use rayon::prelude::*;
use std::collections::HashMap;
use std::sync::Mutex;

/// One evaluated design.
#[derive(Debug, Clone)]
pub struct Design {
    /// Genes in [0, 1].
    pub genes: Vec<f64>,
    /// Its law.
    pub law: seat_controller::LawParams,
    /// Its results on the training scenarios (none when rejected early).
    pub eval: Option<Evaluation>,
    /// Its objectives.
    pub obj: Objectives,
    /// Where its evaluation stopped.
    pub stage: Stage,
    /// Ticks simulated for it.
    pub sim_ticks: u64,
}

/// What a search evaluates designs with.
#[derive(Debug, Clone, Copy)]
pub struct Context<'a> {
    /// The space.
    pub space: &'a Space,
    /// The training scenarios.
    pub train: &'a Scenarios,
    /// The reference's results on them.
    pub reference: &'a Evaluation,
    /// Air budget per signal, Nl/min.
    pub air_budget_nl_min: &'a [f64],
    /// Ticks of the early-rejection screen (0: none).
    pub screen_ticks: usize,
    /// Genes of designs the initial population starts from after the base design (issue
    /// 26: the extended search starts from the paper-law search's candidates).
    pub starts: &'a [Vec<f64>],
}

impl Context<'_> {
    /// Evaluates the design of `genes`.
    pub fn design(&self, genes: Vec<f64>) -> Design {
        let law = self.space.law(&genes);
        let sc = self.train.evaluate_screened(&law, self.screen_ticks);
        let obj = match &sc.eval {
            Some(e) => Objectives::of(e, self.reference, self.air_budget_nl_min),
            None => Objectives::rejected(sc.excursion_mm),
        };
        Design {
            genes,
            law,
            eval: sc.eval,
            obj,
            stage: sc.stage,
            sim_ticks: sc.sim_ticks,
        }
    }
}

impl Design {
    /// No end-stop contact and no fault.
    pub fn feasible(&self) -> bool {
        self.obj.endstop_mm == 0.0
    }

    /// Within every constraint of the search (issue 26): no end-stop contact, no training
    /// cell worse than the reference, air within the budget.
    pub fn within_constraints(&self) -> bool {
        self.obj.violation() == 0.0
    }
}

/// Settings of one search.
#[derive(Debug, Clone, Copy)]
pub struct SearchSettings {
    /// Evaluations at most (initial population included).
    pub budget: usize,
    /// Population size.
    pub population: usize,
    /// Seed of the optimiser's generator.
    pub seed: u64,
}

impl SearchSettings {
    /// Offspring per generation (half the population, at least 2).
    pub fn offspring(&self) -> usize {
        (self.population / 2).max(2)
    }

    /// Generations after the initial population within the budget.
    pub fn generations(&self) -> usize {
        self.budget.saturating_sub(self.population) / self.offspring()
    }
}

/// Uniform sampling in [0, 1] after the designs of `first` (the base design, the paper's
/// gains, then [`Context::starts`]), so the search starts from the point it must beat and
/// from designs already known to be within the constraints.
struct SeededSampling {
    first: Vec<Vec<f64>>,
}

impl SeededSampling {
    fn of(ctx: &Context<'_>) -> SeededSampling {
        let mut first = vec![ctx.space.genes_of_base()];
        first.extend(ctx.starts.iter().cloned());
        SeededSampling { first }
    }
}

impl SamplingOperator for SeededSampling {
    fn sample_individual(&self, num_vars: usize, rng: &mut impl RandomGenerator) -> Array1<f64> {
        (0..num_vars).map(|_| rng.gen_range_f64(0.0, 1.0)).collect()
    }

    fn operate(&self, n: usize, num_vars: usize, rng: &mut impl RandomGenerator) -> Array2<f64> {
        let mut out = Array2::zeros((n, num_vars));
        for i in 0..n {
            let row = match self.first.get(i) {
                Some(g) => Array1::from(g.clone()),
                None => self.sample_individual(num_vars, rng),
            };
            out.row_mut(i).assign(&row);
        }
        out
    }
}

/// The evaluated designs, each once: NSGA-II of `moors` hands the surviving parents back
/// with every generation's offspring, so a design already evaluated is looked up by its
/// genes, not run again (the budget counts distinct designs).
struct Archive {
    designs: Vec<Design>,
    index: HashMap<Vec<u64>, usize>,
}

fn key(genes: &[f64]) -> Vec<u64> {
    genes.iter().map(|g| g.to_bits()).collect()
}

impl Archive {
    fn objectives(&self, genes: &Array2<f64>, f: impl Fn(&Design) -> Vec<f64>) -> Vec<Vec<f64>> {
        genes
            .rows()
            .into_iter()
            .map(|r| f(&self.designs[self.index[&key(&r.to_vec())]]))
            .collect()
    }
}

/// The constraints of designs already in the archive, one column each
/// ([`Objectives::constraints`]: end stop, dominance, air; ≤ 0 satisfied), with the genes
/// bounded to [0, 1] for the operators (issue 26).
pub(crate) struct Constraints<'a> {
    archive: &'a Mutex<Archive>,
}

impl ConstraintsFn for Constraints<'_> {
    type Dim = ndarray::Ix2;
    fn call(&self, genes: &Array2<f64>) -> Array2<f64> {
        let a = self.archive.lock().expect("archive lock");
        rows_of(
            &a.objectives(genes, |d| d.obj.constraints().to_vec()),
            N_CONSTRAINTS,
        )
    }
    fn lower_bound(&self) -> Option<f64> {
        Some(0.0)
    }
    fn upper_bound(&self) -> Option<f64> {
        Some(1.0)
    }
}

/// `rows` as an `rows.len()` × `n` array.
fn rows_of(rows: &[Vec<f64>], n: usize) -> Array2<f64> {
    let mut f = Array2::zeros((rows.len(), n));
    for (i, r) in rows.iter().enumerate() {
        f.row_mut(i).assign(&Array1::from(r.clone()));
    }
    f
}

/// The objectives the optimiser sees ([`Objectives::for_search`]) of each row of
/// `genes`; designs not yet in `archive` are evaluated (in parallel, in row order) and
/// added to it.
fn fitness_of(
    genes: &Array2<f64>,
    archive: &Mutex<Archive>,
    ctx: &Context<'_>,
    pb: &ProgressBar,
) -> Array2<f64> {
    let mut fresh: Vec<Vec<f64>> = Vec::new();
    {
        let a = archive.lock().expect("archive lock");
        for r in genes.rows() {
            let g = r.to_vec();
            if !a.index.contains_key(&key(&g)) && !fresh.contains(&g) {
                fresh.push(g);
            }
        }
    }
    let designs: Vec<Design> = fresh
        .into_par_iter()
        .map(|g| {
            let d = ctx.design(g);
            pb.inc(1);
            d
        })
        .collect();
    let mut a = archive.lock().expect("archive lock");
    for d in designs {
        let i = a.designs.len();
        a.index.insert(key(&d.genes), i);
        a.designs.push(d);
    }
    rows_of(
        &a.objectives(genes, |d| d.obj.for_search().to_vec()),
        N_OBJECTIVES,
    )
}

/// Runs NSGA-II over `ctx.space` on `ctx.train` against `ctx.reference`; returns every
/// evaluated design in evaluation order.
pub fn search(
    ctx: &Context<'_>,
    s: &SearchSettings,
    pb: &ProgressBar,
) -> anyhow::Result<Vec<Design>> {
    let space = ctx.space;
    let archive = Mutex::new(Archive {
        designs: Vec::new(),
        index: HashMap::new(),
    });
    let fitness = |genes: &Array2<f64>| fitness_of(genes, &archive, ctx, pb);
    let generations = s.generations();
    if generations > 0 {
        let mut algo = Nsga2Builder::default()
            .fitness_fn(fitness)
            .constraints_fn(Constraints { archive: &archive })
            .sampler(SeededSampling::of(ctx))
            .crossover(SimulatedBinaryCrossover::new(15.0))
            .mutation(GaussianMutation::new(0.2, 0.1))
            .duplicates_cleaner(CloseDuplicatesCleaner::new(1e-6))
            .num_vars(space.n_vars())
            .population_size(s.population)
            .num_offsprings(s.offspring())
            .num_iterations(generations)
            .mutation_rate(0.2)
            .crossover_rate(0.9)
            .keep_infeasible(true)
            .seed(s.seed)
            .build()
            .map_err(|e| anyhow::anyhow!("optimiser settings: {e}"))?;
        algo.run().map_err(|e| anyhow::anyhow!("optimiser: {e}"))?;
    } else {
        // Budget for the initial population only: evaluate it as the optimiser would.
        let mut rng = moors::random::MOORandomGenerator::new_from_seed(Some(s.seed));
        let genes = SeededSampling::of(ctx).operate(s.budget.max(1), space.n_vars(), &mut rng);
        fitness(&genes);
    }
    Ok(archive.into_inner().expect("archive lock").designs)
}

/// Indices of the non-dominated feasible designs of `archive` (by the optimiser's
/// objectives), in archive order, duplicates of the same objectives dropped.
pub fn pareto_front(archive: &[Design]) -> Vec<usize> {
    let feasible: Vec<usize> = (0..archive.len())
        .filter(|&i| archive[i].feasible())
        .collect();
    if feasible.is_empty() {
        return Vec::new();
    }
    let rows: Vec<Vec<f64>> = feasible
        .iter()
        .map(|&i| archive[i].obj.as_array().to_vec())
        .collect();
    let f = rows_of(&rows, N_OBJECTIVES);
    let fronts = moors::non_dominated_sorting::fast_non_dominated_sorting(&f, 1);
    let mut front: Vec<usize> = fronts
        .first()
        .map(|fr| fr.iter().map(|&r| feasible[r]).collect())
        .unwrap_or_default();
    front.sort_unstable();
    let mut seen: Vec<[f64; N_OBJECTIVES]> = Vec::new();
    front.retain(|&i| {
        let a = archive[i].obj.as_array();
        let dup = seen.contains(&a);
        seen.push(a);
        !dup
    });
    front
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::optimize::objectives::VIOLATION_CAP;
    use moors::{Nsga2RankCrowdingSurvival, SurvivalOperator};

    fn design(gene: f64, worst: f64, dominance: f64, air_ratio: f64) -> Design {
        Design {
            genes: vec![gene],
            law: seat_controller::LawParams::default(),
            eval: None,
            obj: Objectives {
                worst_seat_ratio: worst,
                mean_seat_ratio: worst,
                dominance,
                travel_mm: 60.0 * worst,
                air_nl_min: 50.0 * air_ratio,
                delta_seat_pct: 40.0 * worst,
                endstop_mm: 0.0,
                air_ratio,
            },
            stage: Stage::Passed,
            sim_ticks: 0,
        }
    }

    /// Issue 26: a design with a cell worse than the reference's, or over the air budget,
    /// is constraint-infeasible to the search however good its objectives: `moors` counts
    /// its violation, and its survival keeps every feasible design first, then the less
    /// violating.
    #[test]
    fn a_design_worse_in_a_cell_or_over_the_air_budget_is_infeasible_to_the_search() {
        let mut rejected = design(0.4, 0.0, 0.0, 0.0);
        rejected.obj = Objectives::rejected(2.0);
        let designs = vec![
            design(0.0, 0.6, 1.05, 0.9),  // best, one cell 5 % worse
            design(0.1, 0.7, 0.95, 1.10), // good, 10 % over the air budget
            design(0.2, 0.98, 0.99, 0.9), // feasible
            design(0.3, 1.0, 1.0, 0.8),   // feasible: the reference's figures
            rejected,                     // 2 mm beyond the shortened stroke
        ];
        let archive = Mutex::new(Archive {
            index: designs
                .iter()
                .enumerate()
                .map(|(i, d)| (key(&d.genes), i))
                .collect(),
            designs,
        });
        let genes = Array2::from_shape_vec((5, 1), vec![0.0, 0.1, 0.2, 0.3, 0.4]).unwrap();
        let c = Constraints { archive: &archive }.call(&genes);
        assert_eq!(c.dim(), (5, N_CONSTRAINTS));
        assert!((c[[0, 1]] - 0.05).abs() < 1e-12 && c[[0, 0]] == 0.0 && c[[0, 2]] < 0.0);
        assert!((c[[1, 2]] - 0.10).abs() < 1e-12 && c[[1, 1]] < 0.0);
        assert!(c[[4, 0]] == 0.2 && c[[4, 1]] == VIOLATION_CAP);
        let a = archive.lock().unwrap();
        let f = rows_of(&a.objectives(&genes, |d| d.obj.for_search().to_vec()), 6);
        let pop = moors::PopulationMOO::new(genes.clone(), f, c);
        let cv = pop.constraint_violation_totals.clone().unwrap();
        assert!(cv[0] > 0.0 && cv[1] > 0.0 && cv[4] > cv[1] && cv[1] > cv[0]);
        assert!(!pop.get(0).is_feasible() && !pop.get(1).is_feasible());
        assert!(pop.get(2).is_feasible() && pop.get(3).is_feasible());
        // moors' NSGA-II survival: the two feasible first, then the one violating least.
        let survivors = |n: usize| {
            let mut rng = moors::MOORandomGenerator::new_from_seed(Some(1));
            let s = Nsga2RankCrowdingSurvival::new().operate(pop.clone(), n, &mut rng);
            let mut g: Vec<f64> = s.genes.column(0).to_vec();
            g.sort_by(f64::total_cmp);
            g
        };
        assert_eq!(survivors(2), vec![0.2, 0.3]);
        assert_eq!(survivors(3), vec![0.0, 0.2, 0.3]);
        assert_eq!(survivors(4), vec![0.0, 0.1, 0.2, 0.3]);
    }
}
