//! A small Nelder–Mead simplex minimiser (the search of `seat calibrate`).

/// Result of [`nelder_mead`].
#[derive(Debug, Clone)]
pub struct NmResult {
    /// Best point.
    pub x: Vec<f64>,
    /// Cost there.
    pub f: f64,
    /// Evaluations used.
    pub evals: usize,
    /// Iterations.
    pub iterations: usize,
    /// Whether the tolerance was met (else the budget ran out).
    pub converged: bool,
}

/// The cost function with a count of its evaluations.
struct Counted<F> {
    f: F,
    evals: usize,
    max_evals: usize,
}

impl<F: FnMut(&[f64]) -> f64> Counted<F> {
    fn eval(&mut self, x: &[f64]) -> f64 {
        self.evals += 1;
        (self.f)(x)
    }

    fn spent(&self) -> bool {
        self.evals >= self.max_evals
    }
}

/// A simplex: vertices with their costs, sorted best first after every step.
type Simplex = Vec<(Vec<f64>, f64)>;

fn sort(s: &mut Simplex) {
    s.sort_by(|a, b| a.1.total_cmp(&b.1));
}

/// `a + t·(b − a)`.
fn lin(a: &[f64], b: &[f64], t: f64) -> Vec<f64> {
    a.iter().zip(b).map(|(a, b)| a + t * (b - a)).collect()
}

/// `x0` and one vertex per coordinate `i` at `x0 + step[i]·e_i` (fewer if the budget
/// runs out).
fn initial_simplex<F: FnMut(&[f64]) -> f64>(
    f: &mut Counted<F>,
    x0: &[f64],
    step: &[f64],
) -> Simplex {
    let n = x0.len();
    let mut simplex: Simplex = Vec::with_capacity(n + 1);
    let f0 = f.eval(x0);
    simplex.push((x0.to_vec(), f0));
    for i in 0..n {
        if f.spent() {
            break;
        }
        let mut x = x0.to_vec();
        x[i] += step[i];
        let fx = f.eval(&x);
        simplex.push((x, fx));
    }
    sort(&mut simplex);
    simplex
}

/// The spread of the cost is within `f_tol` and every vertex within `x_tol` of the best
/// in every coordinate.
fn is_converged(simplex: &Simplex, f_tol: f64, x_tol: f64) -> bool {
    let n = simplex.len() - 1;
    let best = simplex[0].1;
    let worst = simplex[n].1;
    let spread_x = simplex[1..]
        .iter()
        .flat_map(|(x, _)| x.iter().zip(&simplex[0].0).map(|(a, b)| (a - b).abs()))
        .fold(0.0, f64::max);
    worst - best <= f_tol && spread_x <= x_tol
}

/// One iteration on a sorted simplex: reflect the worst vertex through the centroid of
/// the others, then expand, accept, contract, or shrink towards the best.
fn iterate<F: FnMut(&[f64]) -> f64>(f: &mut Counted<F>, simplex: &mut Simplex) {
    let n = simplex.len() - 1;
    // Centroid of all but the worst.
    let mut c = vec![0.0; n];
    for (x, _) in &simplex[..n] {
        for (ci, xi) in c.iter_mut().zip(x) {
            *ci += xi / n as f64;
        }
    }
    let xw = simplex[n].0.clone();
    let xr = lin(&c, &xw, -1.0);
    let fr = f.eval(&xr);
    if fr < simplex[0].1 {
        let xe = lin(&c, &xw, -2.0);
        let fe = if !f.spent() {
            f.eval(&xe)
        } else {
            f64::INFINITY
        };
        simplex[n] = if fe < fr { (xe, fe) } else { (xr, fr) };
    } else if fr < simplex[n - 1].1 {
        simplex[n] = (xr, fr);
    } else {
        contract_or_shrink(f, simplex, &c, fr);
    }
}

/// Contraction (outside if the reflection, of cost `fr`, improved on the worst, else
/// inside); if that does not improve either, shrink every vertex halfway to the best.
fn contract_or_shrink<F: FnMut(&[f64]) -> f64>(
    f: &mut Counted<F>,
    simplex: &mut Simplex,
    c: &[f64],
    fr: f64,
) {
    let n = simplex.len() - 1;
    let xw = simplex[n].0.clone();
    let t = if fr < simplex[n].1 { -0.5 } else { 0.5 };
    let xc = lin(c, &xw, t);
    let fc = f.eval(&xc);
    if fc < fr.min(simplex[n].1) {
        simplex[n] = (xc, fc);
    } else {
        let x_best = simplex[0].0.clone();
        for v in simplex.iter_mut().skip(1) {
            if f.spent() {
                break;
            }
            let x = lin(&x_best, &v.0, 0.5);
            let fx = f.eval(&x);
            *v = (x, fx);
        }
    }
}

/// Nelder–Mead simplex minimisation (Lagarias et al. 1998 coefficients: reflection 1,
/// expansion 2, contraction ½, shrink ½) from `x0` with initial steps `step` per
/// coordinate. Stops after `max_evals` evaluations, or when both the spread of the cost
/// over the simplex is below `f_tol` and every vertex is within `x_tol` of the best in
/// every coordinate.
pub fn nelder_mead(
    f: impl FnMut(&[f64]) -> f64,
    x0: &[f64],
    step: &[f64],
    max_evals: usize,
    f_tol: f64,
    x_tol: f64,
) -> NmResult {
    let n = x0.len();
    let mut f = Counted {
        f,
        evals: 0,
        max_evals,
    };
    let mut simplex = initial_simplex(&mut f, x0, step);
    let mut iterations = 0;
    let mut converged = false;
    while simplex.len() == n + 1 && !f.spent() {
        if is_converged(&simplex, f_tol, x_tol) {
            converged = true;
            break;
        }
        iterations += 1;
        iterate(&mut f, &mut simplex);
        sort(&mut simplex);
    }
    sort(&mut simplex);
    NmResult {
        x: simplex[0].0.clone(),
        f: simplex[0].1,
        evals: f.evals,
        iterations,
        converged,
    }
}
