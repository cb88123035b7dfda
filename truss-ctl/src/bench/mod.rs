//! Performance measurement: per-step solve times per backend, used by
//! `truss bench`, the criterion benches (`cargo bench -p truss-ctl`) and docs/performance.md.
//!
//! - [`stats`]: median, mean, nearest-rank p99, max of timing samples; iteration summaries.
//! - [`cases`]: fixed step problems — the nominal pose and a near-boundary pose where the
//!   DTCBF is verified active — with and without failures.
//! - [`measure`]: repeated solves of a fixed problem ([`time_case`]) and every step of a
//!   square-path run in closed loop ([`time_square_path`]); two times per step: the backend
//!   call alone and the whole control step.
//! - [`report`]: the `truss bench` report ([`run_bench`]) with ratios to the fastest backend
//!   and to the paper's SciPy timing (median 27 ms, mean 33 ms, p99 120 ms).
//! - [`scaling`]: time against truss size for strips, lattices and octahedron chains, with
//!   fitted growth exponents and log–log figures ([`run_scaling`]).
//! - [`suite`]: the solver benchmark suite (`truss bench --suite`): a versioned problem
//!   library, verified success at three accuracies, performance profiles, rollouts.
//!
//! Nothing here asserts a time: the numbers are data for the reader (the machine is shared).

pub mod cases;
pub mod measure;
pub mod report;
pub mod scaling;
pub mod stats;
pub mod suite;

pub use cases::{
    barrier_slack, case_label, find_near_boundary_case, near_boundary_case, nominal_case,
    relative_margin_case, NearBoundary, PoseKind, StepCase, ACTIVE_SLACK, NEAR_BOUNDARY_MARGIN,
};
pub use measure::{
    time_case, time_case_within, time_square_path, time_square_path_within, CaseTiming, PathTiming,
    MIN_TIMED_SOLVES, MIN_TIMED_STEPS,
};
pub use report::{
    bench_cases, bench_cases_noted, default_track, fill_ratios, reference_backend, run_bench,
    uses_sparse_factorisation, BackendBench, BenchOptions, BenchReport, CaseNote, PaperSpeedup,
    PaperTiming, DEFAULT_TIME_BUDGET, PAPER,
};
pub use scaling::{
    run_scaling, write_scaling_figures, Family, GrowthFit, ScalingOptions, ScalingPoint,
    ScalingReport,
};
pub use stats::{median_sorted, percentile_sorted, IterationSummary, TimeSummary};

use thiserror::Error;

/// Why a measurement could not be made (not a slow or failed solve: those are data).
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum BenchError {
    /// Assembly or a backend setup failure.
    #[error(transparent)]
    Opt(#[from] solvers::truss_opt::OptError),
    /// A kinematic quantity or truss could not be built.
    #[error(transparent)]
    Model(#[from] truss_model::ModelError),
    /// Unknown backend.
    #[error(transparent)]
    Solver(#[from] solvers::UnknownSolver),
    /// The closed-loop run failed (plant, estimator, controller).
    #[error(transparent)]
    Track(#[from] crate::Error),
    /// No direction gave a near-boundary pose with the barrier active.
    #[error(
        "no near-boundary pose with an active barrier found for {truss} (failures: {failures:?})"
    )]
    NoNearBoundaryPose {
        /// Truss name.
        truss: String,
        /// Failed rollers.
        failures: String,
    },
}

impl From<crate::control::plant::PlantError> for BenchError {
    fn from(e: crate::control::plant::PlantError) -> Self {
        BenchError::Track(e.into())
    }
}

impl From<crate::control::estimator::EstimatorError> for BenchError {
    fn from(e: crate::control::estimator::EstimatorError) -> Self {
        BenchError::Track(e.into())
    }
}
