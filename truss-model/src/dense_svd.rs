//! A dense singular value decomposition that reuses its storage: nalgebra 0.34.2's
//! `SVD::new(m.clone(), true, true)` operation for operation, so its singular values, U and
//! Vᵀ equal nalgebra's bit for bit (in nalgebra's final, descending order), without
//! nalgebra's allocations (the consumed copy of the matrix, the bidiagonal's vectors and work
//! space, U, Vᵀ, the sorting buffer and the permutation sequence).
//!
//! The operations mirrored (nalgebra `src/linalg/{svd.rs, bidiagonal.rs, householder.rs,
//! givens.rs, permutation_sequence.rs, symmetric_eigen.rs}`, `src/geometry/reflection.rs`,
//! `src/base/{blas.rs, blas_uninit.rs, norm.rs}`), for a dynamically sized `f64` matrix:
//! - the matrix is divided by its largest |entry| (`camax`, a left fold keeping the
//!   accumulator when it is `>=`), unless that is zero;
//! - Householder bidiagonalisation, upper when nrows ≥ ncols, lower otherwise; reflection
//!   axes normalised twice (by √factor, then by their norm); dot products with nalgebra's
//!   eight-accumulator unrolled summation (`dotx`: `res += acc0 + acc4; … res += acc3 +
//!   acc7;` then the tail in order), matrix × vector products column by column (`gemv`,
//!   `y = 1·a·x_j + 1·y`) and rank-one updates column by column (`ger`,
//!   `y = (α·x_j)·w·1 + sign·y`); none of them reaches `matrixmultiply` (the only matrix
//!   product, `mul_to` into a one-column work vector, has one output column, below gemm's
//!   `SMALL_DIM` threshold, so nalgebra takes its gemv loop);
//! - U and Vᵀ assembled from the reflections in reverse order, skipping zero axes;
//! - implicit-shift QR sweeps with the Wilkinson shift, Givens rotations (`cancel_x`,
//!   `cancel_y`), the explicit 2 × 2 upper-triangular SVD (Qiao–Wang, with `hypot`) and the
//!   subproblem delimitation with eps = 5·f64::EPSILON and no iteration limit;
//! - the values multiplied back by the scale, made non-negative (negating U's column), then
//!   sorted descending with the same `sort_unstable_by` on the same `(value, index)` pairs and
//!   U's columns and Vᵀ's rows permuted by nalgebra's cycle-following transpositions.
//!
//! Where nalgebra fails this returns an error instead:
//! - an empty matrix (nalgebra asserts);
//! - a NaN or infinite entry when min(nrows, ncols) ≥ 2: the NaN enters the bidiagonal and
//!   nalgebra's unbounded QR sweeps (`SVD::new` passes `max_niter = 0`) never converge, or
//!   its sort panics on a NaN singular value (observed: 2 × 2 panics, 3 × 3, 9 × 12 and
//!   12 × 9 hang). With a single singular value (one row or one column) there is no sweep
//!   and no comparison, and nalgebra returns a NaN value: so does this, bit for bit;
//! - a NaN among two or more singular values from finite entries (not seen; nalgebra's sort
//!   would panic).
//!
//! Like nalgebra it does not bound the number of QR sweeps otherwise.

use std::cmp::Ordering;

use nalgebra::{DMatrix, DVector};
use thiserror::Error;

/// Why [`DenseSvd::compute`] failed (the cases where nalgebra's `SVD::new` panics).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum DenseSvdError {
    /// The matrix has no entries.
    #[error("cannot compute the SVD of an empty matrix")]
    Empty,
    /// An entry is NaN or infinite and the matrix has at least two singular values (nalgebra
    /// never returns there: its QR sweeps do not converge or its sort panics).
    #[error("the matrix has a NaN or infinite entry")]
    NonFinite,
    /// A singular value is NaN (nalgebra's sort panics on it).
    #[error("a singular value is NaN")]
    NanSingularValue,
}

/// The SVD M = U Σ Vᵀ of a dense matrix, in reusable storage (module documentation): the
/// same values, U and Vᵀ as nalgebra's `SVD::new(m.clone(), true, true)` bit for bit. Once
/// the storage has held an m × n decomposition, decomposing m × n matrices allocates nothing.
#[derive(Debug, Clone, Default)]
pub struct DenseSvd {
    /// The scaled matrix, overwritten by the bidiagonalisation (reflection axes).
    uv: DMatrix<f64>,
    /// The bidiagonal's diagonal and off-diagonal as computed (signed).
    diag_raw: Vec<f64>,
    off_raw: Vec<f64>,
    /// The moduli of those, iterated on by the QR sweeps.
    off_diagonal: Vec<f64>,
    /// Packed row axis (ncols) and the row reflections' work vectors (nrows, min).
    axis_packed: Vec<f64>,
    work: Vec<f64>,
    work_v: Vec<f64>,
    /// Sorting buffer and the permutation's transpositions.
    sorted: Vec<(f64, usize)>,
    swaps: Vec<(usize, usize)>,
    /// The results.
    singular_values: DVector<f64>,
    u: DMatrix<f64>,
    v_t: DMatrix<f64>,
}

/// The relative tolerance nalgebra's `SVD::new` passes: `f64::default_epsilon() * 5`.
const EPS: f64 = f64::EPSILON * 5.0;

/// simba's `to_exp` for a real: (|x|, ±1) with sign +1 for x ≥ 0.
#[inline(always)]
fn to_exp(x: f64) -> (f64, f64) {
    if x >= 0.0 {
        (x, 1.0)
    } else {
        (-x, -1.0)
    }
}

/// nalgebra's `dotx` for dynamically sized vectors of length `n`: eight accumulators over
/// blocks of eight, combined `res += acc0 + acc4; res += acc1 + acc5; …`, then the tail.
#[inline(always)]
fn dot(n: usize, a: impl Fn(usize) -> f64, b: impl Fn(usize) -> f64) -> f64 {
    let mut res = 0.0;
    let mut acc0 = 0.0;
    let mut acc1 = 0.0;
    let mut acc2 = 0.0;
    let mut acc3 = 0.0;
    let mut acc4 = 0.0;
    let mut acc5 = 0.0;
    let mut acc6 = 0.0;
    let mut acc7 = 0.0;
    let mut i = 0;
    while n - i >= 8 {
        acc0 += a(i) * b(i);
        acc1 += a(i + 1) * b(i + 1);
        acc2 += a(i + 2) * b(i + 2);
        acc3 += a(i + 3) * b(i + 3);
        acc4 += a(i + 4) * b(i + 4);
        acc5 += a(i + 5) * b(i + 5);
        acc6 += a(i + 6) * b(i + 6);
        acc7 += a(i + 7) * b(i + 7);
        i += 8;
    }
    res += acc0 + acc4;
    res += acc1 + acc5;
    res += acc2 + acc6;
    res += acc3 + acc7;
    for k in i..n {
        res += a(k) * b(k);
    }
    res
}

/// nalgebra's `norm_squared` of a contiguous vector: `0 + dotc(v, v)`.
#[inline(always)]
fn norm_squared(v: &[f64]) -> f64 {
    let mut res = 0.0;
    res += dot(v.len(), |i| v[i], |i| v[i]);
    res
}

/// nalgebra's `householder::reflection_axis_mut` on a contiguous vector.
fn reflection_axis_mut(column: &mut [f64]) -> (f64, bool) {
    let reflection_sq_norm = norm_squared(column);
    let reflection_norm = reflection_sq_norm.sqrt();
    let Some(first) = column.first_mut() else {
        // Unreachable for the axes the bidiagonalisation builds (never empty).
        return (0.0, false);
    };
    let (modulus, sign) = to_exp(*first);
    let signed_norm = sign * reflection_norm;
    let factor = (reflection_sq_norm + modulus * reflection_norm) * 2.0;
    *first += signed_norm;

    if factor != 0.0 {
        let f = factor.sqrt();
        for e in column.iter_mut() {
            *e /= f;
        }
        // normalize_mut: n = sqrt(norm_squared); unscale by n.
        let n = norm_squared(column).sqrt();
        for e in column.iter_mut() {
            *e /= n;
        }
        (-signed_norm, true)
    } else {
        (signed_norm, false)
    }
}

/// nalgebra's `axcpy` y ← a·x·c + b·y on one entry (`array_axcpy`, or `array_axc` when
/// b = 0).
#[inline(always)]
fn axcpy(y: &mut f64, a: f64, x: f64, c: f64, b: f64) {
    if b != 0.0 {
        *y = a * x * c + b * *y;
    } else {
        *y = a * x * c;
    }
}

/// `Reflection::reflect_with_sign` (bias 0) of the block rows `r0..r1`, columns `c0..c1` of
/// the column-major `buf` (leading dimension `ld`) by the unit `axis` (length `r1 − r0`).
#[allow(clippy::too_many_arguments)]
fn reflect_with_sign(
    buf: &mut [f64],
    ld: usize,
    r0: usize,
    r1: usize,
    c0: usize,
    c1: usize,
    axis: &[f64],
    sign: f64,
) {
    let len = r1 - r0;
    for j in c0..c1 {
        let col = &mut buf[j * ld + r0..j * ld + r1];
        let m_two = sign * -2.0;
        let factor = (dot(len, |i| axis[i], |i| col[i]) - 0.0) * m_two;
        for (k, y) in col.iter_mut().enumerate() {
            axcpy(y, factor, axis[k], 1.0, sign);
        }
    }
}

/// `Reflection::reflect_rows_with_sign` (bias 0) of the block rows `r0..r1`, columns
/// `c0..c1` of the column-major `buf` (leading dimension `ld`) by the unit `axis` (length
/// `c1 − c0`), with `work` (length `r1 − r0`): `work = lhs·axis` (gemv), then
/// `lhs = −2·sign·work·axisᵀ + sign·lhs` (ger).
#[allow(clippy::too_many_arguments)]
fn reflect_rows_with_sign(
    buf: &mut [f64],
    ld: usize,
    r0: usize,
    r1: usize,
    c0: usize,
    c1: usize,
    axis: &[f64],
    work: &mut [f64],
    sign: f64,
) {
    let nrows = r1 - r0;
    let ncols = c1 - c0;
    // lhs.mul_to(axis, work): gemm with one output column → gemv_uninit.
    if ncols == 0 {
        for w in work.iter_mut().take(nrows) {
            *w = 0.0;
        }
    } else {
        for j in 0..ncols {
            let col = &buf[(c0 + j) * ld + r0..(c0 + j) * ld + r1];
            let val = axis[j];
            let beta = if j == 0 { 0.0 } else { 1.0 };
            for (w, &x) in work.iter_mut().zip(col.iter()) {
                axcpy(w, 1.0, x, val, beta);
            }
        }
    }
    // gerc(m_two, work, axis, sign).
    let m_two = sign * -2.0;
    for j in 0..ncols {
        let a = m_two * axis[j];
        let col = &mut buf[(c0 + j) * ld + r0..(c0 + j) * ld + r1];
        for (y, &w) in col.iter_mut().zip(work.iter()) {
            axcpy(y, a, w, 1.0, sign);
        }
    }
}

/// A Givens rotation (c, s) as nalgebra's `GivensRotation<f64>`.
#[derive(Debug, Clone, Copy)]
struct Givens {
    c: f64,
    s: f64,
}

impl Givens {
    const IDENTITY: Givens = Givens { c: 1.0, s: 0.0 };

    fn inverse(self) -> Self {
        Givens {
            c: self.c,
            s: -self.s,
        }
    }

    /// `GivensRotation::new` (`try_new` with eps 0, identity and 0 on failure).
    fn new(c: f64, s: f64) -> (Self, f64) {
        let (mod0, sign0) = to_exp(c);
        let denom = (mod0 * mod0 + s * s).sqrt();
        if denom > 0.0 {
            let norm = sign0 * denom;
            let c = mod0 / denom;
            let s = s / norm;
            (Givens { c, s }, norm)
        } else {
            (Self::IDENTITY, 0.0)
        }
    }

    /// `GivensRotation::cancel_y`.
    fn cancel_y(v0: f64, v1: f64) -> Option<(Self, f64)> {
        if v1 != 0.0 {
            let (mod0, sign0) = to_exp(v0);
            let denom = (mod0 * mod0 + v1 * v1).sqrt();
            let c = mod0 / denom;
            let s = -v1 / (sign0 * denom);
            let r = sign0 * denom;
            Some((Givens { c, s }, r))
        } else {
            None
        }
    }

    /// `GivensRotation::cancel_x`.
    fn cancel_x(v0: f64, v1: f64) -> Option<(Self, f64)> {
        if v0 != 0.0 {
            let (mod1, sign1) = to_exp(v1);
            let denom = (mod1 * mod1 + v0 * v0).sqrt();
            let c = mod1 / denom;
            let s = (v0 * sign1) / denom;
            let r = sign1 * denom;
            Some((Givens { c, s }, r))
        } else {
            None
        }
    }

    /// `rotate` on rows `r1`, `r2` of the column-major `buf` (ld rows, `ncols` columns).
    fn rotate(self, buf: &mut [f64], ld: usize, ncols: usize, r1: usize, r2: usize) {
        for j in 0..ncols {
            let a = buf[j * ld + r1];
            let b = buf[j * ld + r2];
            buf[j * ld + r1] = a * self.c - self.s * b;
            buf[j * ld + r2] = self.s * a + b * self.c;
        }
    }

    /// `rotate_rows` on columns `c1`, `c2` of the column-major `buf` (`nrows` rows).
    fn rotate_rows(self, buf: &mut [f64], nrows: usize, c1: usize, c2: usize) {
        for j in 0..nrows {
            let a = buf[c1 * nrows + j];
            let b = buf[c2 * nrows + j];
            buf[c1 * nrows + j] = a * self.c + self.s * b;
            buf[c2 * nrows + j] = -self.s * a + b * self.c;
        }
    }
}

/// nalgebra's `symmetric_eigen::wilkinson_shift`.
fn wilkinson_shift(tmm: f64, tnn: f64, tmn: f64) -> f64 {
    let sq_tmn = tmn * tmn;
    if sq_tmn != 0.0 {
        let d = (tmm - tnn) * 0.5;
        tnn - sq_tmn / (d + d.signum() * (d * d + sq_tmn).sqrt())
    } else {
        tnn
    }
}

/// nalgebra's `compute_2x2_uptrig_svd` with both rotations computed: (u, (σ1, σ2), v_t).
fn compute_2x2_uptrig_svd(m11: f64, m12: f64, m22: f64) -> (Givens, (f64, f64), Givens) {
    let two = 2.0;
    let half = 0.5;
    let denom = (m11 + m22).hypot(m12) + (m11 - m22).hypot(m12);
    let mut v1 = m11 * m22 * two / denom;
    let mut v2 = half * denom;

    let (csv, sgn_v) = Givens::new(m11 * m12, v1 * v1 - m11 * m11);
    v1 *= sgn_v;
    v2 *= sgn_v;
    let cu = (m11 * csv.c + m12 * csv.s) / v1;
    let su = (m22 * csv.s) / v1;
    let (csu, sgn_u) = Givens::new(cu, su);
    v1 *= sgn_u;
    v2 *= sgn_u;
    (csu, (v1, v2), csv)
}

/// The U, Vᵀ and bidiagonal being iterated on by the QR sweeps.
struct Sweep<'a> {
    diagonal: &'a mut [f64],
    off_diagonal: &'a mut [f64],
    u: &'a mut [f64],
    v_t: &'a mut [f64],
    nrows: usize,
    ncols: usize,
    dim: usize,
    upper: bool,
}

impl Sweep<'_> {
    /// `rot.rotate(&mut v_t.fixed_rows_with_step_mut::<2>(r1, r2 − r1 − 1))`.
    fn rotate_v_t(&mut self, rot: Givens, r1: usize, r2: usize) {
        rot.rotate(self.v_t, self.dim, self.ncols, r1, r2);
    }

    /// `rot.rotate_rows(&mut u.fixed_columns_with_step_mut::<2>(c1, c2 − c1 − 1))`.
    fn rotate_rows_u(&mut self, rot: Givens, c1: usize, c2: usize) {
        rot.rotate_rows(self.u, self.nrows, c1, c2);
    }

    fn delimit_subproblem(&mut self, end: usize) -> (usize, usize) {
        let mut n = end;

        while n > 0 {
            let m = n - 1;

            if self.off_diagonal[m] == 0.0
                || self.off_diagonal[m].abs()
                    <= EPS * (self.diagonal[n].abs() + self.diagonal[m].abs())
            {
                self.off_diagonal[m] = 0.0;
            } else if self.diagonal[m].abs() <= EPS {
                self.diagonal[m] = 0.0;
                self.cancel_horizontal_off_diagonal_elt(m, m + 1);

                if m != 0 {
                    self.cancel_vertical_off_diagonal_elt(m - 1);
                }
            } else if self.diagonal[n].abs() <= EPS {
                self.diagonal[n] = 0.0;
                self.cancel_vertical_off_diagonal_elt(m);
            } else {
                break;
            }

            n -= 1;
        }

        if n == 0 {
            return (0, 0);
        }

        let mut new_start = n - 1;
        while new_start > 0 {
            let m = new_start - 1;

            if self.off_diagonal[m].abs()
                <= EPS * (self.diagonal[new_start].abs() + self.diagonal[m].abs())
            {
                self.off_diagonal[m] = 0.0;
                break;
            } else if self.diagonal[m].abs() <= EPS {
                self.diagonal[m] = 0.0;
                self.cancel_horizontal_off_diagonal_elt(m, n);

                if m != 0 {
                    self.cancel_vertical_off_diagonal_elt(m - 1);
                }
                break;
            }

            new_start -= 1;
        }

        (new_start, n)
    }

    fn cancel_horizontal_off_diagonal_elt(&mut self, i: usize, end: usize) {
        let mut v = (self.off_diagonal[i], self.diagonal[i + 1]);
        self.off_diagonal[i] = 0.0;

        for k in i..end {
            match Givens::cancel_x(v.0, v.1) {
                Some((rot, norm)) => {
                    self.diagonal[k + 1] = norm;

                    if self.upper {
                        self.rotate_rows_u(rot.inverse(), i, k + 1);
                    } else {
                        self.rotate_v_t(rot, i, k + 1);
                    }

                    if k + 1 != end {
                        v.0 = -rot.s * self.off_diagonal[k + 1];
                        v.1 = self.diagonal[k + 2];
                        self.off_diagonal[k + 1] *= rot.c;
                    }
                }
                None => break,
            }
        }
    }

    fn cancel_vertical_off_diagonal_elt(&mut self, i: usize) {
        let mut v = (self.diagonal[i], self.off_diagonal[i]);
        self.off_diagonal[i] = 0.0;

        for k in (0..i + 1).rev() {
            match Givens::cancel_y(v.0, v.1) {
                Some((rot, norm)) => {
                    self.diagonal[k] = norm;

                    if self.upper {
                        self.rotate_v_t(rot, k, i + 1);
                    } else {
                        self.rotate_rows_u(rot.inverse(), k, i + 1);
                    }

                    if k > 0 {
                        v.0 = self.diagonal[k - 1];
                        v.1 = rot.s * self.off_diagonal[k - 1];
                        self.off_diagonal[k - 1] *= rot.c;
                    }
                }
                None => break,
            }
        }
    }

    /// The implicit-shift QR iteration of `SVD::try_new_unordered` (max_niter = 0).
    fn iterate(&mut self) {
        let dim = self.dim;
        let upper = self.upper;
        let (mut start, mut end) = self.delimit_subproblem(dim - 1);

        while end != start {
            let subdim = end - start + 1;

            #[allow(clippy::comparison_chain)]
            if subdim > 2 {
                let m = end - 1;
                let n = end;

                let mut vec;
                {
                    let dm = self.diagonal[m];
                    let dn = self.diagonal[n];
                    let fm = self.off_diagonal[m];

                    let tmm = dm * dm + self.off_diagonal[m - 1] * self.off_diagonal[m - 1];
                    let tmn = dm * fm;
                    let tnn = dn * dn + fm * fm;

                    let shift = wilkinson_shift(tmm, tnn, tmn);

                    vec = (
                        self.diagonal[start] * self.diagonal[start] - shift,
                        self.diagonal[start] * self.off_diagonal[start],
                    );
                }

                for k in start..n {
                    let m12 = if k == n - 1 {
                        0.0
                    } else {
                        self.off_diagonal[k + 1]
                    };

                    // Matrix2x3::new(d_k, f_k, 0, 0, d_{k+1}, m12), row-major arguments.
                    let mut subm = [
                        [self.diagonal[k], self.off_diagonal[k], 0.0],
                        [0.0, self.diagonal[k + 1], m12],
                    ];

                    match Givens::cancel_y(vec.0, vec.1) {
                        Some((rot1, norm1)) => {
                            // rot1.inverse().rotate_rows(subm columns 0, 1).
                            let r = rot1.inverse();
                            for row in subm.iter_mut() {
                                let a = row[0];
                                let b = row[1];
                                row[0] = a * r.c + r.s * b;
                                row[1] = -r.s * a + b * r.c;
                            }

                            if k > start {
                                self.off_diagonal[k - 1] = norm1;
                            }

                            let (rot2, norm2) = Givens::cancel_y(subm[0][0], subm[1][0])
                                .unwrap_or((Givens::IDENTITY, subm[0][0]));

                            // rot2.rotate(subm columns 1, 2).
                            for j in [1usize, 2] {
                                let a = subm[0][j];
                                let b = subm[1][j];
                                subm[0][j] = a * rot2.c - rot2.s * b;
                                subm[1][j] = rot2.s * a + b * rot2.c;
                            }

                            subm[0][0] = norm2;

                            if upper {
                                self.rotate_v_t(rot1, k, k + 1);
                            } else {
                                self.rotate_v_t(rot2, k, k + 1);
                            }

                            if upper {
                                self.rotate_rows_u(rot2.inverse(), k, k + 1);
                            } else {
                                self.rotate_rows_u(rot1.inverse(), k, k + 1);
                            }

                            self.diagonal[k] = subm[0][0];
                            self.diagonal[k + 1] = subm[1][1];
                            self.off_diagonal[k] = subm[0][1];

                            if k != n - 1 {
                                self.off_diagonal[k + 1] = subm[1][2];
                            }

                            vec.0 = subm[0][1];
                            vec.1 = subm[0][2];
                        }
                        None => break,
                    }
                }
            } else if subdim == 2 {
                let (u2, s, v2) = compute_2x2_uptrig_svd(
                    self.diagonal[start],
                    self.off_diagonal[start],
                    self.diagonal[start + 1],
                );

                self.diagonal[start] = s.0;
                self.diagonal[start + 1] = s.1;
                self.off_diagonal[start] = 0.0;

                let rot = if upper { u2 } else { v2 };
                self.rotate_rows_u(rot, start, start + 1);

                let rot = if upper { v2 } else { u2 };
                self.rotate_v_t(rot.inverse(), start, start + 1);

                end -= 1;
            }

            let sub = self.delimit_subproblem(end);
            start = sub.0;
            end = sub.1;
        }
    }
}

/// Resize a matrix to `nrows × ncols` (reallocating only when the shape differs) and set it
/// to the rectangular identity.
fn set_identity(m: &mut DMatrix<f64>, nrows: usize, ncols: usize) {
    if m.shape() != (nrows, ncols) {
        *m = DMatrix::zeros(nrows, ncols);
    } else {
        m.fill(0.0);
    }
    for i in 0..nrows.min(ncols) {
        m[(i, i)] = 1.0;
    }
}

impl DenseSvd {
    /// An empty workspace (the same as [`Default::default`]).
    pub fn new() -> Self {
        Self::default()
    }

    /// The singular values, descending (nalgebra's sorted order).
    pub fn singular_values(&self) -> &DVector<f64> {
        &self.singular_values
    }

    /// The left singular vectors U (nrows × min(nrows, ncols)), columns matching the values.
    pub fn u(&self) -> &DMatrix<f64> {
        &self.u
    }

    /// Vᵀ (min(nrows, ncols) × ncols), rows matching the values.
    pub fn v_t(&self) -> &DMatrix<f64> {
        &self.v_t
    }

    /// Decompose `matrix` into this workspace's storage: afterwards [`Self::singular_values`],
    /// [`Self::u`] and [`Self::v_t`] equal nalgebra's
    /// `SVD::new(matrix.clone(), true, true)` bit for bit. Allocates only when the shape
    /// differs from the previous call's. On an error the results are unspecified.
    pub fn compute(&mut self, matrix: &DMatrix<f64>) -> Result<(), DenseSvdError> {
        let (nrows, ncols) = matrix.shape();
        if nrows == 0 || ncols == 0 {
            return Err(DenseSvdError::Empty);
        }
        let dim = nrows.min(ncols);
        if dim >= 2 && matrix.iter().any(|v| !v.is_finite()) {
            return Err(DenseSvdError::NonFinite);
        }

        // The consumed copy.
        if self.uv.shape() != (nrows, ncols) {
            self.uv = DMatrix::zeros(nrows, ncols);
        }
        self.uv.copy_from(matrix);

        // camax: fold from |m_0| keeping the accumulator when it is >= |m_i|.
        let m_amax = {
            let s = self.uv.as_slice();
            let mut acc = s[0].abs();
            for &e in &s[1..] {
                let b = e.abs();
                acc = if acc >= b { acc } else { b };
            }
            acc
        };
        if m_amax != 0.0 {
            for e in self.uv.iter_mut() {
                *e /= m_amax;
            }
        }

        self.bidiagonalize(nrows, ncols, dim);
        let upper = nrows >= ncols;
        self.assemble_u(nrows, dim, upper);
        self.assemble_v_t(ncols, dim, upper);

        if self.singular_values.len() != dim {
            self.singular_values = DVector::zeros(dim);
        }
        for (d, &raw) in self.singular_values.iter_mut().zip(self.diag_raw.iter()) {
            *d = raw.abs();
        }
        self.off_diagonal.clear();
        self.off_diagonal
            .extend(self.off_raw.iter().map(|e| e.abs()));

        {
            let mut sweep = Sweep {
                diagonal: self.singular_values.as_mut_slice(),
                off_diagonal: &mut self.off_diagonal,
                u: self.u.as_mut_slice(),
                v_t: self.v_t.as_mut_slice(),
                nrows,
                ncols,
                dim,
                upper,
            };
            sweep.iterate();
        }

        for d in self.singular_values.iter_mut() {
            *d *= m_amax;
        }

        for i in 0..dim {
            let sval = self.singular_values[i];
            if sval < 0.0 {
                self.singular_values[i] = -sval;
                for e in self.u.column_mut(i).iter_mut() {
                    *e = -*e;
                }
            }
        }

        self.sort_by_singular_values()
    }

    /// `Bidiagonal::new` on `self.uv`: the signed diagonal and off-diagonal into `diag_raw`,
    /// `off_raw`, the reflection axes left in `uv`.
    fn bidiagonalize(&mut self, nrows: usize, ncols: usize, dim: usize) {
        self.diag_raw.clear();
        self.diag_raw.resize(dim, 0.0);
        self.off_raw.clear();
        self.off_raw.resize(dim - 1, 0.0);
        self.axis_packed.clear();
        self.axis_packed.resize(ncols, 0.0);
        self.work.clear();
        self.work.resize(nrows, 0.0);

        if nrows >= ncols {
            for ite in 0..dim - 1 {
                self.diag_raw[ite] = self.clear_column(ite, 0);
                self.off_raw[ite] = self.clear_row(ite, 1);
            }
            self.diag_raw[dim - 1] = self.clear_column(dim - 1, 0);
        } else {
            for ite in 0..dim - 1 {
                self.diag_raw[ite] = self.clear_row(ite, 0);
                self.off_raw[ite] = self.clear_column(ite, 1);
            }
            self.diag_raw[dim - 1] = self.clear_row(dim - 1, 0);
        }
    }

    /// `householder::clear_column_unchecked(uv, icol, shift, None)`.
    fn clear_column(&mut self, icol: usize, shift: usize) -> f64 {
        let (nrows, ncols) = self.uv.shape();
        let (left, right) = self.uv.as_mut_slice().split_at_mut((icol + 1) * nrows);
        let axis = &mut left[icol * nrows + icol + shift..];

        let (reflection_norm, not_zero) = reflection_axis_mut(axis);

        if not_zero {
            let sign = reflection_norm.signum();
            reflect_with_sign(
                right,
                nrows,
                icol + shift,
                nrows,
                0,
                ncols - icol - 1,
                axis,
                sign,
            );
        }

        reflection_norm
    }

    /// `householder::clear_row_unchecked(uv, axis_packed, work, irow, shift)`.
    fn clear_row(&mut self, irow: usize, shift: usize) -> f64 {
        let (nrows, ncols) = self.uv.shape();
        let axis = &mut self.axis_packed[irow + shift..ncols];
        for (k, a) in axis.iter_mut().enumerate() {
            *a = self.uv[(irow, irow + shift + k)];
        }

        let (reflection_norm, not_zero) = reflection_axis_mut(axis);

        if not_zero {
            reflect_rows_with_sign(
                self.uv.as_mut_slice(),
                nrows,
                irow + 1,
                nrows,
                irow + shift,
                ncols,
                axis,
                &mut self.work[irow + 1..nrows],
                reflection_norm.signum(),
            );
        }
        for (k, &a) in axis.iter().enumerate() {
            self.uv[(irow, irow + shift + k)] = a;
        }

        reflection_norm
    }

    /// `Bidiagonal::u`.
    fn assemble_u(&mut self, nrows: usize, dim: usize, upper: bool) {
        set_identity(&mut self.u, nrows, dim);
        let shift = if upper { 0 } else { 1 };
        let uv = self.uv.as_slice();

        for i in (0..dim - shift).rev() {
            let axis = &uv[i * nrows + i + shift..(i + 1) * nrows];
            if norm_squared(axis) == 0.0 {
                continue;
            }
            let sign = if upper {
                self.diag_raw[i].signum()
            } else {
                self.off_raw[i].signum()
            };
            reflect_with_sign(
                self.u.as_mut_slice(),
                nrows,
                i + shift,
                nrows,
                i,
                dim,
                axis,
                sign,
            );
        }
    }

    /// `Bidiagonal::v_t`.
    fn assemble_v_t(&mut self, ncols: usize, dim: usize, upper: bool) {
        set_identity(&mut self.v_t, dim, ncols);
        self.work_v.clear();
        self.work_v.resize(dim, 0.0);
        let shift = if upper { 1 } else { 0 };

        for i in (0..dim - shift).rev() {
            let axis = &mut self.axis_packed[i + shift..ncols];
            for (k, a) in axis.iter_mut().enumerate() {
                *a = self.uv[(i, i + shift + k)];
            }
            if norm_squared(axis) == 0.0 {
                continue;
            }
            let sign = if upper {
                self.off_raw[i].signum()
            } else {
                self.diag_raw[i].signum()
            };
            reflect_rows_with_sign(
                self.v_t.as_mut_slice(),
                dim,
                i,
                dim,
                i + shift,
                ncols,
                axis,
                &mut self.work_v[i..dim],
                sign,
            );
        }
    }

    /// `SVD::sort_by_singular_values`.
    fn sort_by_singular_values(&mut self) -> Result<(), DenseSvdError> {
        const VALUE_PROCESSED: usize = usize::MAX;
        let dim = self.singular_values.len();
        if dim >= 2 && self.singular_values.iter().any(|v| v.is_nan()) {
            return Err(DenseSvdError::NanSingularValue);
        }

        self.sorted.clear();
        self.sorted.extend(
            self.singular_values
                .iter()
                .enumerate()
                .map(|(r, &e)| (e, r)),
        );
        self.sorted
            .sort_unstable_by(|(a, _), (b, _)| b.partial_cmp(a).unwrap_or(Ordering::Equal));

        for (value, &(new_value, _)) in self.singular_values.iter_mut().zip(self.sorted.iter()) {
            *value = new_value;
        }

        self.swaps.clear();
        self.swaps.reserve(dim);
        for i in 0..dim {
            let mut index_1 = i;
            let mut index_2 = self.sorted[i].1;

            while index_2 != VALUE_PROCESSED && self.sorted[index_2].1 != VALUE_PROCESSED {
                if index_1 != index_2 {
                    self.swaps.push((index_1, index_2));
                }
                self.sorted[index_1].1 = VALUE_PROCESSED;

                index_1 = index_2;
                index_2 = self.sorted[index_1].1;
            }
        }

        for &(a, b) in &self.swaps {
            self.u.swap_columns(a, b);
        }
        for &(a, b) in &self.swaps {
            self.v_t.swap_rows(a, b);
        }
        Ok(())
    }
}
