//! The solver benchmark suite (`truss bench --suite`): a named, versioned library of step
//! problems and Hock–Schittkowski problems, a success rule that does not take a backend's
//! word, statistics robust to a few easy problems, and closed-loop rollouts. Method and
//! results: docs/benchmarks.md.
//!
//! - [`solvers::truss_opt::hs`]: the 24 Hock–Schittkowski problems (shared with the
//!   conformance suite), re-exported here.
//! - [`problem`]: the problem files (JSON): [`SuiteProblem`], [`ProblemFile`], and the
//!   infeasibility certificates of problems no backend can solve ([`Infeasibility`]).
//! - [`library`]: the deterministic subsets `paper`, `boundary`, `scale`, `hs`.
//! - [`run`]: one backend on one problem ([`Record`]), the success rule at three accuracies
//!   ([`verdict`]), the time limit ([`run::Deadline`], [`run::OverLimit`]), and the best
//!   known objectives ([`fill_best_known`]).
//! - [`stats`]: shifted geometric means, Dolan–Moré performance profiles, wins.
//! - [`rollout`]: every backend driving the simulated plant with failures injected mid-run.
//! - [`report`]: the whole run ([`run_suite`]) and its files (CSV, profile figures).
//!
//! Nothing here asserts a time: the numbers are data (the machine is shared).

pub mod library;
pub mod problem;
pub mod report;
pub mod rollout;
pub mod run;
pub mod stats;

pub use library::{build_subset, build_subset_with, LibraryOptions, SUBSETS};
pub use problem::{
    BestKnown, HsSpec, Infeasibility, ProblemFile, ProblemSpec, StepSpec, SuiteProblem,
};
pub use report::{
    run_suite, run_suite_with, write_suite_files, AccuracySummary, BackendSummary, SubsetSummary,
    SuiteOptions, SuiteReport,
};
pub use rollout::{run_rollouts, RolloutOptions, RolloutSummary};
pub use run::{fill_best_known, run_problem, verdict, Record, RunOptions, DEFAULT_SIZE_CAP};
pub use solvers::truss_opt::hs::{hs_problem, HsProblem, HS_NAMES};
pub use stats::{performance_profile, shifted_geometric_mean, wins, Cell};

use thiserror::Error;

/// Version of the problem library and of its file format. Bump it when a subset's
/// definition or the file layout changes, so that old results are not compared with new.
///
/// Version 2: boundary poses from one warm-started ray per direction serving every margin
/// (other poses than version 1's), and infeasibility certificates in the files
/// ([`problem::Infeasibility`]).
///
/// Version 3: on over-braced trusses (the lattices of the scale and boundary subsets) the
/// barrier's kinematic prediction is the least-squares realisation (docs/conventions.md §6),
/// which changes those problems' feasible sets and best known objectives.
pub const SUITE_VERSION: u32 = 3;

/// The three accuracies: (name, tolerance). A solve succeeds at one when every constraint
/// holds within the tolerance and the objective is within it, relatively, of the best known.
pub const ACCURACIES: [(&str, f64); 3] = [("low", 1e-3), ("medium", 1e-6), ("high", 1e-9)];

/// Shift of the shifted geometric mean of times (µs).
pub const TIME_SHIFT_US: f64 = 10.0;

/// What a suite run reports as it goes, for a progress bar: a stage begins, an item of it
/// is done. The CLI draws a bar per stage on stderr; [`no_progress`] ignores them.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Progress<'a> {
    /// A stage begins ("paper poses", "best known", "solves", "rollouts") with this many
    /// items.
    Stage {
        /// Stage.
        name: &'a str,
        /// Its items.
        total: usize,
    },
    /// One item of the current stage is done.
    Item {
        /// The item (a problem id, a truss).
        name: &'a str,
    },
}

/// A progress sink that ignores everything.
pub fn no_progress(_: Progress<'_>) {}

/// Why the suite could not run (not a failed solve: that is data).
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum SuiteError {
    /// A problem file could not be read or written.
    #[error("{path}: {message}")]
    Io {
        /// File.
        path: String,
        /// The I/O error.
        message: String,
    },
    /// A problem file is not valid JSON of the suite's layout, or of another version.
    #[error("problem file {path}: {message}")]
    BadFile {
        /// File.
        path: String,
        /// What is wrong.
        message: String,
    },
    /// A problem cannot be rebuilt as recorded.
    #[error("problem {id}: {reason}")]
    BadProblem {
        /// Problem id (or truss name).
        id: String,
        /// What is wrong.
        reason: String,
    },
    /// A Hock–Schittkowski name the catalogue does not have.
    #[error("unknown Hock–Schittkowski problem {name} (known: {})", HS_NAMES.join(", "))]
    UnknownHs {
        /// The name.
        name: String,
    },
    /// A subset name the library does not have.
    #[error("unknown subset {name} (known: {})", SUBSETS.join(", "))]
    UnknownSubset {
        /// The name.
        name: String,
    },
    /// Invalid options.
    #[error("{0}")]
    Options(String),
    /// Assembly or a backend setup failure.
    #[error(transparent)]
    Opt(#[from] solvers::truss_opt::OptError),
    /// A truss could not be built.
    #[error(transparent)]
    Model(#[from] truss_model::ModelError),
    /// Unknown backend.
    #[error(transparent)]
    Solver(#[from] solvers::UnknownSolver),
    /// A closed-loop run failed (plant, estimator, controller).
    #[error(transparent)]
    Track(#[from] crate::Error),
    /// A benchmark helper failed.
    #[error(transparent)]
    Bench(#[from] super::BenchError),
    /// A figure or CSV file could not be written.
    #[error(transparent)]
    Figure(#[from] crate::figures::FigureError),
}

impl From<crate::control::plant::PlantError> for SuiteError {
    fn from(e: crate::control::plant::PlantError) -> Self {
        SuiteError::Track(e.into())
    }
}
