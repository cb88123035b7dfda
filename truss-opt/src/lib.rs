#![doc = include_str!("../README.md")]

mod context;
pub mod defaults;
mod error;
pub mod hs;
mod kkt;
mod nlp;
mod objective;
mod oracle;
mod piece;
mod pieces;
mod problem;
mod solution;
mod solver;
mod sparse;
mod violation;

pub use context::{StepContext, StepInput};
pub use error::{OptError, Result};
pub use kkt::{stationarity, stationarity_with, Stationarity};
pub use nlp::{GenericNlp, NlpProblem, ScalarFn, VectorFn, WithoutNonlinearRows};
pub use objective::{LengthRateObjective, Objective};
pub use oracle::KktOracle;
pub use piece::{
    ConstraintSet, LinearRowsMut, RowCounts, SparseObjectiveMut, SparseRowsMut, VarLayout,
};
pub use pieces::{
    closest_parameters, edge_distance, linearisation_error_bound, non_adjacent_pairs, Barrier,
    BrokenRollers, Clearance, EdgeLengthBounds, LoopClosure, Motion, Prediction, RigidBody,
    RollerSpeedLimit, SoftMotion, UnknownPrediction, DEFAULT_CLEARANCE,
};
pub use problem::{PieceRows, Problem, Storage, SPARSE_STORAGE_MIN_COORDS};
pub use solution::{Multipliers, PieceViolation, RawSolution, Solution, Status};
pub use solver::{NlpSolver, SolverSettings, StartPolicy};
pub use sparse::{CscMatrix, CsrMatrix};
pub use truss_model;
pub use violation::{Rows, Violation};
