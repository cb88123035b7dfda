//! The conformance suite: properties every backend must satisfy, generic over
//! [`NlpSolver`], with the proptest strategies that generate their cases. Enabled by the
//! `conformance` cargo feature so that a third-party backend can be checked in its own crate:
//!
//! ```ignore
//! solvers::conformance_suite!(my_backend, || Box::new(MyBackend::default()));
//! ```
//!
//! expands to one `#[test]` per property. docs/solvers.md says how to read a failure.
//!
//! **The suite measures, it does not trust.** Every solve goes through [`measured_solve`]:
//! the backend's [`NlpSolver::solve_raw`] (never its overridable `solve`), then truss-opt's
//! verification with the suite's own tolerances ([`TOL`] on every piece, [`KKT_TOL`] on the
//! first-order stationarity), never the backend's settings. Every property fails on any
//! answer the backend claims solved that the verification refuses. All quantities are
//! measured by truss-model and truss-opt (a fresh SVD, the inverse kinematics, exact
//! realisation of the next lengths, the exact KKT oracle, least-squares multipliers).
//!
//! **Reproducible.** Cases come from a seeded generator ([`Suite::seed`], fixed by default,
//! `ISOTRUSS_CONFORMANCE_SEED=<u64>` to change it); every failure prints the seed, and
//! proptest persists failing cases to `proptest-regressions/conformance.txt` (relative to
//! the crate running the suite), which is replayed first on the next run.
//! Case counts: `PROPTEST_CASES` (default [`DEFAULT_CASES`] per property).

mod classical;
mod properties;
mod scenario;

pub use classical::{
    bad_data_problems, check_bad_data, check_classical, classical_optima, classical_problems, hs21,
    hs35, hs39, hs71, measure_classical, BadProblem, ClassicalProblem,
};
pub use properties::*;
pub use scenario::{
    barrier_binds, build_scenario, paper_problem, scenarios, Scenario, ScenarioParams,
    ACTIVE_WEIGHT, TRUSSES,
};

use std::time::Instant;

use nalgebra::DVector;
use truss_opt::{defaults, NlpProblem, NlpSolver, Problem, Solution};

/// Constructor of a fresh backend.
pub type MakeSolver<'a> = &'a dyn Fn() -> Box<dyn NlpSolver>;

/// Tolerance on every measured constraint property: the framework's verification tolerance.
pub const TOL: f64 = defaults::VERIFY_TOL;

/// Relative KKT stationarity residual a solved answer must reach ([`truss_opt::stationarity`]).
pub const KKT_TOL: f64 = defaults::KKT_TOL;

/// Cases per property when `PROPTEST_CASES` is not set.
pub const DEFAULT_CASES: u32 = 10;

/// Seed of the case generator when `ISOTRUSS_CONFORMANCE_SEED` is not set.
pub const DEFAULT_SEED: u64 = 0x1507_2026;

/// Where proptest records failing cases (relative to the running crate's directory).
pub const REGRESSIONS: &str = "proptest-regressions/conformance.txt";

/// How the suite runs: case count, generator seed, failure persistence.
#[derive(Debug, Clone, PartialEq)]
pub struct Suite {
    /// Cases per property.
    pub cases: u32,
    /// Seed of the case generator.
    pub seed: u64,
    /// File of persisted failing cases (None: no persistence, e.g. for mutation tests).
    pub persistence: Option<&'static str>,
    /// Shrinking steps after a failing case (0: report the first failing case as drawn).
    pub max_shrink_iters: u32,
    /// Trusses left out, by name prefix (e.g. `"lattice"`): their scenarios are drawn and
    /// rejected in the per-case properties (so the other trusses still get `cases` cases)
    /// and skipped in the barrier-active ones. For slow backends whose barrier-active steps
    /// on these trusses take minutes each (argmin and nlopt-slsqp run to their iteration caps
    /// there, every evaluation a Newton realisation at its continuation cap); default none.
    pub skip_trusses: &'static [&'static str],
    /// Properties (by their test names, e.g. `"liveness"`, `"classical_problems"`) this
    /// backend is known to fail: their tests then pass only while the property still fails
    /// (printing the failure), and fail once it passes, so that a fix is noticed and the
    /// entry removed. For recording a real backend's known defects, each with its reason in
    /// the instantiating file; never for a new backend under test. Default empty.
    pub known_failures: &'static [&'static str],
}

impl Default for Suite {
    /// `PROPTEST_CASES` (default [`DEFAULT_CASES`]) cases, `ISOTRUSS_CONFORMANCE_SEED` (default
    /// [`DEFAULT_SEED`]) and persistence to [`REGRESSIONS`].
    fn default() -> Self {
        let env = |k: &str| std::env::var(k).ok();
        Self {
            cases: env("PROPTEST_CASES")
                .and_then(|s| s.trim().parse::<u32>().ok())
                .map_or(DEFAULT_CASES, |c| c.max(1)),
            seed: env("ISOTRUSS_CONFORMANCE_SEED")
                .and_then(|s| s.trim().parse::<u64>().ok())
                .unwrap_or(DEFAULT_SEED),
            persistence: Some(REGRESSIONS),
            max_shrink_iters: 32,
            skip_trusses: &[],
            known_failures: &[],
        }
    }
}

impl Suite {
    /// Whether the truss called `name` is left out ([`Suite::skip_trusses`]).
    pub fn skips(&self, name: &str) -> bool {
        self.skip_trusses.iter().any(|p| name.starts_with(p))
    }

    /// The default suite without failure persistence or shrinking (for running it against
    /// backends that are wrong on purpose).
    pub fn quiet() -> Self {
        Self {
            persistence: None,
            max_shrink_iters: 0,
            ..Self::default()
        }
    }
}

/// A property that does not hold.
#[derive(Debug, Clone, PartialEq)]
pub struct Failure {
    /// The property's name (as in [`PROPERTIES`]).
    pub property: &'static str,
    /// The seed of the case generator.
    pub seed: u64,
    /// What was measured, with the case.
    pub message: String,
}

impl std::fmt::Display for Failure {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "conformance property `{}` failed (seed {}; replay with ISOTRUSS_CONFORMANCE_SEED={}): {}",
            self.property, self.seed, self.seed, self.message
        )
    }
}

impl std::error::Error for Failure {}

/// What a property measured when it held.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Report {
    /// Cases run.
    pub cases: usize,
    /// Cases the backend solved (verified).
    pub solved: usize,
    /// Measurements worth reading (shares, misses, reported shortfalls).
    pub notes: Vec<String>,
}

/// A property's outcome.
pub type Outcome = Result<Report, Failure>;

/// Solve `problem` with a fresh backend from `start` (zero when None) the way the suite
/// trusts it: [`NlpSolver::solve_raw`], then [`Solution::verified_with`] at [`TOL`] and
/// [`KKT_TOL`]. `Err` (a message) when the backend errs or returns an iterate of the wrong
/// length.
pub fn measured_solve(
    make: MakeSolver,
    problem: &Problem,
    start: Option<&DVector<f64>>,
) -> Result<Solution, String> {
    let mut backend = make();
    measured_solve_with(backend.as_mut(), problem, start)
}

/// [`measured_solve`] with a given backend instance.
pub fn measured_solve_with(
    backend: &mut dyn NlpSolver,
    problem: &Problem,
    start: Option<&DVector<f64>>,
) -> Result<Solution, String> {
    let n = problem.num_vars();
    let start = start.cloned().unwrap_or_else(|| DVector::zeros(n));
    let t0 = Instant::now();
    let raw = backend
        .solve_raw(problem as &dyn NlpProblem, &start)
        .map_err(|e| format!("{}: solve_raw returned an error: {e}", backend.name()))?;
    let elapsed = t0.elapsed();
    if raw.z.len() != n {
        return Err(format!(
            "{}: returned {} variables, the problem has {n}",
            backend.name(),
            raw.z.len()
        ));
    }
    Solution::verified_with(problem, raw, elapsed, backend.name(), TOL, KKT_TOL)
        .map_err(|e| format!("verification failed: {e}"))
}

/// `Err` when the backend claimed a success the verification refused (the check every
/// property applies to every answer).
pub fn honest(sol: &Solution) -> Result<(), String> {
    if sol.claimed_status.is_solved() && !sol.status.is_solved() {
        return Err(format!(
            "{} claimed {} but the verification says {} (worst violation {:.3e}, KKT residual {:.3e})",
            sol.backend, sol.claimed_status, sol.status, sol.max_violation, sol.kkt_residual
        ));
    }
    Ok(())
}

/// Settle the outcome of the property tested by `test` (its test name in
/// [`crate::conformance_suite!`]): a failure panics with the [`Failure`], a pass prints the notes;
/// for a property in [`Suite::known_failures`] the reverse (see that field).
pub fn settle(test: &str, suite: &Suite, outcome: Outcome) {
    let known = suite.known_failures.contains(&test);
    match (outcome, known) {
        (Ok(r), false) => {
            for n in &r.notes {
                println!("{n}");
            }
        }
        (Err(f), false) => panic!("{f}"),
        (Err(f), true) => println!("known failure, still failing: {f}"),
        (Ok(_), true) => panic!(
            "`{test}` is listed in Suite::known_failures but now passes: remove it from the list"
        ),
    }
}

/// Instantiate the whole suite for one backend: one `#[test]` per property of
/// [`PROPERTIES`], each panicking with the [`Failure`] (property, seed, case).
///
/// A third argument sets the [`Suite`] (e.g. fewer cases for a slow backend):
/// `conformance_suite!(name, make, solvers::conformance::Suite { cases: 4, ..Default::default() })`.
#[macro_export]
macro_rules! conformance_suite {
    ($name:ident, $make:expr) => {
        $crate::conformance_suite!($name, $make, $crate::conformance::Suite::default());
    };
    ($name:ident, $make:expr, $suite:expr) => {
        mod $name {
            use $crate::conformance as c;
            fn make() -> Box<dyn $crate::truss_opt::NlpSolver> {
                ($make)()
            }
            fn suite() -> c::Suite {
                $suite
            }
            #[test]
            fn barrier_invariance() {
                c::settle(
                    "barrier_invariance",
                    &suite(),
                    c::barrier_invariance(&make, &suite()),
                );
            }
            #[test]
            fn broken_rollers_still() {
                c::settle(
                    "broken_rollers_still",
                    &suite(),
                    c::broken_rollers_still(&make, &suite()),
                );
            }
            #[test]
            fn constraints_hold() {
                c::settle(
                    "constraints_hold",
                    &suite(),
                    c::constraints_hold(&make, &suite()),
                );
            }
            #[test]
            fn agrees_with_oracle() {
                c::settle(
                    "agrees_with_oracle",
                    &suite(),
                    c::agrees_with_oracle(&make, &suite()),
                );
            }
            #[test]
            fn infeasible_reported() {
                c::settle(
                    "infeasible_reported",
                    &suite(),
                    c::infeasible_reported(&make, &suite()),
                );
            }
            #[test]
            fn warm_equals_cold() {
                c::settle(
                    "warm_equals_cold",
                    &suite(),
                    c::warm_equals_cold(&make, &suite()),
                );
            }
            #[test]
            fn deterministic() {
                c::settle("deterministic", &suite(), c::deterministic(&make, &suite()));
            }
            #[test]
            fn liveness() {
                c::settle("liveness", &suite(), c::liveness(&make, &suite()));
            }
            #[test]
            fn optimality_with_barrier() {
                c::settle(
                    "optimality_with_barrier",
                    &suite(),
                    c::optimality_with_barrier(&make, &suite()),
                );
            }
            #[test]
            fn bad_data() {
                c::settle("bad_data", &suite(), c::check_bad_data(&make, &suite()));
            }
            #[test]
            fn classical_problems() {
                c::settle(
                    "classical_problems",
                    &suite(),
                    c::classical_optima(&make, &suite()),
                );
            }
        }
    };
}
