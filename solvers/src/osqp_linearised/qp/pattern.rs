//! A CSC sparsity pattern (rows ascending in each column), so that the workspace can test
//! whether new data fit the pattern it was set up with and grow it by union. Every operation
//! is a column-by-column merge, O(entries): no dense mask (on the sparse path the patterns of
//! a large problem are never scanned as n × n).

use std::borrow::Cow;

use nalgebra::DMatrix;

/// A CSC sparsity pattern.
#[derive(Debug, Clone, PartialEq, Default)]
pub(crate) struct Pattern {
    nrows: usize,
    ncols: usize,
    indptr: Vec<usize>,
    indices: Vec<usize>,
}

impl Pattern {
    /// From a dense mask (column-major), the small-problem path.
    pub(super) fn from_mask(nrows: usize, ncols: usize, mask: &[bool]) -> Self {
        let mut indptr = Vec::with_capacity(ncols + 1);
        let mut indices = Vec::new();
        indptr.push(0);
        for j in 0..ncols {
            indices.extend((0..nrows).filter(|&i| mask[j * nrows + i]));
            indptr.push(indices.len());
        }
        Self {
            nrows,
            ncols,
            indptr,
            indices,
        }
    }
    /// From CSC column pointers and row indices (ascending within each column).
    pub(crate) fn from_csc(
        nrows: usize,
        ncols: usize,
        indptr: &[usize],
        indices: &[usize],
    ) -> Self {
        Self {
            nrows,
            ncols,
            indptr: indptr.to_vec(),
            indices: indices.to_vec(),
        }
    }
    /// Number of stored entries.
    #[cfg(test)]
    pub(crate) fn entries(&self) -> usize {
        self.indices.len()
    }
    pub(crate) fn column(&self, j: usize) -> &[usize] {
        &self.indices[self.indptr[j]..self.indptr[j + 1]]
    }
    /// Whether every entry of `other` (same shape) is an entry of this pattern.
    pub(super) fn covers(&self, other: &Pattern) -> bool {
        if (self.nrows, self.ncols) != (other.nrows, other.ncols) {
            return false;
        }
        (0..self.ncols).all(|j| {
            let have = self.column(j);
            let mut k = 0;
            other.column(j).iter().all(|&i| {
                while k < have.len() && have[k] < i {
                    k += 1;
                }
                k < have.len() && have[k] == i
            })
        })
    }
    /// The union with `other` (same shape).
    pub(super) fn union(&self, other: &Pattern) -> Pattern {
        let mut indptr = Vec::with_capacity(self.ncols + 1);
        let mut indices = Vec::with_capacity(self.indices.len().max(other.indices.len()));
        indptr.push(0);
        for j in 0..self.ncols {
            let (a, b) = (self.column(j), other.column(j));
            let (mut p, mut q) = (0, 0);
            while p < a.len() || q < b.len() {
                let next = match (a.get(p), b.get(q)) {
                    (Some(&x), Some(&y)) if x == y => {
                        p += 1;
                        q += 1;
                        x
                    }
                    (Some(&x), Some(&y)) if x < y => {
                        p += 1;
                        x
                    }
                    (Some(_), Some(&y)) => {
                        q += 1;
                        y
                    }
                    (Some(&x), None) => {
                        p += 1;
                        x
                    }
                    (None, Some(&y)) => {
                        q += 1;
                        y
                    }
                    (None, None) => break,
                };
                indices.push(next);
            }
            indptr.push(indices.len());
        }
        Pattern {
            nrows: self.nrows,
            ncols: self.ncols,
            indptr,
            indices,
        }
    }
    /// The values of the dense `m` at the pattern's entries, into `out`.
    pub(super) fn gather(&self, m: &DMatrix<f64>, out: &mut Vec<f64>) {
        out.clear();
        for j in 0..self.ncols {
            let rows = &self.indices[self.indptr[j]..self.indptr[j + 1]];
            out.extend(rows.iter().map(|&i| m[(i, j)]));
        }
    }
    /// The values of a sparse matrix given column by column (`column(j)`: rows ascending and
    /// values, every row an entry of this pattern) at the pattern's entries, zero where it
    /// has none, into `out`.
    pub(super) fn gather_columns<'a, F>(&self, column: F, out: &mut Vec<f64>)
    where
        F: Fn(usize) -> (&'a [usize], &'a [f64]),
    {
        out.clear();
        for j in 0..self.ncols {
            let (rows, vals) = column(j);
            let mut k = 0;
            for &i in self.column(j) {
                if k < rows.len() && rows[k] == i {
                    out.push(vals[k]);
                    k += 1;
                } else {
                    out.push(0.0);
                }
            }
        }
    }
    pub(super) fn csc<'a>(&'a self, data: &'a [f64]) -> osqp::CscMatrix<'a> {
        osqp::CscMatrix {
            nrows: self.nrows,
            ncols: self.ncols,
            indptr: Cow::Borrowed(&self.indptr),
            indices: Cow::Borrowed(&self.indices),
            data: Cow::Borrowed(data),
        }
    }
}
