//! The offset model (docs/conventions.md §1): each roller's tube corner is inset from its joint centre by a
//! fixed distance r along the interior angle bisector of its tube triangle.
//!
//! For a triangle with joint-to-joint sides L_ab, L_bc, L_ca and corner angles A, B, C
//! (law of cosines), the inset corners are P'_v = P_v + r·b̂_v with b̂_v the unit interior
//! bisector. Resolving P'_b − P'_a along and across side ab gives the tube side
//!
//! ℓ_ab = sqrt((L_ab − r cos(A/2) − r cos(B/2))² + r² (sin(A/2) − sin(B/2))²),
//!
//! and cyclically for bc, ca: ℓ = f(L; r), smooth while the triangle inequality holds
//! strictly and the inset corners do not cross. The rollers act on tube lengths
//! (ℓ̇ = Bᵀ ḋ), so joint lengths move as L̇ = (∂f/∂L)⁻¹ Bᵀ ḋ and the offset Jacobian is
//! J_r(x) = [R; A_fixed]⁻¹ [(∂f/∂L)⁻¹ Bᵀ; 0]. With r = 0, f is the identity and J_r = J.
//! ∂f/∂L is exact (forward-mode dual numbers), block-diagonal by triangle.

use std::ops::{Add, Div, Mul, Sub};

use nalgebra::{DMatrix, DVector, Matrix3, Vector3};

use crate::kinematics::Jacobian;
use crate::{ModelError, Result, Truss};

/// A value with its derivatives with respect to a triangle's three joint lengths.
#[derive(Debug, Clone, Copy)]
struct Dual {
    v: f64,
    d: [f64; 3],
}

impl Dual {
    fn constant(v: f64) -> Self {
        Self { v, d: [0.0; 3] }
    }
    fn variable(v: f64, k: usize) -> Self {
        let mut d = [0.0; 3];
        d[k] = 1.0;
        Self { v, d }
    }
    fn sqrt(self) -> Self {
        let s = self.v.sqrt();
        let k = 0.5 / s;
        Self {
            v: s,
            d: self.d.map(|x| x * k),
        }
    }
    fn scale(self, k: f64) -> Self {
        Self {
            v: self.v * k,
            d: self.d.map(|x| x * k),
        }
    }
}

impl Add for Dual {
    type Output = Dual;
    fn add(self, o: Dual) -> Dual {
        Dual {
            v: self.v + o.v,
            d: [self.d[0] + o.d[0], self.d[1] + o.d[1], self.d[2] + o.d[2]],
        }
    }
}
impl Sub for Dual {
    type Output = Dual;
    fn sub(self, o: Dual) -> Dual {
        self + o.scale(-1.0)
    }
}
impl Mul for Dual {
    type Output = Dual;
    fn mul(self, o: Dual) -> Dual {
        let mut d = [0.0; 3];
        for (k, dk) in d.iter_mut().enumerate() {
            *dk = self.d[k] * o.v + self.v * o.d[k];
        }
        Dual { v: self.v * o.v, d }
    }
}
impl Div for Dual {
    type Output = Dual;
    fn div(self, o: Dual) -> Dual {
        let mut d = [0.0; 3];
        for (k, dk) in d.iter_mut().enumerate() {
            *dk = (self.d[k] * o.v - self.v * o.d[k]) / (o.v * o.v);
        }
        Dual { v: self.v / o.v, d }
    }
}

/// Tube sides [ℓ_ab, ℓ_bc, ℓ_ca] of one triangle from joint sides [L_ab, L_bc, L_ca].
/// `None` when the joint triangle is degenerate or the inset corners cross.
fn tube_sides(l: [Dual; 3], r: f64) -> Option<[Dual; 3]> {
    let [lab, lbc, lca] = l;
    if lab.v + lbc.v <= lca.v || lbc.v + lca.v <= lab.v || lca.v + lab.v <= lbc.v {
        return None;
    }
    let one = Dual::constant(1.0);
    let two = Dual::constant(2.0);
    // Cosines of the corner angles at a, b, c (law of cosines).
    let cos_a = (lab * lab + lca * lca - lbc * lbc) / (two * lab * lca);
    let cos_b = (lab * lab + lbc * lbc - lca * lca) / (two * lab * lbc);
    let cos_c = (lbc * lbc + lca * lca - lab * lab) / (two * lbc * lca);
    let half = |c: Dual| (((one + c).scale(0.5)).sqrt(), ((one - c).scale(0.5)).sqrt());
    let (ca, sa) = half(cos_a);
    let (cb, sb) = half(cos_b);
    let (cc, sc) = half(cos_c);
    let side = |len: Dual, c1: Dual, s1: Dual, c2: Dual, s2: Dual| -> Option<Dual> {
        let along = len - (c1 + c2).scale(r);
        if along.v <= 0.0 {
            return None;
        }
        let across = (s1 - s2).scale(r);
        Some((along * along + across * across).sqrt())
    };
    Some([
        side(lab, ca, sa, cb, sb)?,
        side(lbc, cb, sb, cc, sc)?,
        side(lca, cc, sc, ca, sa)?,
    ])
}

fn check_r(r: f64) -> Result<()> {
    if !r.is_finite() || r < 0.0 {
        return Err(ModelError::BadLimit {
            name: "offset r".into(),
            value: r,
            reason: "must be finite and non-negative".into(),
        });
    }
    Ok(())
}

impl Truss {
    fn check_lengths(&self, lengths: &DVector<f64>, what: &str) -> Result<()> {
        if lengths.len() != self.num_edges() {
            return Err(ModelError::SizeMismatch {
                what: what.into(),
                expected: self.num_edges(),
                got: lengths.len(),
            });
        }
        if lengths.iter().any(|l| !l.is_finite()) {
            return Err(ModelError::NonFinite { what: what.into() });
        }
        Ok(())
    }

    /// Tube lengths ℓ = f(L; r) (N_L, m) for joint-to-joint lengths L and inset r (m).
    pub fn tube_lengths(&self, joint_lengths: &DVector<f64>, r: f64) -> Result<DVector<f64>> {
        Ok(self.tube_lengths_and_jacobian(joint_lengths, r)?.0)
    }

    /// ℓ = f(L; r) and the block-diagonal ∂f/∂L (N_L × N_L).
    pub fn tube_lengths_and_jacobian(
        &self,
        joint_lengths: &DVector<f64>,
        r: f64,
    ) -> Result<(DVector<f64>, DMatrix<f64>)> {
        check_r(r)?;
        self.check_lengths(joint_lengths, "joint lengths")?;
        let n = self.num_edges();
        let mut ell = DVector::zeros(n);
        let mut jac = DMatrix::zeros(n, n);
        for t in 0..self.num_triangles() {
            let l = [0, 1, 2].map(|k| Dual::variable(joint_lengths[3 * t + k], k));
            let s = tube_sides(l, r).ok_or(ModelError::OffsetInfeasible { triangle: t + 1, r })?;
            for a in 0..3 {
                ell[3 * t + a] = s[a].v;
                for b in 0..3 {
                    jac[(3 * t + a, 3 * t + b)] = s[a].d[b];
                }
            }
        }
        Ok((ell, jac))
    }

    /// Invert the offset map: joint lengths L with f(L; r) = ℓ, by Newton's method per
    /// triangle (converged to 1e-13 m or [`ModelError::OffsetInfeasible`]).
    pub fn joint_lengths_from_tubes(
        &self,
        tube_lengths: &DVector<f64>,
        r: f64,
    ) -> Result<DVector<f64>> {
        check_r(r)?;
        self.check_lengths(tube_lengths, "tube lengths")?;
        let mut out = DVector::zeros(self.num_edges());
        for t in 0..self.num_triangles() {
            let target = Vector3::new(
                tube_lengths[3 * t],
                tube_lengths[3 * t + 1],
                tube_lengths[3 * t + 2],
            );
            // Equilateral guess: ℓ = L − √3 r.
            let mut l = target.add_scalar(3f64.sqrt() * r);
            let mut converged = false;
            for _ in 0..50 {
                let duals = [0, 1, 2].map(|k| Dual::variable(l[k], k));
                let s = tube_sides(duals, r)
                    .ok_or(ModelError::OffsetInfeasible { triangle: t + 1, r })?;
                let res = Vector3::new(s[0].v, s[1].v, s[2].v) - target;
                if res.amax() < 1e-13 {
                    converged = true;
                    break;
                }
                let j = Matrix3::from_fn(|a, b| s[a].d[b]);
                let step = j
                    .lu()
                    .solve(&res)
                    .ok_or(ModelError::OffsetInfeasible { triangle: t + 1, r })?;
                l -= step;
            }
            if !converged {
                return Err(ModelError::OffsetInfeasible { triangle: t + 1, r });
            }
            out.rows_mut(3 * t, 3).copy_from(&l);
        }
        Ok(out)
    }

    /// Offset-model Jacobian J_r(x) = [R; A_fixed]⁻¹ [(∂f/∂L)⁻¹ Bᵀ; 0] (D·N × active rollers):
    /// joint velocity per roller velocity when rollers act on the inset tube corners.
    pub fn offset_jacobian(&self, x: &DVector<f64>, r: f64) -> Result<Jacobian> {
        let lengths = self.edge_lengths(x)?;
        let (_, dfdl) = self.tube_lengths_and_jacobian(&lengths, r)?;
        if let Some(t) = (0..self.num_triangles())
            .find(|&t| dfdl.view((3 * t, 3 * t), (3, 3)).determinant().abs() < 1e-12)
        {
            return Err(ModelError::OffsetInfeasible { triangle: t + 1, r });
        }
        let top = dfdl
            .lu()
            .solve(&self.roller_matrix)
            .ok_or(ModelError::OffsetInfeasible { triangle: 1, r })?;
        let rm = self.rigidity_matrix(x)?;
        self.jacobian_with(&rm, &top)
    }
}

#[cfg(test)]
mod tests {

    #[test]
    fn equilateral_inset_is_sqrt3_r() {
        let t = crate::testbed_2d();
        let ell = t.tube_lengths(t.nominal_lengths(), 0.05).unwrap();
        for v in ell.iter() {
            assert!((v - (1.0 - 3f64.sqrt() * 0.05)).abs() < 1e-12);
        }
    }
}
