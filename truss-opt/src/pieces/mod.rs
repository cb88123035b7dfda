//! The pieces of docs/conventions.md §2, each one [`crate::ConstraintSet`].

mod barrier;
mod broken;
mod clearance;
mod length_bounds;
mod loop_closure;
mod motion;
mod rigid_body;
mod soft_motion;
mod speed_limit;

pub use barrier::{Barrier, Prediction, UnknownPrediction};
pub use broken::BrokenRollers;
pub use clearance::{
    closest_parameters, edge_distance, linearisation_error_bound, non_adjacent_pairs, Clearance,
    DEFAULT_CLEARANCE,
};
pub use length_bounds::EdgeLengthBounds;
pub use loop_closure::LoopClosure;
pub use motion::Motion;
pub use rigid_body::RigidBody;
pub use soft_motion::SoftMotion;
pub use speed_limit::RollerSpeedLimit;

use crate::{OptError, Result};

/// Validate a list of axes against dimension `dim` (each < dim, no repeats).
pub(crate) fn check_axes(piece: &str, axes: &[usize], dim: usize) -> Result<()> {
    for (k, &a) in axes.iter().enumerate() {
        if a >= dim {
            return Err(OptError::InconsistentPiece {
                piece: piece.into(),
                reason: format!("axis {a} does not exist in a {dim}D truss"),
            });
        }
        if axes[..k].contains(&a) {
            return Err(OptError::InconsistentPiece {
                piece: piece.into(),
                reason: format!("axis {a} listed twice"),
            });
        }
    }
    Ok(())
}
