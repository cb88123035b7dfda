//! Manipulability along the square path, each roller failed in turn (docs/conventions.md §4; paper §IV-A,
//! Eq. 9 and the figure "Manipulability analysis").
//!
//! # Trajectory
//!
//! The target vertex follows the docs/conventions.md §3 square (side 0.45 m, centred on its nominal
//! position, corners in turn, each reached within 5 mm) in the controller's model with all
//! rollers on: at every period Δt the [`Controller`](crate::control::controller::Controller) solves for ẋ* at the current pose x, and
//! the pose advances by realising the lengths the step predicts,
//!
//! ```text
//! x ← realise(L(x) + Δt R(x) ẋ*)            (perimeters exact: A_loop ẋ* = 0)
//! ```
//!
//! as the paper does (a model trajectory, no plant, estimator or disturbance).
//!
//! # Measures, at the start pose and after every period
//!
//! - task Jacobian J_t(x): the target vertex's D rows of J(x) (D × m, m/s per m/s of roller);
//! - manipulability M = √det(J_t J_tᵀ) (Yoshikawa), condition number κ = σ_max/σ_min of J_t
//!   (∞ when J_t has lost rank);
//! - failure of roller i: J_t with column i zeroed (the instantaneous effect of that roller
//!   failing at that pose), M_i and κ_i;
//! - normalisation: every M series is divided by M_max = max_k M(x_k) of the full robot along
//!   this trajectory, so the full series peaks at exactly 1.
//!
//! By Cauchy–Binet, det(J_t J_tᵀ) = Σ_S det(J_t[:, S])² over the D-column subsets S; zeroing
//! column i deletes the terms with i ∈ S, so M_i ≤ M at every pose.
//!
//! # Ellipses
//!
//! The manipulability ellipse is the image of the unit ball of roller velocities,
//! {J_t u : ‖u‖ ≤ 1} = {E v : ‖v‖ ≤ 1} with E = (J_t J_tᵀ)^{1/2} (symmetric, its semi-axes the
//! singular values of J_t). For a 3D truss the ellipsoid is shown by its horizontal shadow,
//! the image of the unit ball under P J_t with P the x–y rows: E = (P J_t J_tᵀ Pᵀ)^{1/2}
//! (a projection, not a section: its semi-axes are the singular values of P J_t).
//!
//! # Layout
//!
//! `config` holds the settings and errors, `measures` the measures of one pose and their
//! series, `result` the returned record, and `run` the study: follow the path, normalise,
//! pick the ellipse instants, correlate.

mod config;
mod measures;
mod result;
mod run;

pub use config::{ManipulabilityConfig, ManipulabilityError};
pub use measures::{
    degraded_task_jacobian, ellipse_matrix, pearson, pose_measures, MeasureSeries, Measures,
    PoseMeasures, Retention,
};
pub use result::{EllipseInstant, EllipseRecord, ManipulabilityResult, Trends};
pub use run::run_manipulability;
