//! The Powell–Hestenes–Rockafellar augmented Lagrangian in y and its minimisation by argmin's
//! L-BFGS with the Moré–Thuente line search.
//!
//! L_ρ(y; λ, ν) = F(y) + Σ_{c_i ≥ 0} [ (1/2ρ) max(0, λ_i − ρ c_i)² − λ_i²/(2ρ) ]
//!                     + Σ_j [ ν_j h_j(y) + (ρ/2) h_j(y)² ],
//! over the linear and nonlinear inequality rows c (see [`super::reduced`]). It is C¹ (piecewise
//! C² where the rows are), and its gradient at a minimiser equals the Lagrangian's gradient at
//! the updated multipliers λ⁺ = max(0, λ − ρc), ν⁺ = ν + ρh.

use std::cell::{Cell, RefCell};

use argmin::core::{CostFunction, Executor, Gradient, State};
use argmin::solver::linesearch::MoreThuenteLineSearch;
use argmin::solver::quasinewton::LBFGS;
use nalgebra::DVector;
use truss_opt::OptError;

use super::reduced::{Evaluator, Point, ReducedData};

/// L-BFGS history length (the reduced problems have k ≤ a few dozen variables).
const LBFGS_MEMORY: usize = 10;

/// Multiplier estimates of the reduced rows (λ ≥ 0 for inequalities, ν free for h).
#[derive(Debug, Clone, PartialEq)]
pub(super) struct AlMultipliers {
    /// Normalised linear rows (m_lin).
    pub lin: DVector<f64>,
    /// Nonlinear inequalities (m_g).
    pub g: DVector<f64>,
    /// Nonlinear equalities (m_h), sign of L = F + νᵀh.
    pub h: DVector<f64>,
}

impl AlMultipliers {
    /// All zero.
    pub fn zeros(data: &ReducedData) -> Self {
        Self {
            lin: DVector::zeros(data.m_lin()),
            g: DVector::zeros(data.m_g),
            h: DVector::zeros(data.m_h),
        }
    }

    /// L_ρ at `pt`, its gradient written to `grad`.
    pub fn merit(&self, pt: &Point, data: &ReducedData, rho: f64, grad: &mut DVector<f64>) -> f64 {
        grad.copy_from(&pt.grad_f);
        let mut value = pt.f;
        for i in 0..self.lin.len() {
            let lam = self.lin[i];
            let t = lam - rho * pt.c[i];
            if t > 0.0 {
                value += (t * t - lam * lam) / (2.0 * rho);
                // ∂c_i/∂y = −a_r,i.
                *grad += data.a_r.row(i).transpose() * t;
            } else {
                value -= lam * lam / (2.0 * rho);
            }
        }
        for i in 0..self.g.len() {
            let lam = self.g[i];
            let t = lam - rho * pt.g[i];
            if t > 0.0 {
                value += (t * t - lam * lam) / (2.0 * rho);
                *grad -= pt.jg.row(i).transpose() * t;
            } else {
                value -= lam * lam / (2.0 * rho);
            }
        }
        for j in 0..self.h.len() {
            let hj = pt.h[j];
            value += self.h[j] * hj + 0.5 * rho * hj * hj;
            *grad += pt.jh.row(j).transpose() * (self.h[j] + rho * hj);
        }
        value
    }

    /// ∇_y of the Lagrangian F − λ_linᵀc − λ_gᵀg + νᵀh at `pt`.
    pub fn lagrangian_gradient(&self, pt: &Point, data: &ReducedData) -> DVector<f64> {
        let mut grad = pt.grad_f.clone();
        if !self.lin.is_empty() {
            grad += data.a_r.tr_mul(&self.lin);
        }
        if !self.g.is_empty() {
            grad -= pt.jg.tr_mul(&self.g);
        }
        if !self.h.is_empty() {
            grad += pt.jh.tr_mul(&self.h);
        }
        grad
    }

    /// First-order update λ⁺ = max(0, λ − ρc), ν⁺ = ν + ρh. Returns the complementarity-aware
    /// violation V = max(|min(c_i, λ_i/ρ)|, |h_j|), zero exactly at a KKT pair, with the linear
    /// rows measured in the problem's units (the normalisation undone).
    pub fn update(&mut self, pt: &Point, data: &ReducedData, rho: f64) -> f64 {
        let mut v: f64 = 0.0;
        for ((lam, &c), &(_, factor)) in self.lin.iter_mut().zip(pt.c.iter()).zip(&data.lin_rows) {
            v = v.max(c.min(*lam / rho).abs() / factor);
            *lam = (*lam - rho * c).max(0.0);
        }
        for (lam, &g) in self.g.iter_mut().zip(pt.g.iter()) {
            v = v.max(g.min(*lam / rho).abs());
            *lam = (*lam - rho * g).max(0.0);
        }
        for (nu, &h) in self.h.iter_mut().zip(pt.h.iter()) {
            v = v.max(h.abs());
            *nu += rho * h;
        }
        v
    }
}

/// Why an inner solve stopped early.
#[derive(Debug, Clone, PartialEq)]
pub(super) enum EvalFailure {
    /// A callback returned NaN or infinity.
    NonFinite,
    /// A callback returned an error.
    Error(OptError),
}

/// A point with its merit value and gradient.
type Evaluated = (Vec<f64>, f64, Vec<f64>);

/// What the merit records while argmin runs (kept outside the problem value that argmin owns,
/// so that it survives an aborted run).
struct Record {
    point: RefCell<Point>,
    grad: RefCell<DVector<f64>>,
    cache: RefCell<Option<Evaluated>>,
    best: RefCell<Option<(f64, Vec<f64>)>>,
    failure: RefCell<Option<EvalFailure>>,
    evaluations: Cell<usize>,
}

/// The merit as an argmin problem, with a one-point cache (argmin asks for the cost and the
/// gradient at the same point separately) and a record of the best point evaluated.
struct Merit<'e, 'a> {
    eval: &'e Evaluator<'a>,
    lam: &'e AlMultipliers,
    rho: f64,
    rec: &'e Record,
}

impl Merit<'_, '_> {
    fn value_and_gradient(&self, y: &[f64]) -> Result<(f64, Vec<f64>), argmin::core::Error> {
        let rec = self.rec;
        if let Some((cy, v, g)) = rec.cache.borrow().as_ref() {
            if cy.as_slice() == y {
                return Ok((*v, g.clone()));
            }
        }
        if !y.iter().all(|v| v.is_finite()) {
            // L-BFGS breaks down (0/0 in its scaling) when a line search returns without
            // moving; that ends this inner solve, it says nothing about the callbacks.
            return Err(argmin::core::Error::msg(
                "L-BFGS produced a non-finite iterate",
            ));
        }
        let yv = DVector::from_column_slice(y);
        let mut pt = rec.point.borrow_mut();
        rec.evaluations.set(rec.evaluations.get() + 1);
        let fail = |f: EvalFailure| {
            *rec.failure.borrow_mut() = Some(f);
            Err(argmin::core::Error::msg("callback failed"))
        };
        match self.eval.evaluate(&yv, &mut pt) {
            Ok(true) => {}
            Ok(false) => return fail(EvalFailure::NonFinite),
            Err(e) => return fail(EvalFailure::Error(e)),
        }
        let mut grad = rec.grad.borrow_mut();
        let value = self.lam.merit(&pt, self.eval.data, self.rho, &mut grad);
        if !(value.is_finite() && grad.iter().all(|v| v.is_finite())) {
            return fail(EvalFailure::NonFinite);
        }
        let g = grad.as_slice().to_vec();
        let better = !matches!(&*rec.best.borrow(), Some((b, _)) if *b <= value);
        if better {
            *rec.best.borrow_mut() = Some((value, y.to_vec()));
        }
        *rec.cache.borrow_mut() = Some((y.to_vec(), value, g.clone()));
        Ok((value, g))
    }
}

impl CostFunction for Merit<'_, '_> {
    type Param = Vec<f64>;
    type Output = f64;
    fn cost(&self, y: &Vec<f64>) -> Result<f64, argmin::core::Error> {
        Ok(self.value_and_gradient(y)?.0)
    }
}

impl Gradient for Merit<'_, '_> {
    type Param = Vec<f64>;
    type Gradient = Vec<f64>;
    fn gradient(&self, y: &Vec<f64>) -> Result<Vec<f64>, argmin::core::Error> {
        Ok(self.value_and_gradient(y)?.1)
    }
}

/// Result of one inner minimisation.
#[derive(Debug, Clone)]
pub(super) struct InnerOutcome {
    /// Best point found (the start if nothing better).
    pub y: DVector<f64>,
    /// L-BFGS iterations.
    pub iterations: usize,
    /// Merit evaluations (cost and gradient together).
    pub evaluations: usize,
    /// Set when a callback failed; `y` is then the best point before the failure. An argmin
    /// breakdown (non-finite iterate) is not a failure: it ends the inner solve at `y`.
    pub failure: Option<EvalFailure>,
}

/// Minimise L_ρ(·; λ) from y0 with L-BFGS until ‖∇L_ρ‖₂ < `tol_grad` or `max_iters`.
pub(super) fn minimise(
    eval: &Evaluator<'_>,
    lam: &AlMultipliers,
    rho: f64,
    y0: &DVector<f64>,
    tol_grad: f64,
    max_iters: usize,
) -> InnerOutcome {
    let rec = Record {
        point: RefCell::new(Point::new(eval.data)),
        grad: RefCell::new(DVector::zeros(eval.data.k)),
        cache: RefCell::new(None),
        best: RefCell::new(None),
        failure: RefCell::new(None),
        evaluations: Cell::new(0),
    };
    let merit = Merit {
        eval,
        lam,
        rho,
        rec: &rec,
    };
    let solver = LBFGS::new(MoreThuenteLineSearch::new(), LBFGS_MEMORY)
        .with_tolerance_grad(tol_grad)
        .and_then(|s| s.with_tolerance_cost(0.0));
    let run = solver.and_then(|solver| {
        Executor::new(merit, solver)
            .configure(|state| {
                state
                    .param(y0.as_slice().to_vec())
                    .max_iters(max_iters as u64)
            })
            .ctrlc(false)
            .timer(false)
            .run()
    });
    let iterations = match &run {
        Ok(res) => res.state().get_iter() as usize,
        Err(_) => 0,
    };
    let y = rec
        .best
        .borrow()
        .as_ref()
        .map_or_else(|| y0.clone(), |(_, b)| DVector::from_column_slice(b));
    let failure = rec.failure.borrow().clone();
    InnerOutcome {
        y,
        iterations,
        evaluations: rec.evaluations.get(),
        failure,
    }
}
