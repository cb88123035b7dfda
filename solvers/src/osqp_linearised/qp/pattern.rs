//! A CSC sparsity pattern with its dense mask, so that the workspace can test whether new
//! data fit the pattern it was set up with.

use std::borrow::Cow;

use nalgebra::DMatrix;

/// A CSC sparsity pattern with its dense mask (column-major), for subset tests.
#[derive(Debug, Clone, PartialEq)]
pub(super) struct Pattern {
    nrows: usize,
    ncols: usize,
    mask: Vec<bool>,
    indptr: Vec<usize>,
    indices: Vec<usize>,
}

impl Pattern {
    pub(super) fn from_mask(nrows: usize, ncols: usize, mask: Vec<bool>) -> Self {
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
            mask,
            indptr,
            indices,
        }
    }
    /// Number of stored entries.
    #[cfg(test)]
    pub(super) fn entries(&self) -> usize {
        self.indices.len()
    }
    pub(super) fn covers(&self, mask: &[bool]) -> bool {
        self.mask.len() == mask.len()
            && self
                .mask
                .iter()
                .zip(mask)
                .all(|(&have, &need)| have || !need)
    }
    pub(super) fn union(&self, mask: &[bool]) -> Vec<bool> {
        self.mask.iter().zip(mask).map(|(&a, &b)| a || b).collect()
    }
    /// The values of the dense `m` at the pattern's entries, into `out`.
    pub(super) fn gather(&self, m: &DMatrix<f64>, out: &mut Vec<f64>) {
        out.clear();
        for j in 0..self.ncols {
            let rows = &self.indices[self.indptr[j]..self.indptr[j + 1]];
            out.extend(rows.iter().map(|&i| m[(i, j)]));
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
