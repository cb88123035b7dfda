//! docs/conventions.md §2 defaults, in one place.

/// Control period Δt, s (2 Hz).
pub const DT: f64 = 0.5;
/// Formation-preservation gain k_f.
pub const K_F: f64 = 1.0;
/// Barrier margin σ_min.
pub const SIGMA_MIN: f64 = 0.05;
/// Barrier decay rate α ∈ (0, 1).
pub const ALPHA: f64 = 0.2;
/// Roller speed limit ḋ_max, m/s.
pub const ROLLER_SPEED_MAX: f64 = 0.1;
/// Shortest tube segment L_min, m.
pub const LENGTH_MIN: f64 = 0.15;
/// Largest commanded target speed, m/s.
pub const TARGET_SPEED_MAX: f64 = 0.05;
/// Backend iteration cap.
pub const MAX_ITER: usize = 100;
/// Absolute feasibility tolerance every backend solves to (constraint units: m/s for the
/// linear rows, singular-value units for the barrier).
pub const FEAS_TOL: f64 = 1e-7;
/// Violation above which the verifier refuses a claimed success.
pub const VERIFY_TOL: f64 = 1e-6;
/// Relative KKT stationarity residual above which the verifier refuses a claimed success as
/// [`crate::Status::Feasible`] (see [`crate::stationarity`]).
pub const KKT_TOL: f64 = 1e-5;
