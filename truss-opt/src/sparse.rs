//! Compressed sparse column export of the assembled matrices, for backends that take CSC
//! (Clarabel, OSQP).

use nalgebra::DMatrix;

/// A matrix in compressed sparse column form (0-based indices).
#[derive(Debug, Clone, PartialEq)]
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
    /// Back to dense (for tests).
    pub fn to_dense(&self) -> DMatrix<f64> {
        let mut m = DMatrix::zeros(self.nrows, self.ncols);
        for j in 0..self.ncols {
            for k in self.colptr[j]..self.colptr[j + 1] {
                m[(self.rowval[k], j)] = self.nzval[k];
            }
        }
        m
    }
}
