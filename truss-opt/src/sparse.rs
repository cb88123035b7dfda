//! Compressed sparse storage of the assembled matrices: [`CscMatrix`] (what Clarabel and OSQP
//! take), [`CsrMatrix`] (row access for the pieces: R(x_k) and (Bᵀ)⁺R(x_k) on the sparse
//! path) and the triplet buffer the sparse assembly writes into.

use nalgebra::{DMatrix, DVector};

/// A matrix in compressed sparse column form (0-based indices). Within a column the row
/// indices ascend and are distinct; stored entries may be zero (a structural zero).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct CscMatrix {
    /// Rows.
    pub nrows: usize,
    /// Columns.
    pub ncols: usize,
    /// Column pointers (ncols + 1).
    pub colptr: Vec<usize>,
    /// Row index of each stored entry.
    pub rowval: Vec<usize>,
    /// Value of each stored entry.
    pub nzval: Vec<f64>,
}

impl CscMatrix {
    /// An `nrows × ncols` matrix without stored entries.
    pub fn zeros(nrows: usize, ncols: usize) -> Self {
        Self {
            nrows,
            ncols,
            colptr: vec![0; ncols + 1],
            rowval: Vec::new(),
            nzval: Vec::new(),
        }
    }
    /// Entries of `m` with |v| > `drop` (use 0.0 to keep every nonzero).
    pub fn from_dense(m: &DMatrix<f64>, drop: f64) -> Self {
        Self::build(m, drop, false)
    }
    /// The upper triangle (with diagonal) of a symmetric `m`, as Clarabel and OSQP want P.
    pub fn upper_triangle(m: &DMatrix<f64>, drop: f64) -> Self {
        Self::build(m, drop, true)
    }
    fn build(m: &DMatrix<f64>, drop: f64, upper: bool) -> Self {
        let (nrows, ncols) = m.shape();
        let mut colptr = Vec::with_capacity(ncols + 1);
        let mut rowval = Vec::new();
        let mut nzval = Vec::new();
        colptr.push(0);
        for j in 0..ncols {
            let last = if upper { (j + 1).min(nrows) } else { nrows };
            for i in 0..last {
                let v = m[(i, j)];
                if v.abs() > drop {
                    rowval.push(i);
                    nzval.push(v);
                }
            }
            colptr.push(rowval.len());
        }
        Self {
            nrows,
            ncols,
            colptr,
            rowval,
            nzval,
        }
    }
    /// Number of stored entries.
    pub fn nnz(&self) -> usize {
        self.nzval.len()
    }
    /// The stored entries of column `j`: (row indices, values).
    pub fn column(&self, j: usize) -> (&[usize], &[f64]) {
        let r = self.colptr[j]..self.colptr[j + 1];
        (&self.rowval[r.clone()], &self.nzval[r])
    }
    /// The stored entries on or above the diagonal (P in Clarabel's and OSQP's form), in
    /// O(nnz).
    pub fn upper_triangle_part(&self) -> Self {
        let mut out = Self::zeros(self.nrows, self.ncols);
        out.colptr.clear();
        out.colptr.push(0);
        for j in 0..self.ncols {
            let (rows, vals) = self.column(j);
            for (&i, &v) in rows.iter().zip(vals) {
                if i <= j {
                    out.rowval.push(i);
                    out.nzval.push(v);
                }
            }
            out.colptr.push(out.rowval.len());
        }
        out
    }
    /// Back to dense.
    pub fn to_dense(&self) -> DMatrix<f64> {
        let mut m = DMatrix::zeros(self.nrows, self.ncols);
        self.write_dense(&mut m);
        m
    }
    /// Write the stored entries into `m` (same shape, expected zeroed): every other entry of
    /// `m` is left as it is.
    pub(crate) fn write_dense(&self, m: &mut DMatrix<f64>) {
        for j in 0..self.ncols {
            for k in self.colptr[j]..self.colptr[j + 1] {
                m[(self.rowval[k], j)] = self.nzval[k];
            }
        }
    }
    /// y = A x (x of length ncols), in O(nnz + nrows).
    pub fn mul_vec(&self, x: &DVector<f64>) -> DVector<f64> {
        let mut y = DVector::zeros(self.nrows);
        self.mul_add(x, &mut y);
        y
    }
    /// y += A x, in O(nnz).
    pub fn mul_add(&self, x: &DVector<f64>, y: &mut DVector<f64>) {
        for j in 0..self.ncols {
            let xj = x[j];
            for k in self.colptr[j]..self.colptr[j + 1] {
                y[self.rowval[k]] += self.nzval[k] * xj;
            }
        }
    }
    /// y = Aᵀ x (x of length nrows), in O(nnz + ncols).
    pub fn tr_mul_vec(&self, x: &DVector<f64>) -> DVector<f64> {
        let mut y = DVector::zeros(self.ncols);
        for j in 0..self.ncols {
            let mut s = 0.0;
            for k in self.colptr[j]..self.colptr[j + 1] {
                s += self.nzval[k] * x[self.rowval[k]];
            }
            y[j] = s;
        }
        y
    }
    /// Whether every stored value is finite.
    pub fn is_finite(&self) -> bool {
        crate::problem::all_finite(&self.nzval)
    }
}

/// A matrix in compressed sparse row form (0-based indices, columns ascending in a row):
/// row access, for the pieces that copy rows of R(x_k) or (Bᵀ)⁺R(x_k).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct CsrMatrix {
    /// Rows.
    pub nrows: usize,
    /// Columns.
    pub ncols: usize,
    /// Row pointers (nrows + 1).
    pub rowptr: Vec<usize>,
    /// Column index of each stored entry.
    pub colval: Vec<usize>,
    /// Value of each stored entry.
    pub nzval: Vec<f64>,
}

impl CsrMatrix {
    /// The stored entries of row `i`: (column indices, values).
    pub fn row(&self, i: usize) -> (&[usize], &[f64]) {
        let r = self.rowptr[i]..self.rowptr[i + 1];
        (&self.colval[r.clone()], &self.nzval[r])
    }
    /// Number of stored entries.
    pub fn nnz(&self) -> usize {
        self.nzval.len()
    }
    /// The entries of `m` in the columns `pattern(i)` lists for row i (ascending, distinct, a
    /// superset of the row's nonzeros), zeros included: the stored pattern is structural, the
    /// same at every pose, so that a backend's symbolic analysis of it stays valid from one
    /// step to the next. O(Σ pattern sizes), not a pass over `m`.
    pub(crate) fn gather<'p, F>(m: &DMatrix<f64>, pattern: F) -> Self
    where
        F: Fn(usize) -> &'p [usize],
    {
        let mut out = Self {
            nrows: m.nrows(),
            ncols: m.ncols(),
            rowptr: Vec::with_capacity(m.nrows() + 1),
            colval: Vec::new(),
            nzval: Vec::new(),
        };
        out.rowptr.push(0);
        for i in 0..m.nrows() {
            for &j in pattern(i) {
                out.colval.push(j);
                out.nzval.push(m[(i, j)]);
            }
            out.rowptr.push(out.colval.len());
        }
        out
    }
    /// Back to dense.
    pub fn to_dense(&self) -> DMatrix<f64> {
        let mut m = DMatrix::zeros(self.nrows, self.ncols);
        for i in 0..self.nrows {
            let (c, v) = self.row(i);
            for (&j, &x) in c.iter().zip(v) {
                m[(i, j)] = x;
            }
        }
        m
    }
}

/// Entries (row, column, value) pushed by the sparse assembly, summed where they repeat.
#[derive(Debug, Clone, Default)]
pub(crate) struct Triplets {
    nrows: usize,
    ncols: usize,
    rows: Vec<usize>,
    cols: Vec<usize>,
    vals: Vec<f64>,
    /// The first entry pushed outside the matrix, if any (an error of the piece).
    pub(crate) out_of_range: Option<(usize, usize)>,
    /// Work buffers of the conversion.
    next: Vec<usize>,
    order: Vec<usize>,
}

impl Triplets {
    /// Empty, for an `nrows × ncols` matrix (buffers kept).
    pub(crate) fn reset(&mut self, nrows: usize, ncols: usize) {
        self.nrows = nrows;
        self.ncols = ncols;
        self.rows.clear();
        self.cols.clear();
        self.vals.clear();
        self.out_of_range = None;
    }
    pub(crate) fn ncols(&self) -> usize {
        self.ncols
    }
    /// Add `v` at (i, j); an entry outside the matrix is recorded, not stored.
    #[inline]
    pub(crate) fn push(&mut self, i: usize, j: usize, v: f64) {
        if i >= self.nrows || j >= self.ncols {
            self.out_of_range.get_or_insert((i, j));
            return;
        }
        self.rows.push(i);
        self.cols.push(j);
        self.vals.push(v);
    }
    /// Into `out` (buffers reused), duplicates summed in the order they were pushed (so an
    /// entry equals the dense sum of the same terms in the same order, bit for bit), rows
    /// ascending in each column. Two stable counting sorts (by row, then by column) give the
    /// (column, row) order with ties in push order: O(nnz + rows + columns), no comparisons.
    pub(crate) fn build_csc(&mut self, out: &mut CscMatrix) {
        let (m, n, nnz) = (self.nrows, self.ncols, self.vals.len());
        out.nrows = m;
        out.ncols = n;
        // By row, stable: `next` ← the entries in (row, push) order.
        self.order.clear();
        self.order.resize(m + 1, 0);
        for &i in &self.rows {
            self.order[i + 1] += 1;
        }
        for i in 0..m {
            self.order[i + 1] += self.order[i];
        }
        self.next.clear();
        self.next.resize(nnz, 0);
        for (k, &i) in self.rows.iter().enumerate() {
            self.next[self.order[i]] = k;
            self.order[i] += 1;
        }
        // By column, stable over that order: column pointers in `out.colptr`.
        out.colptr.clear();
        out.colptr.resize(n + 1, 0);
        for &j in &self.cols {
            out.colptr[j + 1] += 1;
        }
        for j in 0..n {
            out.colptr[j + 1] += out.colptr[j];
        }
        self.order.clear();
        self.order.resize(nnz, 0);
        let mut fill: Vec<usize> = out.colptr[..n].to_vec();
        for &k in &self.next {
            let j = self.cols[k];
            self.order[fill[j]] = k;
            fill[j] += 1;
        }
        // Merge repeated (row, column) pairs, column by column.
        out.rowval.clear();
        out.nzval.clear();
        let mut start = 0;
        for j in 0..n {
            let end = out.colptr[j + 1];
            let first = out.rowval.len();
            for &k in &self.order[start..end] {
                let (i, v) = (self.rows[k], self.vals[k]);
                if out.rowval.len() > first && out.rowval.last() == Some(&i) {
                    if let Some(last) = out.nzval.last_mut() {
                        *last += v;
                    }
                } else {
                    out.rowval.push(i);
                    out.nzval.push(v);
                }
            }
            out.colptr[j + 1] = out.rowval.len();
            start = end;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn triplets_sum_duplicates_in_push_order_and_sort_rows() {
        let mut t = Triplets::default();
        t.reset(3, 2);
        t.push(2, 1, 1.0);
        t.push(0, 1, 0.1);
        t.push(2, 1, 1e-17);
        t.push(1, 0, -3.0);
        t.push(3, 0, 9.0); // outside: recorded, not stored
        let mut c = CscMatrix::default();
        t.build_csc(&mut c);
        assert_eq!(t.out_of_range, Some((3, 0)));
        assert_eq!(c.colptr, vec![0, 1, 3]);
        assert_eq!(c.rowval, vec![1, 0, 2]);
        let mut dense = DMatrix::zeros(3, 2);
        dense[(2, 1)] += 1.0;
        dense[(0, 1)] += 0.1;
        dense[(2, 1)] += 1e-17;
        dense[(1, 0)] += -3.0;
        assert_eq!(c.to_dense(), dense);
        let x = DVector::from_vec(vec![2.0, -1.0]);
        assert_eq!(c.mul_vec(&x), &dense * &x);
        let y = DVector::from_vec(vec![1.0, 2.0, 3.0]);
        assert_eq!(c.tr_mul_vec(&y), dense.tr_mul(&y));
        let sym = DMatrix::from_row_slice(2, 2, &[1.0, 2.0, 2.0, 5.0]);
        let full = CscMatrix::from_dense(&sym, 0.0);
        assert_eq!(
            full.upper_triangle_part(),
            CscMatrix::upper_triangle(&sym, 0.0)
        );
    }
}
