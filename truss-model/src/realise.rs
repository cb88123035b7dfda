//! Realisation: joint positions whose edge lengths equal a given length vector, found by
//! Newton's method with continuation, the fixed coordinates held (SPEC §3, §6).
//!
//! Solves F(x) = [L(x) − L*; A_fixed (x − x_start)] = 0 with the Jacobian [R(x); A_fixed],
//! moving the length target from L(x_start) to L* in as few continuation steps as converge
//! (halving on failure). A half-converged pose is never returned.

use nalgebra::DVector;

use crate::{ModelError, Result, Truss};

/// Tolerances of [`Truss::realise_with`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RealiseOptions {
    /// Convergence: max |L(x) − L*| below this (m). Default 1e-11.
    pub tol: f64,
    /// Newton iterations per continuation step. Default 20.
    pub max_iter: usize,
    /// Times a continuation step may be halved. Default 10.
    pub max_halvings: usize,
}

impl Default for RealiseOptions {
    fn default() -> Self {
        Self {
            tol: 1e-11,
            max_iter: 20,
            max_halvings: 10,
        }
    }
}

impl Truss {
    /// Joint positions with edge lengths `lengths` (N_L, m), starting from pose `start`
    /// (whose fixed coordinates are kept). Default [`RealiseOptions`].
    pub fn realise(&self, lengths: &DVector<f64>, start: &DVector<f64>) -> Result<DVector<f64>> {
        self.realise_with(lengths, start, &RealiseOptions::default())
    }

    /// [`Truss::realise`] with explicit options.
    pub fn realise_with(
        &self,
        lengths: &DVector<f64>,
        start: &DVector<f64>,
        opts: &RealiseOptions,
    ) -> Result<DVector<f64>> {
        self.check_pose(start)?;
        if lengths.len() != self.num_edges() {
            return Err(ModelError::SizeMismatch {
                what: "lengths".into(),
                expected: self.num_edges(),
                got: lengths.len(),
            });
        }
        if let Some(e) = lengths.iter().position(|l| !l.is_finite() || *l <= 0.0) {
            return Err(ModelError::NoRealisation {
                reason: format!("edge {} has length {}", e + 1, lengths[e]),
            });
        }
        for t in 0..self.num_triangles() {
            let (a, b, c) = (lengths[3 * t], lengths[3 * t + 1], lengths[3 * t + 2]);
            if a + b <= c || b + c <= a || c + a <= b {
                return Err(ModelError::NoRealisation {
                    reason: format!(
                        "triangle T{} violates the triangle inequality ({a:.4}, {b:.4}, {c:.4} m)",
                        t + 1
                    ),
                });
            }
        }
        let l_start = self.edge_lengths(start)?;
        let mut x = start.clone();
        let mut s: f64 = 0.0;
        let mut step: f64 = 1.0;
        let mut halvings = 0;
        while s < 1.0 {
            let next = (s + step).min(1.0);
            let goal = &l_start + (lengths - &l_start) * next;
            match self.newton(&goal, &x, start, opts) {
                Some(y) => {
                    x = y;
                    s = next;
                    step = (step * 2.0).min(1.0 - s).max(f64::EPSILON);
                }
                None => {
                    halvings += 1;
                    if halvings > opts.max_halvings {
                        return Err(ModelError::NoRealisation {
                            reason: format!(
                                "Newton did not converge (continuation stalled at {:.0}%)",
                                100.0 * s
                            ),
                        });
                    }
                    step *= 0.5;
                }
            }
        }
        Ok(x)
    }

    /// Newton iterations towards `goal` from `x0`; `None` unless converged.
    fn newton(
        &self,
        goal: &DVector<f64>,
        x0: &DVector<f64>,
        anchor: &DVector<f64>,
        opts: &RealiseOptions,
    ) -> Option<DVector<f64>> {
        let n = self.num_coords();
        let m = self.num_edges();
        let mut x = x0.clone();
        for _ in 0..=opts.max_iter {
            let l = self.edge_lengths(&x).ok()?;
            let mut f = DVector::zeros(m + self.fixed().len());
            f.rows_mut(0, m).copy_from(&(&l - goal));
            for (k, fc) in self.fixed().iter().enumerate() {
                let i = self.coord(fc.vertex, fc.axis);
                f[m + k] = x[i] - anchor[i];
            }
            if f.amax() < opts.tol {
                return Some(x);
            }
            let r = self.rigidity_matrix(&x).ok()?;
            let k = self.constraint_matrix(&r);
            let dx = if k.nrows() == n {
                k.lu().solve(&f)?
            } else {
                k.svd(true, true).solve(&f, 1e-12).ok()?
            };
            if !dx.iter().all(|v| v.is_finite()) {
                return None;
            }
            x -= dx;
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn realises_the_nominal_lengths_from_a_perturbed_start() {
        let t = crate::testbed_2d();
        let mut start = t.nominal_pose().clone();
        start[10] += 0.05;
        start[11] -= 0.03;
        let x = t.realise(t.nominal_lengths(), &start).unwrap();
        let l = t.edge_lengths(&x).unwrap();
        assert!((l - t.nominal_lengths()).amax() < 1e-10);
        for f in t.fixed() {
            let i = t.coord(f.vertex, f.axis);
            assert_eq!(x[i], start[i]);
        }
    }

    #[test]
    fn triangle_inequality_violation_is_a_typed_error() {
        let t = crate::testbed_2d();
        let mut l = t.nominal_lengths().clone();
        l[0] = 2.5;
        let e = t.realise(&l, t.nominal_pose()).unwrap_err();
        assert!(matches!(e, ModelError::NoRealisation { .. }));
    }
}
