//! One backend on one problem, and the success rule.
//!
//! A **solve** is one call of the backend from the problem's start (zero for a step
//! problem, the standard start for an HS problem). Its point z is then measured by
//! truss-opt, never taken from the backend: for a step problem [`NlpSolver::solve`]'s
//! verification ([`solvers::truss_opt::Solution::verified`]: every piece's worst violation,
//! the barrier by a fresh SVD at x⁺), for an HS problem
//! [`solvers::truss_opt::NlpProblem::max_violation`] over every row.
//!
//! **Success at tolerance tol**: the measured violation is at most tol and the objective is
//! at most f* + tol · max(|f*|, floor), with f* the best known objective (a lower objective
//! only comes with a violation, which the first test bounds), and the backend's call took
//! at most the time limit. On a problem proven infeasible ([`Infeasibility`]) the rule is
//! instead that the backend reported `infeasible`. The backend's own status is recorded
//! beside it; a backend that claimed a success that fails the rule is counted as *claimed
//! but unverified*.
//!
//! **Time limit**: the backend sees the problem behind a [`Deadline`] (its nonlinear
//! callbacks fail once the limit has passed, which stops every backend soon after), and
//! [`OverLimit`] carries an over-limit solve to the larger trusses of the same family.

use std::time::{Duration, Instant};

use nalgebra::DMatrix;
use nalgebra::DVector;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use solvers::truss_opt::{NlpProblem, NlpSolver, OptError, Prediction, Problem, Solution, Status};
use truss_model::Truss;

use super::problem::{
    load_hs, step_pose, step_problem, BestKnown, Infeasibility, ProblemSpec, SuiteProblem,
    TrussCache,
};
use super::{Progress, SuiteError, ACCURACIES};
use solvers::truss_opt::hs::HsProblem;

/// Default size cap (triangles) of a suite run: 1001, the scale subset's largest trusses
/// (strip-1001). It was 100 while the large trusses' steps took seconds to minutes; with the
/// sparse paths of issue 14 and the least-squares prediction of over-braced trusses every
/// scale problem has a reference within the time limit.
pub const DEFAULT_SIZE_CAP: usize = 1001;

/// How each problem is run.
#[derive(Debug, Clone, PartialEq)]
pub struct RunOptions {
    /// Timed solves per backend and problem (after one untimed one); the recorded time is
    /// their median. Default 3.
    pub repeats: usize,
    /// A solve slower than this is a failure, charged this time. Default 1 s.
    pub time_limit: Duration,
    /// Problems on trusses with more triangles are skipped (reported, not run). Default
    /// [`DEFAULT_SIZE_CAP`]: the largest truss of the library, so every problem runs.
    pub size_cap: usize,
    /// Extra starts per backend for the best known objective. Default 3.
    pub multistart: usize,
    /// Seed of the multistart draws. Default 1.
    pub seed: u64,
}

impl Default for RunOptions {
    fn default() -> Self {
        Self {
            repeats: 3,
            time_limit: Duration::from_secs(1),
            size_cap: DEFAULT_SIZE_CAP,
            multistart: 3,
            seed: 1,
        }
    }
}

/// One solve, measured.
#[derive(Debug, Clone, PartialEq)]
pub struct Attempt {
    /// What the backend claimed.
    pub claimed: Status,
    /// After truss-opt's verification at the backend's own tolerance.
    pub status: Status,
    /// Objective at z (HS: with the collection's constant).
    pub objective: f64,
    /// Largest violation at z, measured by truss-opt.
    pub max_violation: f64,
    /// Iterations.
    pub iterations: usize,
    /// The backend call.
    pub time: Duration,
}

/// A problem built once ([`Built::instance`] borrows it to solve it many times).
pub enum Built<'a> {
    /// A step problem, assembled.
    Step(Box<Problem<'a>>),
    /// An HS problem.
    Hs(Box<HsProblem>),
}

impl<'a> Built<'a> {
    /// The problem to solve.
    pub fn instance(&self) -> Instance<'_, 'a> {
        match self {
            Built::Step(p) => Instance::Step(p),
            Built::Hs(h) => Instance::Hs(h),
        }
    }
}

/// A problem to solve, borrowed.
#[derive(Clone, Copy)]
pub enum Instance<'b, 'a> {
    /// A step problem, assembled.
    Step(&'b Problem<'a>),
    /// An HS problem.
    Hs(&'b HsProblem),
}

impl Instance<'_, '_> {
    /// Number of variables.
    pub fn num_vars(&self) -> usize {
        match self {
            Instance::Step(p) => p.num_vars(),
            Instance::Hs(h) => h.nlp.num_vars(),
        }
    }

    /// The default start: zero, or the HS standard start.
    pub fn start(&self) -> DVector<f64> {
        match self {
            Instance::Step(p) => DVector::zeros(p.num_vars()),
            Instance::Hs(h) => h.start.clone(),
        }
    }

    /// Solve once from `start` (None: the default start) and measure the point, the
    /// backend stopped at `limit` ([`Deadline`]; None: no limit).
    pub fn solve(
        &self,
        solver: &mut dyn NlpSolver,
        start: Option<&DVector<f64>>,
        limit: Option<Duration>,
    ) -> Result<Attempt, OptError> {
        let start = start.cloned().unwrap_or_else(|| self.start());
        let t0 = Instant::now();
        let nlp: &dyn NlpProblem = match self {
            Instance::Step(p) => *p as &dyn NlpProblem,
            Instance::Hs(h) => &h.nlp,
        };
        let limited = limit.map(|l| Deadline {
            inner: nlp,
            at: t0 + l,
        });
        let raw = match &limited {
            Some(d) => solver.solve_raw(d, &start),
            None => solver.solve_raw(nlp, &start),
        };
        let time = t0.elapsed();
        let raw = match raw {
            Ok(raw) => raw,
            // Stopped by the deadline: a failure over the limit, not a backend error.
            Err(OptError::Backend { .. }) | Err(OptError::NonFinite { .. })
                if limit.is_some_and(|l| time > l) =>
            {
                return Ok(Attempt {
                    claimed: Status::NumericalFailure,
                    status: Status::NumericalFailure,
                    objective: f64::INFINITY,
                    max_violation: f64::INFINITY,
                    iterations: 0,
                    time,
                });
            }
            Err(e) => return Err(e),
        };
        match self {
            Instance::Step(p) => {
                let (tol, kkt_tol) = (solver.settings().verify_tol, solver.settings().kkt_tol);
                let sol = Solution::verified_with(p, raw, time, solver.name(), tol, kkt_tol)?;
                Ok(Attempt {
                    claimed: sol.claimed_status,
                    status: sol.status,
                    objective: sol.objective,
                    max_violation: sol.max_violation,
                    iterations: sol.iterations,
                    time: sol.solve_time,
                })
            }
            Instance::Hs(h) => {
                let v = h.nlp.max_violation(&raw.z)?;
                let v = if v.is_nan() { f64::INFINITY } else { v };
                let status = if raw.status.is_solved() && v > solver.settings().verify_tol {
                    Status::ConstraintViolation
                } else {
                    raw.status
                };
                let f = h.nlp.total_objective(&raw.z)? + h.constant;
                Ok(Attempt {
                    claimed: raw.status,
                    status,
                    objective: if f.is_nan() { f64::INFINITY } else { f },
                    max_violation: v,
                    iterations: raw.iterations,
                    time,
                })
            }
        }
    }
}

/// A problem whose nonlinear callbacks fail once a deadline has passed, so that a backend
/// stops soon after the suite's time limit instead of running to its iteration cap (a solve
/// cannot be interrupted otherwise). Before the deadline it is the problem itself, so a
/// solve within the limit is exactly the unlimited one (one clock read per callback).
/// Backends treat a failing callback as a failed point: they give up with a failure status
/// or an error, which [`Instance::solve`] records as a failure over the limit.
pub struct Deadline<'p> {
    /// The problem.
    pub inner: &'p dyn NlpProblem,
    /// When its callbacks start failing.
    pub at: Instant,
}

impl Deadline<'_> {
    fn check(&self) -> Result<(), OptError> {
        if Instant::now() > self.at {
            Err(OptError::Backend {
                backend: "suite".into(),
                message: "time limit reached".into(),
            })
        } else {
            Ok(())
        }
    }
}

impl NlpProblem for Deadline<'_> {
    fn num_vars(&self) -> usize {
        self.inner.num_vars()
    }
    fn p(&self) -> &DMatrix<f64> {
        self.inner.p()
    }
    fn q(&self) -> &DVector<f64> {
        self.inner.q()
    }
    fn a_eq(&self) -> &DMatrix<f64> {
        self.inner.a_eq()
    }
    fn b_eq(&self) -> &DVector<f64> {
        self.inner.b_eq()
    }
    fn a_ineq(&self) -> &DMatrix<f64> {
        self.inner.a_ineq()
    }
    fn b_ineq(&self) -> &DVector<f64> {
        self.inner.b_ineq()
    }
    fn num_nonlinear(&self) -> usize {
        self.inner.num_nonlinear()
    }
    fn nonlinear(
        &self,
        z: &DVector<f64>,
        g: &mut DVector<f64>,
        jac: &mut DMatrix<f64>,
    ) -> Result<(), OptError> {
        self.check()?;
        self.inner.nonlinear(z, g, jac)
    }
    fn nonlinear_lower_bound(&self, z: &DVector<f64>) -> Result<Option<f64>, OptError> {
        self.check()?;
        self.inner.nonlinear_lower_bound(z)
    }
    fn num_nonlinear_eq(&self) -> usize {
        self.inner.num_nonlinear_eq()
    }
    fn nonlinear_eq(
        &self,
        z: &DVector<f64>,
        h: &mut DVector<f64>,
        jac: &mut DMatrix<f64>,
    ) -> Result<(), OptError> {
        self.check()?;
        self.inner.nonlinear_eq(z, h, jac)
    }
    fn has_nonlinear_objective(&self) -> bool {
        self.inner.has_nonlinear_objective()
    }
    fn nonlinear_objective(
        &self,
        z: &DVector<f64>,
        grad: &mut DVector<f64>,
    ) -> Result<f64, OptError> {
        self.check()?;
        self.inner.nonlinear_objective(z, grad)
    }
}

/// Build a problem (the truss from `trusses`).
pub fn build<'a>(problem: &SuiteProblem, trusses: &'a TrussCache) -> Result<Built<'a>, SuiteError> {
    match &problem.spec {
        ProblemSpec::Hs(h) => Ok(Built::Hs(Box::new(load_hs(h)?))),
        ProblemSpec::Step(s) => {
            let truss = trusses
                .built(&s.truss)
                .ok_or_else(|| SuiteError::BadProblem {
                    id: problem.id.clone(),
                    reason: format!("truss {} not loaded", s.truss),
                })?;
            let p = checked_step_problem(problem, truss)?;
            Ok(Built::Step(Box::new(p)))
        }
    }
}

/// The step problem of `problem` on `truss`, its pieces checked against the file's.
pub fn checked_step_problem<'a>(
    problem: &SuiteProblem,
    truss: &'a Truss,
) -> Result<Problem<'a>, SuiteError> {
    match &problem.spec {
        ProblemSpec::Hs(_) => Err(SuiteError::BadProblem {
            id: problem.id.clone(),
            reason: "not a step problem".into(),
        }),
        ProblemSpec::Step(s) => {
            let p = step_problem(truss, s)?;
            let names: Vec<&str> = p.pieces().iter().map(|x| x.name()).collect();
            if names != s.pieces.iter().map(String::as_str).collect::<Vec<_>>() {
                return Err(SuiteError::BadProblem {
                    id: problem.id.clone(),
                    reason: format!(
                        "the settings give pieces {names:?}, the file says {:?}",
                        s.pieces
                    ),
                });
            }
            Ok(p)
        }
    }
}

/// Whether a measured point meets tolerance `tol` against the best known objective.
pub fn meets(objective: f64, max_violation: f64, best: &BestKnown, floor: f64, tol: f64) -> bool {
    let scale = best.objective.abs().max(floor);
    max_violation <= tol && objective <= best.objective + tol * scale
}

/// The success rule of one solve at each accuracy of [`ACCURACIES`], the time limit aside:
/// on a problem with a best known objective, [`meets`]; on a problem proven infeasible,
/// the backend reported `infeasible` (a point it calls solved cannot pass there: the
/// certificate bounds every point's violation above the loosest tolerance); all false
/// otherwise.
pub fn verdict(
    problem: &SuiteProblem,
    claimed: Status,
    objective: f64,
    max_violation: f64,
) -> Vec<bool> {
    ACCURACIES
        .iter()
        .map(
            |&(_, tol)| match (&problem.best_known, &problem.infeasible) {
                (Some(best), _) => {
                    meets(objective, max_violation, best, problem.objective_floor, tol)
                }
                (None, Some(_)) => claimed == Status::Infeasible,
                (None, None) => false,
            },
        )
        .collect()
}

/// One backend on one problem.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Record {
    /// Problem id.
    pub problem: String,
    /// Its subset.
    pub subset: String,
    /// Backend name.
    pub solver: String,
    /// "ran", "unsupported" (the backend cannot express the problem), "error" (the backend
    /// refused it otherwise: counted as a failure), "skipped" (above the size cap) or
    /// "no-reference" (no best known objective: not counted).
    pub outcome: String,
    /// Why, for an outcome other than "ran".
    pub reason: Option<String>,
    /// The backend's own status.
    pub claimed_status: Option<String>,
    /// The status after truss-opt's verification at the backend's tolerance.
    pub status: Option<String>,
    /// Objective of the first timed solve.
    pub objective: Option<f64>,
    /// Best known objective used.
    pub best_known: Option<f64>,
    /// Its largest violation, measured by truss-opt.
    pub max_violation: Option<f64>,
    /// Iterations.
    pub iterations: Option<usize>,
    /// Median time of the timed backend calls (µs).
    pub time_us: Option<f64>,
    /// Slower than the time limit (a failure at every accuracy).
    pub over_time_limit: bool,
    /// Success at each accuracy of [`ACCURACIES`], in order.
    pub success: Vec<bool>,
    /// Claimed solved, and failed the rule, at each accuracy.
    pub claimed_unverified: Vec<bool>,
}

impl Record {
    fn empty(problem: &SuiteProblem, solver: &str, outcome: &str, reason: String) -> Self {
        Self {
            problem: problem.id.clone(),
            subset: problem.subset.clone(),
            solver: solver.to_string(),
            outcome: outcome.to_string(),
            reason: Some(reason),
            claimed_status: None,
            status: None,
            objective: None,
            best_known: problem.best_known.as_ref().map(|b| b.objective),
            max_violation: None,
            iterations: None,
            time_us: None,
            over_time_limit: false,
            success: vec![false; ACCURACIES.len()],
            claimed_unverified: vec![false; ACCURACIES.len()],
        }
    }

    /// Whether the problem counts for this backend (ran or errored: not unsupported,
    /// skipped or without reference).
    pub fn counted(&self) -> bool {
        self.outcome == "ran" || self.outcome == "error"
    }
}

/// Run `solver` on `instance` of `problem`: one untimed solve, `repeats` timed ones.
pub fn run_problem(
    problem: &SuiteProblem,
    instance: Instance<'_, '_>,
    solver: &mut dyn NlpSolver,
    options: &RunOptions,
) -> Record {
    let name = solver.name().to_string();
    if problem.best_known.is_none() && problem.infeasible.is_none() {
        return Record::empty(
            problem,
            &name,
            "no-reference",
            "no backend found a verified solution".into(),
        );
    }
    let mut attempts = Vec::with_capacity(options.repeats + 1);
    for _ in 0..=options.repeats.max(1) {
        match instance.solve(solver, None, Some(options.time_limit)) {
            Ok(a) => attempts.push(a),
            Err(OptError::Unsupported { reason, .. }) => {
                return Record::empty(problem, &name, "unsupported", reason)
            }
            Err(e) => return Record::empty(problem, &name, "error", e.to_string()),
        }
        // A solve over the limit is not repeated.
        if attempts.last().is_some_and(|a| a.time > options.time_limit) {
            break;
        }
    }
    let timed = if attempts.len() > 1 {
        &attempts[1..]
    } else {
        &attempts[..]
    };
    let mut times: Vec<f64> = timed.iter().map(|a| a.time.as_secs_f64() * 1e6).collect();
    times.sort_by(f64::total_cmp);
    let time_us = crate::bench::median_sorted(&times);
    let first = &timed[0];
    let over = time_us > options.time_limit.as_secs_f64() * 1e6;
    let success: Vec<bool> = verdict(problem, first.claimed, first.objective, first.max_violation)
        .into_iter()
        .map(|ok| ok && !over)
        .collect();
    let claimed = first.claimed.is_solved();
    Record {
        problem: problem.id.clone(),
        subset: problem.subset.clone(),
        solver: name,
        outcome: "ran".into(),
        reason: over.then(|| "over the time limit".to_string()),
        claimed_status: Some(first.claimed.to_string()),
        status: Some(first.status.to_string()),
        objective: Some(first.objective),
        best_known: problem.best_known.as_ref().map(|b| b.objective),
        max_violation: Some(first.max_violation),
        iterations: Some(first.iterations),
        time_us: Some(time_us),
        over_time_limit: over,
        claimed_unverified: success.iter().map(|s| claimed && !s).collect(),
        success,
    }
}

/// Largest violation of a best known candidate, by preference: 1e-9, else 1e-6.
const BEST_TIERS: [f64; 2] = [1e-9, 1e-6];

/// Starts drawn for the multistart: step problems z ~ N(0, (0.05 m/s)²) per variable (the
/// scale of the commanded speeds), HS problems the standard start plus a uniform draw of
/// half its magnitude (at least ±0.5) per coordinate.
fn starts(instance: Instance<'_, '_>, count: usize, seed: u64) -> Vec<DVector<f64>> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let base = instance.start();
    let hs = matches!(instance, Instance::Hs(_));
    (0..count)
        .map(|_| {
            base.map(|b| {
                let u: f64 = rng.gen_range(-1.0..1.0);
                if hs {
                    b + u * 0.5 * (1.0 + b.abs())
                } else {
                    0.05 * u
                }
            })
        })
        .collect()
}

/// A step problem's truss family and size: the truss name without a trailing "-N"
/// ("strip-51" → "strip") and its triangles; None for an HS problem. A name without a
/// number is a family of one size.
pub fn family(problem: &SuiteProblem) -> Option<(&str, usize)> {
    let ProblemSpec::Step(s) = &problem.spec else {
        return None;
    };
    let name = s.truss.as_str();
    let stem = match name.rsplit_once('-') {
        Some((stem, n)) if !n.is_empty() && n.bytes().all(|b| b.is_ascii_digit()) => stem,
        _ => name,
    };
    Some((stem, s.triangles))
}

/// The time limit carried across sizes: once a backend's solve takes longer than the
/// limit on a truss of a family, the larger trusses of that family in the same subset are
/// not run for it and are charged as failures at the time limit (a solve cannot be
/// interrupted, and the step time grows with the truss, docs/benchmarks.md). Subsets are
/// kept apart: a near-boundary pose is harder than the nominal step of a larger truss.
#[derive(Debug, Default, Clone)]
pub struct OverLimit {
    /// (backend, subset, family, triangles, problem id) of the first solve over the limit.
    seen: Vec<(String, String, String, usize, String)>,
}

impl OverLimit {
    /// Note that `solver` went over the limit on `problem`.
    pub fn note(&mut self, solver: &str, problem: &SuiteProblem) {
        if let Some((fam, size)) = family(problem) {
            if self.skip(solver, problem).is_none() {
                self.seen.push((
                    solver.into(),
                    problem.subset.clone(),
                    fam.into(),
                    size,
                    problem.id.clone(),
                ));
            }
        }
    }

    /// Why `solver` is not run on `problem` (a smaller truss of its family in its subset
    /// went over the limit), or None.
    pub fn skip(&self, solver: &str, problem: &SuiteProblem) -> Option<String> {
        let (fam, size) = family(problem)?;
        self.seen
            .iter()
            .find(|(s, sub, f, k, _)| {
                s == solver && *sub == problem.subset && f == fam && *k < size
            })
            .map(|(_, _, _, _, id)| format!("not run: over the time limit on {id}"))
    }
}

/// The record of a backend not run on `problem` because of [`OverLimit`]: a failure at
/// every accuracy, charged the time limit.
pub fn over_limit_record(problem: &SuiteProblem, solver: &str, reason: String) -> Record {
    let mut r = Record::empty(problem, solver, "ran", reason);
    r.over_time_limit = true;
    r
}

/// Compute the best known objective of every problem that has none (and is within the size
/// cap): the lowest objective over every backend's solve from the default start and from
/// `options.multistart` seeded starts, among the points whose measured violation is at most
/// 1e-9 (else 1e-6, else none). `trusses` must hold every step problem's truss.
pub fn fill_best_known(
    problems: &mut [SuiteProblem],
    trusses: &TrussCache,
    backends: &mut [Box<dyn NlpSolver>],
    options: &RunOptions,
    progress: &dyn Fn(Progress<'_>),
) -> Result<(), SuiteError> {
    let mut over = OverLimit::default();
    for (k, problem) in problems.iter_mut().enumerate() {
        if problem.best_known.is_some()
            || problem.infeasible.is_some()
            || problem.triangles() > options.size_cap
        {
            progress(Progress::Item { name: &problem.id });
            continue;
        }
        let built = build(problem, trusses)?;
        let inst = built.instance();
        let draws = starts(
            inst,
            options.multistart,
            options.seed.wrapping_add(k as u64),
        );
        let mut candidates: Vec<(f64, f64, String)> = Vec::new();
        for backend in backends.iter_mut() {
            if over.skip(backend.name(), problem).is_some() {
                continue;
            }
            for (i, start) in std::iter::once(None)
                .chain(draws.iter().map(Some))
                .enumerate()
            {
                let Ok(a) = inst.solve(backend.as_mut(), start, Some(options.time_limit)) else {
                    continue;
                };
                // A backend over the time limit from the default start gets no further
                // starts here, nor the family's larger trusses.
                let slow = a.time > options.time_limit;
                if slow {
                    over.note(backend.name(), problem);
                }
                if a.objective.is_finite() && a.max_violation.is_finite() {
                    let by = if i == 0 {
                        backend.name().to_string()
                    } else {
                        format!("{} start {i}", backend.name())
                    };
                    candidates.push((a.objective, a.max_violation, by));
                }
                if slow {
                    break;
                }
            }
        }
        problem.best_known = BEST_TIERS.iter().find_map(|&tier| {
            candidates
                .iter()
                .filter(|c| c.1 <= tier)
                .min_by(|a, b| a.0.total_cmp(&b.0))
                .map(|(f, v, by)| BestKnown {
                    objective: *f,
                    found_by: by.clone(),
                    max_violation: *v,
                })
        });
        // No verified point: an infeasibility certificate, if the equalities have one.
        if problem.best_known.is_none() {
            if let (Built::Step(p), ProblemSpec::Step(s)) = (&built, &problem.spec) {
                if let Some(truss) = trusses.built(&s.truss) {
                    let x = step_pose(truss, s);
                    let kinematic = s.controller.prediction == Prediction::Kinematic;
                    problem.infeasible = Infeasibility::find(p, truss, &x, kinematic);
                }
            }
        }
        progress(Progress::Item { name: &problem.id });
    }
    Ok(())
}
