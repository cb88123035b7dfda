//! The roller pseudoinverse (Bᵀ)⁺ as small blocks, one per tube.
//!
//! Column i of Bᵀ (N_L × N_active) has a +1 on the edge roller i lengthens and a −1 on the
//! edge it shortens, both edges of the roller's own tube: a roller moves tube material
//! between two sides of one triangle and nothing else [paper §II]. So Bᵀ is block diagonal up
//! to a permutation of its rows and columns: P Bᵀ Q = diag(B₁, …, B_T), block t holding the
//! edges and rollers of one connected component of the edge–roller incidence (in every truss
//! built here, one tube: three edges and its one to three active rollers). Permutations are
//! orthogonal and the pseudoinverse of a block-diagonal matrix is the block diagonal of the
//! blocks' pseudoinverses, so
//!
//! (Bᵀ)⁺ = Q diag(B₁⁺, …, B_T⁺) P,
//!
//! which is what [`RollerBlocks`] stores and applies: inverse kinematics ḋ = (Bᵀ)⁺ R(x) ẋ then
//! costs a few multiply-adds per roller instead of a dense N_active × N_L product (N_L ≈ 3T),
//! and building it costs T SVDs of at most 3 × 3 matrices instead of one of N_L × N_active.
//! Edges without a roller form no block: their columns of (Bᵀ)⁺ are zero, as in the dense
//! pseudoinverse (such an edge's row of Bᵀ is zero).

use nalgebra::{DMatrix, DVector};

use crate::builder::pseudo_inverse;
use crate::truss::Roller;

/// One block: a set of edges, the rollers acting on them, and the block's pseudoinverse.
#[derive(Debug, Clone, PartialEq)]
struct Block {
    /// Edge indices (rows of Bᵀ), ascending.
    edges: Vec<usize>,
    /// Roller indices (columns of Bᵀ), ascending.
    rollers: Vec<usize>,
    /// B_t⁺ (rollers × edges).
    pinv: DMatrix<f64>,
}

/// (Bᵀ)⁺ in block-diagonal form (module documentation).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct RollerBlocks {
    blocks: Vec<Block>,
    num_edges: usize,
    num_rollers: usize,
    /// Edge → (block, position in the block), (usize::MAX, 0) for edges without a roller.
    slots: Vec<(usize, usize)>,
}

impl RollerBlocks {
    /// The blocks of Bᵀ for `rollers` over `num_edges` edges (roller edge indices must be
    /// below `num_edges`; the builder checks them).
    pub(crate) fn new(rollers: &[Roller], num_edges: usize) -> Self {
        // Union–find over the edges: a roller joins its two edges.
        let mut parent: Vec<usize> = (0..num_edges).collect();
        fn root(parent: &mut [usize], mut e: usize) -> usize {
            while parent[e] != e {
                parent[e] = parent[parent[e]];
                e = parent[e];
            }
            e
        }
        for r in rollers {
            let (a, b) = (root(&mut parent, r.edge_out), root(&mut parent, r.edge_in));
            if a != b {
                parent[a.max(b)] = a.min(b);
            }
        }
        let mut index_of_root = vec![usize::MAX; num_edges];
        let mut groups: Vec<(Vec<usize>, Vec<usize>)> = Vec::new();
        for (i, r) in rollers.iter().enumerate() {
            let g = root(&mut parent, r.edge_out);
            if index_of_root[g] == usize::MAX {
                index_of_root[g] = groups.len();
                groups.push((Vec::new(), Vec::new()));
            }
            groups[index_of_root[g]].1.push(i);
        }
        for e in 0..num_edges {
            let g = root(&mut parent, e);
            if index_of_root[g] != usize::MAX {
                groups[index_of_root[g]].0.push(e);
            }
        }
        let blocks = groups
            .into_iter()
            .map(|(edges, block_rollers)| {
                let mut b = DMatrix::zeros(edges.len(), block_rollers.len());
                let row = |e: usize| edges.iter().position(|&x| x == e);
                for (j, &i) in block_rollers.iter().enumerate() {
                    if let Some(k) = row(rollers[i].edge_out) {
                        b[(k, j)] += 1.0;
                    }
                    if let Some(k) = row(rollers[i].edge_in) {
                        b[(k, j)] -= 1.0;
                    }
                }
                Block {
                    pinv: pseudo_inverse(&b),
                    edges,
                    rollers: block_rollers,
                }
            })
            .collect();
        let blocks: Vec<Block> = blocks;
        let mut slots = vec![(usize::MAX, 0); num_edges];
        for (t, b) in blocks.iter().enumerate() {
            for (k, &e) in b.edges.iter().enumerate() {
                if let Some(slot) = slots.get_mut(e) {
                    *slot = (t, k);
                }
            }
        }
        Self {
            blocks,
            num_edges,
            num_rollers: rollers.len(),
            slots,
        }
    }

    /// Number of blocks (tubes with at least one active roller).
    pub fn num_blocks(&self) -> usize {
        self.blocks.len()
    }

    /// Largest block, (edges, rollers).
    pub fn largest_block(&self) -> (usize, usize) {
        self.blocks
            .iter()
            .map(|b| (b.edges.len(), b.rollers.len()))
            .max()
            .unwrap_or((0, 0))
    }

    /// (Bᵀ)⁺ as a dense N_active × N_L matrix.
    pub fn to_dense(&self) -> DMatrix<f64> {
        let mut out = DMatrix::zeros(self.num_rollers, self.num_edges);
        for b in &self.blocks {
            for (j, &i) in b.rollers.iter().enumerate() {
                for (k, &e) in b.edges.iter().enumerate() {
                    out[(i, e)] = b.pinv[(j, k)];
                }
            }
        }
        out
    }

    /// (Bᵀ)⁺ v for an edge-space vector `v` (length N_L, checked by the caller).
    pub(crate) fn apply(&self, v: &DVector<f64>) -> DVector<f64> {
        let mut out = DVector::zeros(self.num_rollers);
        for b in &self.blocks {
            for (j, &i) in b.rollers.iter().enumerate() {
                out[i] = b
                    .edges
                    .iter()
                    .enumerate()
                    .map(|(k, &e)| b.pinv[(j, k)] * v[e])
                    .sum();
            }
        }
        out
    }

    /// (Bᵀ)⁺ M for an edge-space matrix `m` (N_L rows, checked by the caller): each roller's
    /// row is a combination of its block's rows of M.
    ///
    /// Column by column (contiguous in nalgebra's column-major storage), visiting only the
    /// nonzero entries of each column of M: for R(x), 2D per row, so the cost is one pass over
    /// M plus a few multiply-adds per nonzero. Each output entry sums the same products in
    /// the same order (a block's edges ascending) as the row-by-row product, and the skipped
    /// products are ±0, which leave a sum that starts at +0 unchanged, so the result is the
    /// same bit for bit.
    pub(crate) fn apply_matrix(&self, m: &DMatrix<f64>) -> DMatrix<f64> {
        let mut out = DMatrix::zeros(self.num_rollers, m.ncols());
        self.apply_matrix_into(m, &mut out);
        out
    }

    /// [`Self::apply_matrix`] into `out` (resized to N_active × columns of `m` only when its
    /// shape differs, otherwise zeroed): no allocation once `out` has that shape. The edge →
    /// block map is built once, with the blocks.
    pub(crate) fn apply_matrix_into(&self, m: &DMatrix<f64>, out: &mut DMatrix<f64>) {
        let cols = m.ncols();
        if out.nrows() != self.num_rollers || out.ncols() != cols {
            *out = DMatrix::zeros(self.num_rollers, cols);
        } else {
            out.fill(0.0);
        }
        for c in 0..cols {
            let column = m.column(c);
            for (e, &v) in column.iter().enumerate() {
                let (t, k) = self.slots.get(e).copied().unwrap_or((usize::MAX, 0));
                if v == 0.0 || t == usize::MAX {
                    continue;
                }
                let b = &self.blocks[t];
                for (j, &i) in b.rollers.iter().enumerate() {
                    let w = b.pinv[(j, k)];
                    if w != 0.0 {
                        out[(i, c)] += w * v;
                    }
                }
            }
        }
    }
}
