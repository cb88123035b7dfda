//! One period of the sweep: the commanded target velocity, the check that the exact
//! kinematics followed it, and the verification that lets a step no backend converged on be
//! taken.

use nalgebra::DVector;
use solvers::truss_opt::defaults::VERIFY_TOL;
use solvers::truss_opt::{Solution, StepInput};
use truss_model::Truss;

use super::config::{SweepConfig, VerticalMotion};

impl SweepConfig {
    /// The step input of direction `k` at pose `x`: the commanded target velocity of the
    /// [`crate::analysis::sweep`] docs (the last period shortened to the maximum distance).
    pub fn step_input(&self, truss: &Truss, x: &DVector<f64>, k: usize) -> StepInput {
        let p0 = truss.target_position(truss.nominal_pose());
        self.step_input_from(truss, x, k, &p0, self.max_distance_for(truss))
    }

    /// [`SweepConfig::step_input`] with the nominal target position `p0` and the maximum
    /// distance in force already known (the sweep loop computes them once per direction).
    pub(super) fn step_input_from(
        &self,
        truss: &Truss,
        x: &DVector<f64>,
        k: usize,
        p0: &DVector<f64>,
        max_distance: f64,
    ) -> StepInput {
        let (ux, uy) = self.direction(k);
        let p = truss.target_position(x);
        let r = (p[0] - p0[0]) * ux + (p[1] - p0[1]) * uy;
        StepInput {
            x: x.clone(),
            dt: self.dt,
            target_velocity: command(self, truss, x, p0, (ux, uy), r, max_distance - r),
        }
    }
}

/// The target velocity of one period (see [`crate::analysis::sweep`]), D entries (m/s); the speed
/// along the ray is at most `remaining`/Δt, so the last period ends at the maximum distance.
fn command(
    config: &SweepConfig,
    truss: &Truss,
    x: &DVector<f64>,
    p0: &DVector<f64>,
    (ux, uy): (f64, f64),
    r: f64,
    remaining: f64,
) -> DVector<f64> {
    let p = truss.target_position(x);
    let s = config.target_speed;
    let (ex, ey) = (p[0] - p0[0] - r * ux, p[1] - p0[1] - r * uy);
    let (mut cx, mut cy) = (-ex / config.dt, -ey / config.dt);
    let c = (cx * cx + cy * cy).sqrt();
    if c > s {
        cx *= s / c;
        cy *= s / c;
    }
    let along = (s * s - (cx * cx + cy * cy))
        .max(0.0)
        .sqrt()
        .min(remaining / config.dt);
    let mut v = DVector::zeros(truss.dim());
    v[0] = cx + along * ux;
    v[1] = cy + along * uy;
    if truss.dim() == 3 {
        v[2] = (-(p[2] - p0[2]) / config.dt).clamp(-s, s);
    }
    v
}

/// |Δp − Δt b| (m): how far the realised target displacement from `x` to `x_next` is from
/// the commanded one, over the constrained axes.
pub(super) fn deviation(
    truss: &Truss,
    config: &SweepConfig,
    x: &DVector<f64>,
    x_next: &DVector<f64>,
    velocity: &DVector<f64>,
) -> f64 {
    let dp = truss.target_position(x_next) - truss.target_position(x);
    let axes = match (truss.dim(), config.vertical) {
        (3, VerticalMotion::Free) => 2,
        (d, _) => d,
    };
    (0..axes)
        .map(|a| (dp[a] - config.dt * velocity[a]).powi(2))
        .sum::<f64>()
        .sqrt()
}

/// A backend result truss-opt verified as satisfying every piece, whatever its status.
pub(super) fn verified_feasible(s: &Solution) -> bool {
    s.max_violation <= VERIFY_TOL && s.z.iter().all(|v| v.is_finite())
}
