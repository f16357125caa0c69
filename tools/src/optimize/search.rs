//! The search: NSGA-II of the `moors` crate (Deb et al. 2002: rank + crowding
//! survival, binary tournaments, SBX crossover, Gaussian mutation) over the genes of a
//! [`Space`], seeded; each generation's designs are evaluated in parallel (rayon, results
//! in order, so the run does not depend on the thread count). The end-stop excursion is
//! the constraint (≤ 0: no contact); a design is rejected at the first training run (or
//! the screen's prefix of one) that touches the shortened stroke
//! ([`Scenarios::evaluate_screened`]); every evaluated design is kept in an archive from
//! which the Pareto front is taken (feasible designs only).

use super::eval::{Evaluation, Scenarios, Stage};
use super::objectives::{N_OBJECTIVES, Objectives};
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

/// Uniform sampling in [0, 1] with the base design (the paper's gains) as the first
/// individual, so the search starts from the point it must beat.
struct SeededSampling {
    first: Vec<f64>,
}

impl SamplingOperator for SeededSampling {
    fn sample_individual(&self, num_vars: usize, rng: &mut impl RandomGenerator) -> Array1<f64> {
        (0..num_vars).map(|_| rng.gen_range_f64(0.0, 1.0)).collect()
    }

    fn operate(&self, n: usize, num_vars: usize, rng: &mut impl RandomGenerator) -> Array2<f64> {
        let mut out = Array2::zeros((n, num_vars));
        for i in 0..n {
            let row = if i == 0 {
                Array1::from(self.first.clone())
            } else {
                self.sample_individual(num_vars, rng)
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

/// The end-stop constraint (≤ 0: no contact) of designs already in the archive, with the
/// genes bounded to [0, 1] for the operators.
struct EndStop<'a> {
    archive: &'a Mutex<Archive>,
}

impl ConstraintsFn for EndStop<'_> {
    type Dim = ndarray::Ix1;
    fn call(&self, genes: &Array2<f64>) -> Array1<f64> {
        let a = self.archive.lock().expect("archive lock");
        a.objectives(genes, |d| vec![d.obj.endstop_mm.min(1e9)])
            .into_iter()
            .map(|v| v[0])
            .collect()
    }
    fn lower_bound(&self) -> Option<f64> {
        Some(0.0)
    }
    fn upper_bound(&self) -> Option<f64> {
        Some(1.0)
    }
}

/// The objectives of each row of `genes`; designs not yet in `archive` are evaluated
/// (in parallel, in row order) and added to it.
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
    let rows = a.objectives(genes, |d| d.obj.as_array().to_vec());
    let mut f = Array2::zeros((rows.len(), N_OBJECTIVES));
    for (i, r) in rows.into_iter().enumerate() {
        f.row_mut(i).assign(&Array1::from(r));
    }
    f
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
            .constraints_fn(EndStop { archive: &archive })
            .sampler(SeededSampling {
                first: space.genes_of_base(),
            })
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
        let genes = SeededSampling {
            first: space.genes_of_base(),
        }
        .operate(s.budget.max(1), space.n_vars(), &mut rng);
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
    let mut f = Array2::zeros((feasible.len(), N_OBJECTIVES));
    for (r, &i) in feasible.iter().enumerate() {
        f.row_mut(r)
            .assign(&Array1::from(archive[i].obj.as_array().to_vec()));
    }
    if feasible.is_empty() {
        return Vec::new();
    }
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
