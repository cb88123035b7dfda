//! The validated truss: topology, rollers, fixed coordinates, target and nominal geometry.

use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

/// Physical limits of the hardware (docs/conventions.md §1 "Physical limits").
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PhysicalLimits {
    /// Shortest allowed tube segment between two rollers, m. Default 0.15.
    pub length_min: f64,
    /// Longest allowed tube segment, m. Default: unbounded (infinity); the triangle
    /// inequality already caps a segment below half its tube's perimeter.
    pub length_max: f64,
    /// Largest roller speed |ḋ_i|, m/s. Default 0.1.
    pub roller_speed_max: f64,
}

impl Default for PhysicalLimits {
    fn default() -> Self {
        Self {
            length_min: 0.15,
            length_max: f64::INFINITY,
            roller_speed_max: 0.1,
        }
    }
}

/// One tube: three vertex indices in order (a, b, c) and which corners hold an active roller.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Triangle {
    /// 0-based vertex indices of the corners, in tube order.
    pub vertices: [usize; 3],
    /// `active[k]` is true when corner k has a motorised roller.
    pub active: [bool; 3],
}

/// An edge of the graph: a segment of exactly one tube.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Edge {
    /// 0-based index of the first vertex (the row of R carries +n_e in its columns).
    pub a: usize,
    /// 0-based index of the second vertex.
    pub b: usize,
    /// 0-based triangle owning the edge.
    pub triangle: usize,
}

/// An active roller: a corner of a triangle. Rollers are numbered in triangle order, corner
/// order; labels in the CLI and docs are 1-based (R1 is index 0).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Roller {
    /// 0-based triangle index.
    pub triangle: usize,
    /// Corner within the triangle (0, 1, 2).
    pub corner: usize,
    /// 0-based vertex index the roller sits at.
    pub vertex: usize,
    /// Row of Bᵀ (edge index) whose length grows with positive ḋ: the edge leaving the vertex.
    pub edge_out: usize,
    /// Row of Bᵀ whose length shrinks with positive ḋ: the edge arriving at the vertex.
    pub edge_in: usize,
}

/// One pinned coordinate of one vertex (a row of A_fixed).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct FixedCoord {
    /// 0-based vertex index.
    pub vertex: usize,
    /// Axis: 0 = x, 1 = y, 2 = z.
    pub axis: usize,
}

/// A validated isoperimetric truss. Construct it with [`crate::TrussBuilder`], a preset
/// ([`crate::preset`]), a generator ([`crate::generators`]) or a TOML description
/// ([`crate::TrussDescription`]); every constructor checks it (docs/conventions.md §1) so that a `Truss` value
/// is always infinitesimally rigid at its nominal pose.
#[derive(Debug, Clone, PartialEq)]
pub struct Truss {
    pub(crate) name: String,
    pub(crate) dim: usize,
    pub(crate) labels: Vec<String>,
    pub(crate) nominal: DVector<f64>,
    pub(crate) triangles: Vec<Triangle>,
    pub(crate) edges: Vec<Edge>,
    pub(crate) rollers: Vec<Roller>,
    pub(crate) fixed: Vec<FixedCoord>,
    pub(crate) target: usize,
    pub(crate) nominal_lengths: DVector<f64>,
    pub(crate) roller_matrix: DMatrix<f64>,
    pub(crate) roller_pinv: DMatrix<f64>,
    pub(crate) roller_blocks: crate::RollerBlocks,
    pub(crate) fixed_matrix: DMatrix<f64>,
    pub(crate) limits: PhysicalLimits,
    pub(crate) spectrum_method: crate::SpectrumMethod,
    pub(crate) pattern_cache: crate::sparse::PatternCache,
}

impl Truss {
    /// Name (preset name, generator description or file stem).
    pub fn name(&self) -> &str {
        &self.name
    }
    /// Spatial dimension D (2 or 3).
    pub fn dim(&self) -> usize {
        self.dim
    }
    /// Number of vertices N.
    pub fn num_vertices(&self) -> usize {
        self.labels.len()
    }
    /// Length of the configuration vector x, D·N.
    pub fn num_coords(&self) -> usize {
        self.dim * self.labels.len()
    }
    /// Number of edges N_L (three per triangle).
    pub fn num_edges(&self) -> usize {
        self.edges.len()
    }
    /// Number of active rollers.
    pub fn num_rollers(&self) -> usize {
        self.rollers.len()
    }
    /// Number of triangles (tubes).
    pub fn num_triangles(&self) -> usize {
        self.triangles.len()
    }
    /// Number of rigid-body modes D(D+1)/2 (3 in 2D, 6 in 3D).
    pub fn num_rigid_modes(&self) -> usize {
        self.dim * (self.dim + 1) / 2
    }
    /// Vertex labels, by 0-based index.
    pub fn labels(&self) -> &[String] {
        &self.labels
    }
    /// Nominal pose x_0, D·N, metres.
    pub fn nominal_pose(&self) -> &DVector<f64> {
        &self.nominal
    }
    /// Triangles (tubes) in order.
    pub fn triangles(&self) -> &[Triangle] {
        &self.triangles
    }
    /// Edges in the documented order (docs/conventions.md §1): triangle by triangle, (a,b), (b,c), (c,a).
    pub fn edges(&self) -> &[Edge] {
        &self.edges
    }
    /// Active rollers in triangle order, corner order.
    pub fn rollers(&self) -> &[Roller] {
        &self.rollers
    }
    /// Fixed coordinates (rows of A_fixed).
    pub fn fixed(&self) -> &[FixedCoord] {
        &self.fixed
    }
    /// 0-based target vertex.
    pub fn target(&self) -> usize {
        self.target
    }
    /// Nominal edge lengths L_0 (N_L, m).
    pub fn nominal_lengths(&self) -> &DVector<f64> {
        &self.nominal_lengths
    }
    /// Physical limits.
    pub fn limits(&self) -> &PhysicalLimits {
        &self.limits
    }
    /// How [`crate::RigiditySpectrum::new`] computes the spectrum of this truss (default
    /// [`crate::SpectrumMethod::Auto`]: dense below [`crate::SPARSE_MIN_COORDS`] coordinates).
    pub fn spectrum_method(&self) -> crate::SpectrumMethod {
        self.spectrum_method
    }
    /// Choose how the rigidity spectrum of this truss is computed (every caller of
    /// [`crate::RigiditySpectrum::new`], the barrier included, follows it).
    pub fn set_spectrum_method(&mut self, method: crate::SpectrumMethod) {
        self.spectrum_method = method;
    }
    /// This truss with the given spectrum method ([`Self::set_spectrum_method`]).
    pub fn with_spectrum_method(mut self, method: crate::SpectrumMethod) -> Self {
        self.spectrum_method = method;
        self
    }
    /// Tube perimeter of triangle `t` (m): constant by construction.
    pub fn perimeter(&self, t: usize) -> f64 {
        (0..3).map(|k| self.nominal_lengths[3 * t + k]).sum()
    }
    /// Roller matrix Bᵀ (N_L × N_active): L̇ = Bᵀ ḋ. Constant (depends on topology only).
    pub fn roller_matrix(&self) -> &DMatrix<f64> {
        &self.roller_matrix
    }
    /// Left pseudoinverse (Bᵀ)⁺ (N_active × N_L), so that ḋ = (Bᵀ)⁺ L̇ for any feasible L̇.
    pub fn roller_matrix_pinv(&self) -> &DMatrix<f64> {
        &self.roller_pinv
    }
    /// (Bᵀ)⁺ in block-diagonal form, one small block per tube ([`crate::RollerBlocks`]); the
    /// dense [`Truss::roller_matrix_pinv`] is assembled from it.
    pub fn roller_blocks(&self) -> &crate::RollerBlocks {
        &self.roller_blocks
    }
    /// ḋ = (Bᵀ)⁺ v for an edge-length rate `v` (N_L), applied block by block.
    pub fn roller_pinv_apply(&self, v: &DVector<f64>) -> crate::Result<DVector<f64>> {
        if v.len() != self.num_edges() {
            return Err(crate::ModelError::SizeMismatch {
                what: "edge-length rate".into(),
                expected: self.num_edges(),
                got: v.len(),
            });
        }
        Ok(self.roller_blocks.apply(v))
    }
    /// (Bᵀ)⁺ M for a matrix `m` with N_L rows (e.g. R(x)), applied block by block.
    pub fn roller_pinv_times(&self, m: &DMatrix<f64>) -> crate::Result<DMatrix<f64>> {
        if m.nrows() != self.num_edges() {
            return Err(crate::ModelError::SizeMismatch {
                what: "rows of the edge-space matrix".into(),
                expected: self.num_edges(),
                got: m.nrows(),
            });
        }
        Ok(self.roller_blocks.apply_matrix(m))
    }
    /// [`Truss::roller_pinv_times`] written into `out` (active rollers × columns of `m`): the
    /// same entries bit for bit. `out` is resized only when its shape differs (otherwise
    /// zeroed and accumulated into), so once it has that shape nothing is allocated. `m` must
    /// have N_L rows ([`crate::ModelError::SizeMismatch`] otherwise).
    pub fn roller_pinv_times_into(
        &self,
        m: &DMatrix<f64>,
        out: &mut DMatrix<f64>,
    ) -> crate::Result<()> {
        if m.nrows() != self.num_edges() {
            return Err(crate::ModelError::SizeMismatch {
                what: "rows of the edge-space matrix".into(),
                expected: self.num_edges(),
                got: m.nrows(),
            });
        }
        self.roller_blocks.apply_matrix_into(m, out);
        Ok(())
    }
    /// Rigid-body matrix A_fixed (D(D+1)/2 × D·N): one unit row per fixed coordinate.
    pub fn fixed_matrix(&self) -> &DMatrix<f64> {
        &self.fixed_matrix
    }
    /// Index into x of coordinate `axis` of vertex `v`.
    pub fn coord(&self, v: usize, axis: usize) -> usize {
        self.dim * v + axis
    }
    /// Position of vertex `v` in pose `x` (D entries).
    pub fn position<'a>(&self, x: &'a DVector<f64>, v: usize) -> &'a [f64] {
        &x.as_slice()[self.dim * v..self.dim * (v + 1)]
    }
    /// Position of the target vertex in pose `x`.
    ///
    /// # Panics
    /// When `x` has fewer than D·N entries (as the slice [`Truss::position`] returns;
    /// [`Truss::target_position_into`] reports it as an error instead).
    pub fn target_position(&self, x: &DVector<f64>) -> DVector<f64> {
        let mut p = DVector::zeros(self.dim);
        if let Err(e) = self.target_position_into(x, &mut p) {
            panic!("target_position: {e}");
        }
        p
    }
    /// The target vertex's position in pose `x` written into `out` (D entries; resized only
    /// when its length differs, so once it has D entries nothing is allocated). A pose with
    /// fewer than D·N entries is [`crate::ModelError::SizeMismatch`].
    pub fn target_position_into(
        &self,
        x: &DVector<f64>,
        out: &mut DVector<f64>,
    ) -> crate::Result<()> {
        let Some(p) = x
            .as_slice()
            .get(self.dim * self.target..self.dim * (self.target + 1))
        else {
            return Err(crate::ModelError::SizeMismatch {
                what: "pose x".into(),
                expected: self.num_coords(),
                got: x.len(),
            });
        };
        if out.len() != self.dim {
            *out = DVector::zeros(self.dim);
        }
        out.as_mut_slice().copy_from_slice(p);
        Ok(())
    }
    /// 1-based label of the roller with 0-based index `i` ("R1", …).
    pub fn roller_label(i: usize) -> String {
        format!("R{}", i + 1)
    }
    /// Label of a set of failed rollers given by 0-based indices: `"nominal"` for the empty
    /// set, otherwise the roller labels ([`Truss::roller_label`]) in the order given, joined
    /// by `+` with no spaces: `[0, 3]` gives `"R1+R4"`, `[5]` gives `"R6"`. The indices are
    /// neither sorted nor deduplicated. This is the label the workspace analyses, figures and
    /// reports use for a failure set.
    pub fn failure_set_label(indices: &[usize]) -> String {
        if indices.is_empty() {
            return "nominal".to_string();
        }
        indices
            .iter()
            .map(|&i| Self::roller_label(i))
            .collect::<Vec<_>>()
            .join("+")
    }
    /// Convert 1-based roller labels (as on the command line) into 0-based indices.
    pub fn roller_indices(&self, labels: &[usize]) -> crate::Result<Vec<usize>> {
        labels
            .iter()
            .map(|&l| {
                if l == 0 || l > self.rollers.len() {
                    Err(crate::ModelError::UnknownRoller {
                        label: l,
                        count: self.rollers.len(),
                    })
                } else {
                    Ok(l - 1)
                }
            })
            .collect()
    }
    /// Check that a pose has the right size and finite entries.
    pub fn check_pose(&self, x: &DVector<f64>) -> crate::Result<()> {
        if x.len() != self.num_coords() {
            return Err(crate::ModelError::SizeMismatch {
                what: "pose x".into(),
                expected: self.num_coords(),
                got: x.len(),
            });
        }
        match x.iter().position(|v| !v.is_finite()) {
            Some(index) => Err(crate::ModelError::NonFinitePose { index }),
            None => Ok(()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::Truss;

    #[test]
    fn failure_set_labels() {
        assert_eq!(Truss::failure_set_label(&[]), "nominal");
        assert_eq!(Truss::failure_set_label(&[0]), "R1");
        assert_eq!(Truss::failure_set_label(&[0, 3]), "R1+R4");
        assert_eq!(Truss::failure_set_label(&[3, 0]), "R4+R1");
        assert_eq!(Truss::failure_set_label(&[1, 2, 3, 5]), "R2+R3+R4+R6");
    }
}
