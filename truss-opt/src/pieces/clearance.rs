//! Clearance between tubes: every pair of edges that share no joint keeps a minimum distance.
//!
//! The model treats edges as lines that may pass through each other; a physical robot on a
//! table cannot. For a pair (e, f) of non-adjacent edges let d_ef(x) be the distance between
//! the two segments and h_ef(x) = d_ef(x) − c, with c the clearance. Like the rigidity barrier
//! (docs/conventions.md §2) the piece asks h to decay at most geometrically, h(x⁺) ≥ (1 − γ) h(x_k),
//! linearised at x_k with x⁺ ≈ x_k + Δt ẋ:
//!
//! −Δt ∇d_ef(x_k) · ẋ ≤ γ h_ef(x_k)      (one linear inequality row per pair).
//!
//! **Margin.** The row holds on the linear prediction, not on the realised pose; with e the
//! second-order error of one step, h settles at −e/γ rather than 0 when the motion presses
//! the pair together. The piece therefore aims at c + m, m = [`DEFAULT_MARGIN`] (5 mm) unless
//! set: on testbed-2d at the default speeds the measured undershoot of the aim is up to 2.4 mm
//! (docs/results.md), so the tubes keep c. The margin is measured, not proven; the bound
//! below says why it cannot be proven from the speeds alone.
//!
//! **Linearisation error** ([`linearisation_error_bound`]). Let every joint move by at most δ
//! in the step (δ ≤ Δt times the largest joint speed). In the plane the distance of two
//! disjoint segments is that of an endpoint to the other segment, in one of two regimes:
//!
//! - endpoint to endpoint: d = ‖w‖ with w linear in the joints; a norm is convex, so the
//!   distance after the step is never below its linearisation (the error has the safe sign);
//! - endpoint y to the interior of segment (a, b), of length L: with foot F, unit direction u
//!   and normal n, the segment turns by φ with sin φ ≤ 2δ/L, y moves relative to the foot by
//!   Δr with |Δr| ≤ 2δ, and the distance to the moved line is
//!   d⁺ = d cos φ + cos φ (n·Δr) − sin φ (u·Δr), while the row predicts d + n·Δr. Hence
//!
//!   d⁺ ≥ d + n·Δr − e,   e = (d + 2δ)(1 − cos φ) + 2δ sin φ ≈ 4δ²/L + 2δ²(d + 2δ)/L²,
//!
//!   the second-order term: |Δ|² times the curvature the rotation gives the distance.
//!
//! The bound holds while the same endpoint and segment stay closest. Where two candidates
//! tie (parallel edges) the closest points jump and the row, which follows one of them, can
//! be wrong at first order: this the bound does not cover. With the margin m the tubes keep c
//! as long as e ≤ γ m (h settles at −e/γ): at γ = 0.2 that is e ≤ 1 mm, i.e. δ ≤ 5.5 mm on
//! a 0.15 m edge (L_min) and δ ≤ 10.8 mm on a 0.5 m one. The target alone moves up to 25 mm
//! per period at 0.05 m/s (e = 22.7 mm on a 0.15 m edge, 5.5 mm on a 0.5 m one, at
//! d = 55 mm), so the speeds do not prove the 5 mm margin; it holds on testbed-2d
//! because near a pair that presses together the relative motion is mostly along n (that
//! part is exact) and the turn of the edges is small (measured undershoot 2.4 mm).
//!
//! With closest points P = a + s(b − a) on e = (a, b) and Q = p + t(q − p) on f = (p, q) and
//! n = (P − Q)/‖P − Q‖, the gradient is ∂d/∂a = (1 − s) n, ∂d/∂b = s n, ∂d/∂p = −(1 − t) n,
//! ∂d/∂q = −t n (the closest-point parameters are stationary, so their own variation does not
//! enter). At a pose where a pair already touches (d = 0) the row reads 0 ≤ −γ c and the step is
//! infeasible: the controller halts rather than pass one tube through another.

use nalgebra::{DVector, DVectorView};

use crate::{
    ConstraintSet, LinearRowsMut, OptError, Result, RowCounts, SparseObjectiveMut, SparseRowsMut,
    StepContext, VarLayout,
};

/// Default clearance between non-adjacent tubes (m).
pub const DEFAULT_CLEARANCE: f64 = 0.05;

/// Default allowance for the linearisation error (m), added to the clearance the rows aim at.
pub const DEFAULT_MARGIN: f64 = 0.005;

/// Non-adjacent edges keep at least `distance` (m) apart, with barrier-style rate γ ∈ (0, 1].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Clearance {
    distance: f64,
    rate: f64,
    margin: f64,
}

impl Clearance {
    /// A clearance of `distance` > 0 (m) approached at rate `rate` ∈ (0, 1].
    pub fn new(distance: f64, rate: f64) -> Result<Self> {
        if !(distance.is_finite() && distance > 0.0) {
            return Err(OptError::InvalidParameter {
                name: "clearance".into(),
                value: distance,
                reason: "must be finite and > 0 (m)".into(),
            });
        }
        if !(rate > 0.0 && rate <= 1.0) {
            return Err(OptError::InvalidParameter {
                name: "clearance rate".into(),
                value: rate,
                reason: "must lie in (0, 1]".into(),
            });
        }
        Ok(Self {
            distance,
            rate,
            margin: DEFAULT_MARGIN,
        })
    }

    /// The same piece with another margin m ≥ 0 (m) (module documentation).
    pub fn with_margin(self, margin: f64) -> Result<Self> {
        if !(margin.is_finite() && margin >= 0.0) {
            return Err(OptError::InvalidParameter {
                name: "clearance margin".into(),
                value: margin,
                reason: "must be finite and ≥ 0 (m)".into(),
            });
        }
        Ok(Self { margin, ..self })
    }

    /// The margin (m).
    pub fn margin(&self) -> f64 {
        self.margin
    }

    /// The clearance (m).
    pub fn distance(&self) -> f64 {
        self.distance
    }

    /// The rate γ.
    pub fn rate(&self) -> f64 {
        self.rate
    }
}

/// Bound e (m) on how far the distance d (m) from a point to a segment of length `length` (m)
/// can fall below its linearisation in one step in which every joint moves by at most
/// `step` (m): e = (d + 2δ)(1 − cos φ) + 2δ sin φ, sin φ = min(1, 2δ/L) (module
/// documentation, "Linearisation error"). Endpoint-to-endpoint distances need no bound (their
/// error has the safe sign).
pub fn linearisation_error_bound(step: f64, distance: f64, length: f64) -> f64 {
    let sin = (2.0 * step / length).min(1.0);
    let cos = (1.0 - sin * sin).sqrt();
    (distance + 2.0 * step) * (1.0 - cos) + 2.0 * step * sin
}

/// The pairs of edges (by index, i < j) of `truss` that share no joint.
pub fn non_adjacent_pairs(truss: &truss_model::Truss) -> Vec<(usize, usize)> {
    let e = truss.edges();
    let mut out = Vec::new();
    for i in 0..e.len() {
        for j in i + 1..e.len() {
            let (a, b) = (e[i].a, e[i].b);
            let (p, q) = (e[j].a, e[j].b);
            if a != p && a != q && b != p && b != q {
                out.push((i, j));
            }
        }
    }
    out
}

/// Closest points of segments a–b and p–q: (s, t) with P = a + s(b − a), Q = p + t(q − p).
/// Handles degenerate (zero-length) and parallel segments.
pub fn closest_parameters(
    a: &DVector<f64>,
    b: &DVector<f64>,
    p: &DVector<f64>,
    q: &DVector<f64>,
) -> (f64, f64) {
    let d1 = b - a;
    let d2 = q - p;
    let r = a - p;
    let (aa, ee, ff) = (d1.dot(&d1), d2.dot(&d2), d2.dot(&r));
    let eps = 1e-300;
    if aa <= eps && ee <= eps {
        return (0.0, 0.0);
    }
    if aa <= eps {
        return (0.0, (ff / ee).clamp(0.0, 1.0));
    }
    let c = d1.dot(&r);
    if ee <= eps {
        return ((-c / aa).clamp(0.0, 1.0), 0.0);
    }
    let bb = d1.dot(&d2);
    let denom = aa * ee - bb * bb;
    let mut s = if denom > 1e-14 * aa * ee {
        ((bb * ff - c * ee) / denom).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let mut t = (bb * s + ff) / ee;
    if t < 0.0 {
        t = 0.0;
        s = (-c / aa).clamp(0.0, 1.0);
    } else if t > 1.0 {
        t = 1.0;
        s = ((bb - c) / aa).clamp(0.0, 1.0);
    }
    (s, t)
}

fn joint(x: &DVector<f64>, dim: usize, v: usize) -> DVector<f64> {
    let view: DVectorView<'_, f64> = x.rows(v * dim, dim);
    view.into_owned()
}

/// Distance between non-adjacent edges `i` and `j` at pose `x`, with the closest-point
/// parameters and the unit vector n from Q to P (zero when the segments touch).
pub fn edge_distance(
    truss: &truss_model::Truss,
    x: &DVector<f64>,
    i: usize,
    j: usize,
) -> (f64, f64, f64, DVector<f64>) {
    let dim = truss.dim();
    let (e, f) = (truss.edges()[i], truss.edges()[j]);
    let (a, b) = (joint(x, dim, e.a), joint(x, dim, e.b));
    let (p, q) = (joint(x, dim, f.a), joint(x, dim, f.b));
    let (s, t) = closest_parameters(&a, &b, &p, &q);
    let pp = &a + (&b - &a) * s;
    let qq = &p + (&q - &p) * t;
    let diff = pp - qq;
    let d = diff.norm();
    let n = if d > 0.0 {
        diff / d
    } else {
        DVector::zeros(dim)
    };
    (d, s, t, n)
}

impl ConstraintSet for Clearance {
    fn name(&self) -> &str {
        "clearance"
    }

    fn counts(&self, ctx: &StepContext) -> Result<RowCounts> {
        Ok(RowCounts {
            ineq: non_adjacent_pairs(ctx.truss).len(),
            ..Default::default()
        })
    }

    fn linear(
        &self,
        ctx: &StepContext,
        vars: &VarLayout,
        _: LinearRowsMut<'_>,
        mut ineq: LinearRowsMut<'_>,
    ) -> Result<()> {
        let truss = ctx.truss;
        let dim = truss.dim();
        let x0 = vars.xdot.start;
        for (row, (i, j)) in non_adjacent_pairs(truss).into_iter().enumerate() {
            let (d, s, t, n) = edge_distance(truss, &ctx.x, i, j);
            let (e, f) = (truss.edges()[i], truss.edges()[j]);
            for (v, w) in [(e.a, 1.0 - s), (e.b, s), (f.a, -(1.0 - t)), (f.b, -t)] {
                for k in 0..dim {
                    // −Δt ∂d/∂x_v · ẋ_v
                    ineq.a[(row, x0 + v * dim + k)] -= ctx.dt * w * n[k];
                }
            }
            ineq.b[row] = self.rate * (d - self.distance - self.margin);
        }
        Ok(())
    }

    /// No objective terms (overrides the dense fallback, which would scan n² entries).
    fn objective_sparse(&self, _: &StepContext, _: &VarLayout, _: &mut SparseObjectiveMut<'_>) {}
    fn linear_sparse(
        &self,
        ctx: &StepContext,
        vars: &VarLayout,
        _: SparseRowsMut<'_>,
        mut ineq: SparseRowsMut<'_>,
    ) -> Result<()> {
        let truss = ctx.truss;
        let dim = truss.dim();
        let x0 = vars.xdot.start;
        for (row, (i, j)) in non_adjacent_pairs(truss).into_iter().enumerate() {
            let (d, s, t, n) = edge_distance(truss, &ctx.x, i, j);
            let (e, f) = (truss.edges()[i], truss.edges()[j]);
            // The four joints are distinct (the edges share none): one entry per coordinate,
            // 0 − v as in the dense rows.
            for (v, w) in [(e.a, 1.0 - s), (e.b, s), (f.a, -(1.0 - t)), (f.b, -t)] {
                for k in 0..dim {
                    ineq.add(row, x0 + v * dim + k, 0.0 - ctx.dt * w * n[k]);
                }
            }
            ineq.b[row] = self.rate * (d - self.distance - self.margin);
        }
        Ok(())
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    fn v(x: &[f64]) -> DVector<f64> {
        DVector::from_row_slice(x)
    }

    #[test]
    fn closest_points_of_crossing_parallel_and_skew_segments() {
        // Crossing in the plane: distance 0 at the middle of both.
        let (s, t) = closest_parameters(&v(&[0., 0.]), &v(&[2., 2.]), &v(&[0., 2.]), &v(&[2., 0.]));
        assert!((s - 0.5).abs() < 1e-15 && (t - 0.5).abs() < 1e-15);
        // Parallel, offset by 1: any closest pair is at distance 1.
        let (a, b, p, q) = (v(&[0., 0.]), v(&[1., 0.]), v(&[0.5, 1.]), v(&[3., 1.]));
        let (s, t) = closest_parameters(&a, &b, &p, &q);
        let d = ((&a + (&b - &a) * s) - (&p + (&q - &p) * t)).norm();
        assert!((d - 1.0).abs() < 1e-15, "{d}");
        // Endpoint to interior.
        let (s, t) =
            closest_parameters(&v(&[0., 0.]), &v(&[1., 0.]), &v(&[2., -1.]), &v(&[2., 1.]));
        assert_eq!((s, t), (1.0, 0.5));
    }

    /// Distance from y to the line through a and b, measured directly.
    fn line_distance(y: &DVector<f64>, a: &DVector<f64>, b: &DVector<f64>) -> f64 {
        let u = b - a;
        let r = y - a;
        (u[0] * r[1] - u[1] * r[0]).abs() / u.norm()
    }

    #[test]
    fn the_linearisation_error_bound_holds_and_is_not_loose() {
        // A small deterministic generator (xorshift64*): uniform in [lo, hi).
        struct Uniform(u64);
        impl Uniform {
            fn gen_range(&mut self, r: std::ops::Range<f64>) -> f64 {
                self.0 ^= self.0 >> 12;
                self.0 ^= self.0 << 25;
                self.0 ^= self.0 >> 27;
                let u =
                    (self.0.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 11) as f64 / (1u64 << 53) as f64;
                r.start + (r.end - r.start) * u
            }
        }
        let mut rng = Uniform(0x9E37_79B9_7F4A_7C15);
        let mut worst: f64 = 0.0;
        for _ in 0..20000 {
            let length = rng.gen_range(0.15..1.0);
            let a = v(&[0.0, 0.0]);
            let b = v(&[length, 0.0]);
            let foot = rng.gen_range(0.2..0.8) * length;
            let d = rng.gen_range(0.02..0.3);
            let y = v(&[foot, d]);
            let delta = rng.gen_range(0.001..0.2) * length;
            let mut step = || {
                let (r, t): (f64, f64) = (rng.gen_range(0.0..1.0), rng.gen_range(0.0..6.3));
                v(&[delta * r.sqrt() * t.cos(), delta * r.sqrt() * t.sin()])
            };
            let (da, db, dy) = (step(), step(), step());
            // The piece's gradient at the start: n on y, −(1 − s) n on a, −s n on b.
            let s = foot / length;
            let n = v(&[0.0, 1.0]);
            let predicted = d + n.dot(&(&dy - &da * (1.0 - s) - &db * s));
            let actual = line_distance(&(&y + &dy), &(&a + &da), &(&b + &db));
            let bound = linearisation_error_bound(delta, d, length);
            assert!(
                predicted - actual <= bound + 1e-12,
                "error {} > bound {bound} (δ {delta}, d {d}, L {length})",
                predicted - actual
            );
            worst = worst.max((predicted - actual) / bound);
        }
        // Random steps come within a factor 2 of the bound: it is not vacuous.
        assert!(worst > 0.5, "largest error / bound {worst}");
    }

    #[test]
    fn rejects_bad_parameters() {
        assert!(Clearance::new(0.0, 0.2).is_err());
        assert!(Clearance::new(f64::NAN, 0.2).is_err());
        assert!(Clearance::new(0.05, 0.0).is_err());
        assert!(Clearance::new(0.05, 1.5).is_err());
        assert!(Clearance::new(0.05, 1.0).is_ok());
        assert!(Clearance::new(0.05, 0.2)
            .unwrap()
            .with_margin(-1e-3)
            .is_err());
    }
}
