//! The error type of truss-opt: bad problem composition or bad input, never a solve outcome
//! (an infeasible or unconverged solve is a [`crate::Status`], not an error).

use thiserror::Error;
use truss_model::ModelError;

/// Why a problem could not be assembled, evaluated or handed to a backend.
#[derive(Debug, Clone, PartialEq, Error)]
#[non_exhaustive]
pub enum OptError {
    /// A kinematic quantity failed (bad pose, singular pose, …).
    #[error(transparent)]
    Model(#[from] ModelError),
    /// A piece or input has the wrong size.
    #[error("{what}: size {got}, expected {expected}")]
    SizeMismatch {
        /// What was passed (piece name and field).
        what: String,
        /// Expected size.
        expected: usize,
        /// Size given.
        got: usize,
    },
    /// A parameter is out of its valid range.
    #[error("invalid {name} = {value}: {reason}")]
    InvalidParameter {
        /// Parameter name.
        name: String,
        /// Value given.
        value: f64,
        /// Valid range.
        reason: String,
    },
    /// A piece is inconsistent with the truss or with another piece.
    #[error("piece {piece}: {reason}")]
    InconsistentPiece {
        /// Piece name.
        piece: String,
        /// What is wrong.
        reason: String,
    },
    /// The state or a candidate contains NaN or infinity.
    #[error("{what} is not finite")]
    NonFinite {
        /// What carried the value.
        what: String,
    },
    /// `Problem::set_state` was not called before solving or evaluating.
    #[error("the problem has no state: call set_state first")]
    NoState,
    /// A backend cannot handle this problem's form.
    #[error("backend {backend} cannot solve this problem: {reason}")]
    Unsupported {
        /// Backend name.
        backend: String,
        /// Which feature is missing.
        reason: String,
    },
    /// A backend failed in setup (not a solve outcome).
    #[error("backend {backend} failed: {message}")]
    Backend {
        /// Backend name.
        backend: String,
        /// Its message, on one line.
        message: String,
    },
}

/// Result alias of truss-opt.
pub type Result<T> = std::result::Result<T, OptError>;
