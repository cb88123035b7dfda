//! [`TrussBuilder`]: assemble a truss from labelled vertices and triangles, then validate it.

use std::collections::{HashMap, HashSet};

use nalgebra::{DMatrix, DVector};

use crate::truss::{Edge, FixedCoord, PhysicalLimits, Roller, Triangle, Truss};
use crate::{ModelError, Result};

/// Relative tolerance for numerical rank decisions (singular values below
/// `RANK_TOL · σ_max` count as zero).
pub(crate) const RANK_TOL: f64 = 1e-9;

const AXES: [&str; 3] = ["x", "y", "z"];

#[derive(Debug, Clone)]
struct TriangleSpec {
    corners: [String; 3],
    passive: Vec<String>,
}

/// Builds a [`Truss`] from labelled parts; [`TrussBuilder::build`] validates everything
/// (docs/conventions.md §1) and returns a typed [`ModelError`] naming the first offending item.
///
/// ```
/// use truss_model::TrussBuilder;
/// let h = 3f64.sqrt() / 2.0;
/// let truss = TrussBuilder::new("one-triangle", 2)
///     .vertex("A", &[0.0, 0.0])
///     .vertex("B", &[1.0, 0.0])
///     .vertex("C", &[0.5, h])
///     .triangle(["A", "B", "C"], &["C"])
///     .fix("A", 0).fix("A", 1).fix("B", 1)
///     .target("C")
///     .build()?;
/// assert_eq!(truss.num_rollers(), 2);
/// # Ok::<(), truss_model::ModelError>(())
/// ```
#[derive(Debug, Clone)]
pub struct TrussBuilder {
    name: String,
    dim: usize,
    vertices: Vec<(String, Vec<f64>)>,
    triangles: Vec<TriangleSpec>,
    fixed: Vec<(String, usize)>,
    target: Option<String>,
    limits: PhysicalLimits,
}

impl TrussBuilder {
    /// Start a truss called `name` in `dim` dimensions (2 or 3).
    pub fn new(name: impl Into<String>, dim: usize) -> Self {
        Self {
            name: name.into(),
            dim,
            vertices: Vec::new(),
            triangles: Vec::new(),
            fixed: Vec::new(),
            target: None,
            limits: PhysicalLimits::default(),
        }
    }

    /// Add a vertex (joint centre) with its nominal position in metres.
    pub fn vertex(mut self, label: impl Into<String>, position: &[f64]) -> Self {
        self.vertices.push((label.into(), position.to_vec()));
        self
    }

    /// Add a tube through three vertices (in tube order); corners listed in `passive` carry a
    /// passive roller, the others an active one.
    pub fn triangle(mut self, corners: [&str; 3], passive: &[&str]) -> Self {
        self.triangles.push(TriangleSpec {
            corners: corners.map(String::from),
            passive: passive.iter().map(|s| s.to_string()).collect(),
        });
        self
    }

    /// Pin coordinate `axis` (0 = x, 1 = y, 2 = z) of a vertex.
    pub fn fix(mut self, vertex: &str, axis: usize) -> Self {
        self.fixed.push((vertex.to_string(), axis));
        self
    }

    /// Choose the target vertex (the one the motion constraint moves).
    pub fn target(mut self, vertex: &str) -> Self {
        self.target = Some(vertex.to_string());
        self
    }

    /// Override the physical limits.
    pub fn limits(mut self, limits: PhysicalLimits) -> Self {
        self.limits = limits;
        self
    }

    /// Validate and build.
    ///
    /// The checks run in a fixed order, and the first failure is returned: dimension and
    /// emptiness, vertices, triangles (corners, passive corners, shared edges, flat
    /// triangles), isolated vertices, active rollers, fixed coordinates, target, limits, then
    /// the nominal geometry (edge lengths within the limits, infinitesimal rigidity, fixed
    /// coordinates that pin every rigid-body motion).
    pub fn build(self) -> Result<Truss> {
        self.check_dimension_and_emptiness()?;
        let (index, nominal) = self.vertex_index_and_pose()?;
        let (triangles, edges) = self.triangles_and_edges(&index, &nominal)?;
        self.check_no_isolated_vertex(&triangles)?;
        let rollers = active_rollers(&triangles)?;
        let fixed = self.fixed_coordinates(&index)?;
        let target = self.target_vertex(&index)?;
        check_limits(&self.limits)?;
        let truss = self.assemble(nominal, triangles, edges, rollers, fixed, target);
        finish(truss)
    }

    /// D is 2 or 3, and there is at least one vertex and one triangle.
    fn check_dimension_and_emptiness(&self) -> Result<()> {
        let dim = self.dim;
        if dim != 2 && dim != 3 {
            return Err(ModelError::UnsupportedDimension { dim });
        }
        if self.vertices.is_empty() {
            return Err(ModelError::Empty {
                what: "no vertices".into(),
            });
        }
        if self.triangles.is_empty() {
            return Err(ModelError::Empty {
                what: "no triangles".into(),
            });
        }
        Ok(())
    }

    /// Label → 0-based index (labels unique) and the nominal pose x₀ (D finite coordinates
    /// per vertex).
    fn vertex_index_and_pose(&self) -> Result<(HashMap<&str, usize>, DVector<f64>)> {
        let dim = self.dim;
        let mut index: HashMap<&str, usize> = HashMap::new();
        let mut nominal = DVector::zeros(dim * self.vertices.len());
        for (i, (label, p)) in self.vertices.iter().enumerate() {
            if index.insert(label.as_str(), i).is_some() {
                return Err(ModelError::DuplicateVertex {
                    label: label.clone(),
                });
            }
            if p.len() != dim {
                return Err(ModelError::CoordinateCount {
                    vertex: label.clone(),
                    expected: dim,
                    got: p.len(),
                });
            }
            for (k, &c) in p.iter().enumerate() {
                if !c.is_finite() {
                    return Err(ModelError::NonFinite {
                        what: format!("vertex {label} coordinate {}", AXES[k]),
                    });
                }
                nominal[dim * i + k] = c;
            }
        }
        Ok((index, nominal))
    }

    /// The triangles (corners known and distinct, passive corners among them, not flat at
    /// x₀) and their edges in the documented order, no edge shared between two tubes.
    fn triangles_and_edges(
        &self,
        index: &HashMap<&str, usize>,
        nominal: &DVector<f64>,
    ) -> Result<(Vec<Triangle>, Vec<Edge>)> {
        let mut triangles = Vec::with_capacity(self.triangles.len());
        let mut edges = Vec::with_capacity(3 * self.triangles.len());
        let mut edge_owner: HashMap<(usize, usize), usize> = HashMap::new();
        for (t, spec) in self.triangles.iter().enumerate() {
            let context = format!("triangle T{}", t + 1);
            let mut v = [0usize; 3];
            for (slot, corner) in v.iter_mut().zip(&spec.corners) {
                *slot = lookup(index, &context, corner)?;
            }
            if v[0] == v[1] || v[1] == v[2] || v[0] == v[2] {
                return Err(ModelError::DegenerateTriangle {
                    triangle: t + 1,
                    reason: "a vertex is repeated".into(),
                });
            }
            let active = active_corners(t, spec)?;
            for k in 0..3 {
                let (a, b) = (v[k], v[(k + 1) % 3]);
                let key = (a.min(b), a.max(b));
                if let Some(&first) = edge_owner.get(&key) {
                    return Err(ModelError::DuplicateEdge {
                        a: self.vertices[a].0.clone(),
                        b: self.vertices[b].0.clone(),
                        first: first + 1,
                        second: t + 1,
                    });
                }
                edge_owner.insert(key, t);
                edges.push(Edge { a, b, triangle: t });
            }
            if triangle_is_flat(nominal, self.dim, v) {
                return Err(ModelError::DegenerateTriangle {
                    triangle: t + 1,
                    reason: "its corners are collinear".into(),
                });
            }
            triangles.push(Triangle {
                vertices: v,
                active,
            });
        }
        Ok((triangles, edges))
    }

    /// Every vertex belongs to some triangle.
    fn check_no_isolated_vertex(&self, triangles: &[Triangle]) -> Result<()> {
        let used: HashSet<usize> = triangles.iter().flat_map(|t| t.vertices).collect();
        match (0..self.vertices.len()).find(|i| !used.contains(i)) {
            Some(i) => Err(ModelError::IsolatedVertex {
                vertex: self.vertices[i].0.clone(),
            }),
            None => Ok(()),
        }
    }

    /// Exactly D(D+1)/2 fixed coordinates, each of a known vertex, on an existing axis, and
    /// none listed twice.
    fn fixed_coordinates(&self, index: &HashMap<&str, usize>) -> Result<Vec<FixedCoord>> {
        let dim = self.dim;
        let modes = dim * (dim + 1) / 2;
        if self.fixed.len() != modes {
            return Err(ModelError::WrongFixedCount {
                dim,
                expected: modes,
                got: self.fixed.len(),
            });
        }
        let mut fixed = Vec::with_capacity(modes);
        for (label, axis) in &self.fixed {
            let vertex = lookup(index, "fixed coordinate", label)?;
            let axis_name = AXES
                .get(*axis)
                .map_or_else(|| axis.to_string(), |s| s.to_string());
            if *axis >= dim {
                return Err(ModelError::BadFixedCoordinate {
                    vertex: label.clone(),
                    axis: axis_name,
                    reason: format!("axis out of range for a {dim}D truss"),
                });
            }
            let f = FixedCoord {
                vertex,
                axis: *axis,
            };
            if fixed.contains(&f) {
                return Err(ModelError::BadFixedCoordinate {
                    vertex: label.clone(),
                    axis: axis_name,
                    reason: "listed twice".into(),
                });
            }
            fixed.push(f);
        }
        Ok(fixed)
    }

    /// The target vertex: given, and a known vertex.
    fn target_vertex(&self, index: &HashMap<&str, usize>) -> Result<usize> {
        match &self.target {
            Some(label) => lookup(index, "target", label),
            None => Err(ModelError::Empty {
                what: "no target vertex".into(),
            }),
        }
    }

    /// The truss with its validated parts; the nominal lengths and the roller matrices are
    /// filled in by [`finish`].
    fn assemble(
        self,
        nominal: DVector<f64>,
        triangles: Vec<Triangle>,
        edges: Vec<Edge>,
        rollers: Vec<Roller>,
        fixed: Vec<FixedCoord>,
        target: usize,
    ) -> Truss {
        let dim = self.dim;
        let n = self.vertices.len();
        let mut fixed_matrix = DMatrix::zeros(fixed.len(), dim * n);
        for (r, f) in fixed.iter().enumerate() {
            fixed_matrix[(r, dim * f.vertex + f.axis)] = 1.0;
        }
        Truss {
            name: self.name,
            dim,
            labels: self.vertices.into_iter().map(|(l, _)| l).collect(),
            nominal,
            triangles,
            edges,
            rollers,
            fixed,
            target,
            nominal_lengths: DVector::zeros(0),
            roller_matrix: DMatrix::zeros(0, 0),
            roller_pinv: DMatrix::zeros(0, 0),
            roller_blocks: crate::RollerBlocks::default(),
            fixed_matrix,
            limits: self.limits,
            spectrum_method: crate::SpectrumMethod::default(),
            pattern_cache: Default::default(),
        }
    }
}

/// Resolve a vertex label, naming `context` when it is unknown.
fn lookup(index: &HashMap<&str, usize>, context: &str, label: &str) -> Result<usize> {
    index
        .get(label)
        .copied()
        .ok_or_else(|| ModelError::UnknownVertex {
            context: context.to_string(),
            vertex: label.to_string(),
        })
}

/// Which corners of triangle `t` (0-based) carry an active roller: all but the passive ones,
/// each of which must be a corner.
fn active_corners(t: usize, spec: &TriangleSpec) -> Result<[bool; 3]> {
    let mut active = [true; 3];
    for p in &spec.passive {
        match spec.corners.iter().position(|c| c == p) {
            Some(k) => active[k] = false,
            None => {
                return Err(ModelError::PassiveNotInTriangle {
                    triangle: t + 1,
                    vertex: p.clone(),
                })
            }
        }
    }
    Ok(active)
}

/// The active rollers in triangle order, corner order (docs/conventions.md §1), at least one.
fn active_rollers(triangles: &[Triangle]) -> Result<Vec<Roller>> {
    let mut rollers = Vec::new();
    for (t, tri) in triangles.iter().enumerate() {
        for corner in 0..3 {
            if tri.active[corner] {
                rollers.push(Roller {
                    triangle: t,
                    corner,
                    vertex: tri.vertices[corner],
                    edge_out: 3 * t + corner,
                    edge_in: 3 * t + (corner + 2) % 3,
                });
            }
        }
    }
    if rollers.is_empty() {
        return Err(ModelError::NoActiveRoller);
    }
    Ok(rollers)
}

/// L_min and ḋ_max finite and non-negative, ḋ_max positive, L_max above L_min.
fn check_limits(lim: &PhysicalLimits) -> Result<()> {
    for (name, value) in [
        ("length_min", lim.length_min),
        ("roller_speed_max", lim.roller_speed_max),
    ] {
        if !value.is_finite() || value < 0.0 {
            return Err(ModelError::BadLimit {
                name: name.into(),
                value,
                reason: "must be finite and non-negative".into(),
            });
        }
    }
    if lim.roller_speed_max == 0.0 {
        return Err(ModelError::BadLimit {
            name: "roller_speed_max".into(),
            value: 0.0,
            reason: "must be positive".into(),
        });
    }
    if lim.length_max.is_nan() || lim.length_max <= lim.length_min {
        return Err(ModelError::BadLimit {
            name: "length_max".into(),
            value: lim.length_max,
            reason: "must exceed length_min".into(),
        });
    }
    Ok(())
}

/// Check the nominal geometry of an assembled truss and fill in its nominal lengths, Bᵀ and
/// (Bᵀ)⁺: every edge length within the limits, R of full rank D·N − D(D+1)/2 (infinitesimal
/// rigidity) and [R; A_fixed] of full column rank (the fixed coordinates pin the rigid-body
/// motions).
fn finish(mut truss: Truss) -> Result<Truss> {
    let lim = truss.limits;
    let lengths = truss.edge_lengths(&truss.nominal)?;
    for (e, edge) in truss.edges.iter().enumerate() {
        let l = lengths[e];
        if l < lim.length_min || l > lim.length_max {
            return Err(ModelError::EdgeOutsideLimits {
                a: truss.labels[edge.a].clone(),
                b: truss.labels[edge.b].clone(),
                length: l,
                min: lim.length_min,
                max: lim.length_max,
            });
        }
    }
    truss.nominal_lengths = lengths;
    let mut bt = DMatrix::zeros(truss.edges.len(), truss.rollers.len());
    for (i, r) in truss.rollers.iter().enumerate() {
        bt[(r.edge_out, i)] += 1.0;
        bt[(r.edge_in, i)] -= 1.0;
    }
    // (Bᵀ)⁺ block by block (one small SVD per tube, crate::RollerBlocks), and dense from it.
    truss.roller_blocks = crate::RollerBlocks::new(&truss.rollers, truss.edges.len());
    truss.roller_pinv = truss.roller_blocks.to_dense();
    truss.roller_matrix = bt;

    // Large trusses: the same two decisions from the structure (crate::sparse::rank), without
    // the two dense SVDs that dominate their construction.
    if truss.uses_sparse() {
        if let Some(checked) = crate::sparse::rank::sparse_rank_checks(&truss) {
            return checked.map(|()| truss);
        }
    }
    let r = truss.rigidity_matrix(&truss.nominal)?;
    let needed = truss.num_coords() - truss.num_rigid_modes();
    let rank = numerical_rank(&r);
    if rank < needed {
        return Err(ModelError::NotRigid { rank, needed });
    }
    let stacked = truss.constraint_matrix(&r);
    let rank = numerical_rank(&stacked);
    if rank < truss.num_coords() {
        return Err(ModelError::FixedDoNotPin {
            rank,
            needed: truss.num_coords(),
        });
    }
    Ok(truss)
}

/// True when the three corners are collinear to within a relative tolerance.
fn triangle_is_flat(x: &DVector<f64>, dim: usize, v: [usize; 3]) -> bool {
    let p = |i: usize, k: usize| x[dim * v[i] + k];
    let mut u = [0.0; 3];
    let mut w = [0.0; 3];
    for k in 0..dim {
        u[k] = p(1, k) - p(0, k);
        w[k] = p(2, k) - p(0, k);
    }
    let cross = [
        u[1] * w[2] - u[2] * w[1],
        u[2] * w[0] - u[0] * w[2],
        u[0] * w[1] - u[1] * w[0],
    ];
    let area2 = cross.iter().map(|c| c * c).sum::<f64>().sqrt();
    let scale = u.iter().chain(w.iter()).map(|c| c * c).sum::<f64>();
    area2 <= 1e-9 * scale
}

/// Numerical rank: singular values above `RANK_TOL · σ_max`.
pub(crate) fn numerical_rank(m: &DMatrix<f64>) -> usize {
    let sv = m.clone().singular_values();
    let smax = sv.iter().cloned().fold(0.0, f64::max);
    sv.iter().filter(|&&s| s > RANK_TOL * smax.max(1.0)).count()
}

/// Moore–Penrose pseudoinverse by SVD (singular values below `RANK_TOL · σ_max` dropped).
pub(crate) fn pseudo_inverse(m: &DMatrix<f64>) -> DMatrix<f64> {
    let svd = m.clone().svd(true, true);
    let smax = svd.singular_values.iter().cloned().fold(0.0, f64::max);
    let tol = RANK_TOL * smax.max(1.0);
    match (svd.u, svd.v_t) {
        (Some(u), Some(v_t)) => {
            let mut s_inv = DMatrix::zeros(svd.singular_values.len(), svd.singular_values.len());
            for (k, &s) in svd.singular_values.iter().enumerate() {
                if s > tol {
                    s_inv[(k, k)] = 1.0 / s;
                }
            }
            v_t.transpose() * s_inv * u.transpose()
        }
        _ => DMatrix::zeros(m.ncols(), m.nrows()),
    }
}
