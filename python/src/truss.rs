//! `isotruss.Truss`: a validated truss (presets, generators, TOML files, arrays) and its
//! kinematics at a pose. Poses are `(D·N,)` or `(N, D)` float64 arrays; `None` means the
//! nominal pose.

use std::path::PathBuf;
use std::sync::Arc;

use nalgebra::DVector;
use numpy::{PyArray1, PyArray2};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyTuple;
use truss_model::{RealiseOptions, Truss, TrussBuilder, TrussDescription};

use crate::arrays;
use crate::errors::{PyResultExt, TrussError};

/// Where a truss came from: the `truss` command reaches it by the same name or file.
#[derive(Debug, Clone)]
pub enum Source {
    /// A preset or generator name (`--preset NAME`).
    Named(String),
    /// A TOML description file (`--truss FILE`).
    File(PathBuf),
    /// Built from arrays or TOML text: the command reaches it through a written description.
    Built,
}

/// A validated isoperimetric truss: vertices, triangles (tubes), active rollers, fixed
/// coordinates and the target vertex (docs/conventions.md §1).
///
/// Build one with ``Truss.preset("testbed-2d")``, a generator (``Truss.strip(3)``,
/// ``Truss.lattice(2)``, ``Truss.octahedron_chain(2)``), ``Truss.from_toml(path)`` or
/// ``Truss.from_arrays(...)``. Indices (vertices, edges, rollers) are 0-based; roller
/// *labels* (R1, R2, …) and failure sets passed to other functions are 1-based.
#[pyclass(name = "Truss", module = "isotruss", frozen)]
#[derive(Debug, Clone)]
pub struct PyTruss {
    /// The Rust truss, shared with problems and controllers built on it.
    pub inner: Arc<Truss>,
    /// Its origin.
    pub source: Source,
}

impl PyTruss {
    fn new(t: Truss, source: Source) -> Self {
        Self {
            inner: Arc::new(t),
            source,
        }
    }

    /// The pose `x`, or the nominal pose for `None`.
    pub fn pose_or_nominal(&self, x: Option<&Bound<'_, PyAny>>) -> PyResult<DVector<f64>> {
        match x {
            None => Ok(self.inner.nominal_pose().clone()),
            Some(x) => arrays::pose(x, "x", self.inner.num_vertices(), self.inner.dim()),
        }
    }

    /// 1-based roller labels to 0-based indices (a `TrussError` names a bad label).
    pub fn indices(&self, labels: &[usize]) -> PyResult<Vec<usize>> {
        self.inner.roller_indices(labels).py()
    }

    /// The TOML description text.
    pub fn toml_text(&self) -> PyResult<String> {
        toml::to_string(&TrussDescription::from_truss(&self.inner))
            .map_err(|e| TrussError::new_err(format!("cannot describe the truss as TOML: {e}")))
    }
}

fn usize_rows<'py>(py: Python<'py>, rows: Vec<Vec<i64>>, k: usize) -> Bound<'py, PyArray2<i64>> {
    let flat: Vec<i64> = rows.iter().flatten().copied().collect();
    match numpy::ndarray::Array2::from_shape_vec((rows.len(), k), flat) {
        Ok(a) => numpy::IntoPyArray::into_pyarray(a, py),
        Err(_) => PyArray2::zeros(py, [rows.len(), k], false),
    }
}

#[pymethods]
impl PyTruss {
    /// A preset or generator by name: ``testbed-2d``, ``octahedron-3d``, ``strip-N``,
    /// ``lattice-K``, ``octahedron-chain-N`` (as ``truss --preset``).
    #[staticmethod]
    fn preset(name: &str) -> PyResult<Self> {
        Ok(Self::new(
            truss_model::named(name).py()?,
            Source::Named(name.to_string()),
        ))
    }

    /// The planar strip of ``n`` triangles (``strip-N``).
    #[staticmethod]
    fn strip(n: usize) -> PyResult<Self> {
        Self::preset(&format!("strip-{n}"))
    }

    /// The triangular lattice of side ``k`` (``lattice-K``).
    #[staticmethod]
    fn lattice(k: usize) -> PyResult<Self> {
        Self::preset(&format!("lattice-{k}"))
    }

    /// A chain of ``n`` octahedra (``octahedron-chain-N``).
    #[staticmethod]
    fn octahedron_chain(n: usize) -> PyResult<Self> {
        Self::preset(&format!("octahedron-chain-{n}"))
    }

    /// Read and validate a TOML description file (docs/truss-format.md).
    #[staticmethod]
    fn from_toml(path: PathBuf) -> PyResult<Self> {
        let t = TrussDescription::from_file(&path).py()?;
        Ok(Self::new(t, Source::File(path)))
    }

    /// Parse and validate TOML description text (the inverse of ``to_toml``).
    #[staticmethod]
    fn from_toml_str(text: &str) -> PyResult<Self> {
        let t = TrussDescription::from_toml_str(text)
            .py()?
            .into_truss()
            .py()?;
        Ok(Self::new(t, Source::Built))
    }

    /// Build a truss from arrays.
    ///
    /// ``vertices``: ``(N, D)`` nominal positions (m); ``triangles``: ``(T, 3)`` 0-based
    /// vertex indices in tube order; ``passive``: ``(T, 3)`` booleans, True where the corner's
    /// roller is passive; ``fixed``: ``(D(D+1)/2, 2)`` pairs (vertex, axis) of pinned
    /// coordinates; ``target``: the 0-based target vertex. Labels default to V1 … VN.
    #[staticmethod]
    #[pyo3(signature = (vertices, triangles, passive, fixed, target, name = "custom", labels = None))]
    #[allow(clippy::too_many_arguments)]
    fn from_arrays(
        vertices: &Bound<'_, PyAny>,
        triangles: Vec<[usize; 3]>,
        passive: Vec<[bool; 3]>,
        fixed: Vec<[usize; 2]>,
        target: usize,
        name: &str,
        labels: Option<Vec<String>>,
    ) -> PyResult<Self> {
        let rows = arrays::rows(vertices, "vertices", None)?;
        let dim = rows.first().map_or(0, Vec::len);
        let labels = labels.unwrap_or_else(|| (1..=rows.len()).map(|i| format!("V{i}")).collect());
        if labels.len() != rows.len() {
            return Err(PyValueError::new_err(format!(
                "labels: expected {} labels (one per vertex), got {}",
                rows.len(),
                labels.len()
            )));
        }
        if passive.len() != triangles.len() {
            return Err(PyValueError::new_err(format!(
                "passive: expected shape ({}, 3), got ({}, 3)",
                triangles.len(),
                passive.len()
            )));
        }
        let label = |v: usize| -> PyResult<&str> {
            labels.get(v).map(String::as_str).ok_or_else(|| {
                TrussError::new_err(format!(
                    "vertex index {v} out of range (the truss has {} vertices)",
                    labels.len()
                ))
            })
        };
        let mut b = TrussBuilder::new(name, dim);
        for (l, p) in labels.iter().zip(&rows) {
            b = b.vertex(l.as_str(), p);
        }
        for (t, mask) in triangles.iter().zip(&passive) {
            let corners = [label(t[0])?, label(t[1])?, label(t[2])?];
            let pass: Vec<&str> = (0..3).filter(|&k| mask[k]).map(|k| corners[k]).collect();
            b = b.triangle(corners, &pass);
        }
        for [v, axis] in fixed {
            b = b.fix(label(v)?, axis);
        }
        b = b.target(label(target)?);
        Ok(Self::new(b.build().py()?, Source::Built))
    }

    /// The TOML description (``Truss.from_toml_str(t.to_toml())`` rebuilds ``t`` exactly).
    fn to_toml(&self) -> PyResult<String> {
        self.toml_text()
    }

    /// Name (preset, generator or description).
    #[getter]
    fn name(&self) -> &str {
        self.inner.name()
    }
    /// Dimension D (2 or 3).
    #[getter]
    fn dim(&self) -> usize {
        self.inner.dim()
    }
    /// Number of vertices N.
    #[getter]
    fn num_vertices(&self) -> usize {
        self.inner.num_vertices()
    }
    /// Number of edges N_L.
    #[getter]
    fn num_edges(&self) -> usize {
        self.inner.num_edges()
    }
    /// Number of active rollers m.
    #[getter]
    fn num_rollers(&self) -> usize {
        self.inner.num_rollers()
    }
    /// Vertex labels, in index order.
    #[getter]
    fn labels(&self) -> Vec<String> {
        self.inner.labels().to_vec()
    }
    /// Roller labels R1 … Rm, in index order.
    #[getter]
    fn roller_labels(&self) -> Vec<String> {
        (0..self.inner.num_rollers())
            .map(Truss::roller_label)
            .collect()
    }
    /// Nominal vertex positions, ``(N, D)`` (m).
    #[getter]
    fn vertices<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        let t = &self.inner;
        let rows: Vec<Vec<f64>> = (0..t.num_vertices())
            .map(|v| t.position(t.nominal_pose(), v).to_vec())
            .collect();
        arrays::out_rows(py, &rows, t.dim())
    }
    /// Nominal pose x₀, ``(D·N,)`` (m).
    #[getter]
    fn nominal_pose<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        arrays::out1(py, self.inner.nominal_pose())
    }
    /// Nominal edge lengths L₀, ``(N_L,)`` (m).
    #[getter]
    fn nominal_lengths<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        arrays::out1(py, self.inner.nominal_lengths())
    }
    /// Triangles, ``(T, 3)`` 0-based vertex indices in tube order.
    #[getter]
    fn triangles<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<i64>> {
        let rows = self
            .inner
            .triangles()
            .iter()
            .map(|t| t.vertices.iter().map(|&v| v as i64).collect())
            .collect();
        usize_rows(py, rows, 3)
    }
    /// Edges, ``(N_L, 2)`` 0-based vertex pairs (a, b), triangle by triangle.
    #[getter]
    fn edges<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<i64>> {
        let rows = self
            .inner
            .edges()
            .iter()
            .map(|e| vec![e.a as i64, e.b as i64])
            .collect();
        usize_rows(py, rows, 2)
    }
    /// Active rollers, ``(m, 3)``: 0-based (triangle, corner, vertex); row i is R(i+1).
    #[getter]
    fn rollers<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<i64>> {
        let rows = self
            .inner
            .rollers()
            .iter()
            .map(|r| vec![r.triangle as i64, r.corner as i64, r.vertex as i64])
            .collect();
        usize_rows(py, rows, 3)
    }
    /// Fixed coordinates, ``(K, 2)`` 0-based (vertex, axis).
    #[getter]
    fn fixed<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<i64>> {
        let rows = self
            .inner
            .fixed()
            .iter()
            .map(|f| vec![f.vertex as i64, f.axis as i64])
            .collect();
        usize_rows(py, rows, 2)
    }
    /// The 0-based target vertex.
    #[getter]
    fn target(&self) -> usize {
        self.inner.target()
    }
    /// Roller matrix Bᵀ, ``(N_L, m)``: L̇ = Bᵀ ḋ.
    #[getter]
    fn roller_matrix<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        arrays::out2(py, self.inner.roller_matrix())
    }

    /// Edge lengths L(x), ``(N_L,)`` (m).
    #[pyo3(signature = (x = None))]
    fn edge_lengths<'py>(
        &self,
        py: Python<'py>,
        x: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let x = self.pose_or_nominal(x)?;
        Ok(arrays::out1(py, &self.inner.edge_lengths(&x).py()?))
    }
    /// Rigidity matrix R(x), ``(N_L, D·N)``: L̇ = R ẋ.
    #[pyo3(signature = (x = None))]
    fn rigidity_matrix<'py>(
        &self,
        py: Python<'py>,
        x: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let x = self.pose_or_nominal(x)?;
        Ok(arrays::out2(py, &self.inner.rigidity_matrix(&x).py()?))
    }
    /// Rigidity margin σ_crit(R(x)).
    #[pyo3(signature = (x = None))]
    fn sigma_crit(&self, py: Python<'_>, x: Option<&Bound<'_, PyAny>>) -> PyResult<f64> {
        let x = self.pose_or_nominal(x)?;
        py.allow_threads(|| self.inner.sigma_crit(&x)).py()
    }
    /// Forward-kinematics Jacobian J(x), ``(D·N, m)``: ẋ = J ḋ.
    #[pyo3(signature = (x = None))]
    fn jacobian<'py>(
        &self,
        py: Python<'py>,
        x: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let x = self.pose_or_nominal(x)?;
        Ok(arrays::out2(py, &self.inner.jacobian(&x).py()?.matrix))
    }
    /// Manipulability √det(J_t J_tᵀ) of the target at x, with the 1-based rollers ``failed``
    /// modelled as zero columns of J.
    #[pyo3(signature = (x = None, failed = Vec::new()), text_signature = "(self, x=None, failed=())")]
    fn manipulability(&self, x: Option<&Bound<'_, PyAny>>, failed: Vec<usize>) -> PyResult<f64> {
        let x = self.pose_or_nominal(x)?;
        let failed = self.indices(&failed)?;
        let j = self.inner.jacobian(&x).py()?.matrix;
        let j = self.inner.degraded_jacobian(&j, &failed).py()?;
        Ok(truss_model::manipulability(&self.inner.task_jacobian(&j)))
    }
    /// Joint positions with edge lengths ``lengths`` ``(N_L,)``, by Newton's method with
    /// continuation from ``start`` (default: the nominal pose), fixed coordinates held.
    /// Converged to max |L(x) − L*| ≤ ``tol`` or a ``TrussError``.
    #[pyo3(signature = (lengths, start = None, tol = RealiseOptions::default().tol), text_signature = "(self, lengths, start=None, tol=1e-11)")]
    fn realise<'py>(
        &self,
        py: Python<'py>,
        lengths: &Bound<'py, PyAny>,
        start: Option<&Bound<'py, PyAny>>,
        tol: f64,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let l = arrays::vector(lengths, "lengths", self.inner.num_edges())?;
        let start = self.pose_or_nominal(start)?;
        let opts = RealiseOptions {
            tol,
            ..RealiseOptions::default()
        };
        let x = py
            .allow_threads(|| self.inner.realise_with(&l, &start, &opts))
            .py()?;
        Ok(arrays::out1(py, &x))
    }
    /// Position of the target vertex at x, ``(D,)``.
    #[pyo3(signature = (x = None))]
    fn target_position<'py>(
        &self,
        py: Python<'py>,
        x: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let x = self.pose_or_nominal(x)?;
        self.inner.check_pose(&x).py()?;
        Ok(arrays::out1(py, &self.inner.target_position(&x)))
    }
    /// Label of a failure set given by 1-based roller labels: ``[1, 4]`` → ``"R1+R4"``,
    /// ``[]`` → ``"nominal"``.
    #[staticmethod]
    fn failure_set_label(rollers: Vec<usize>) -> PyResult<String> {
        if rollers.contains(&0) {
            return Err(PyValueError::new_err("roller labels are 1-based (R1 is 1)"));
        }
        Ok(Truss::failure_set_label(
            &rollers.iter().map(|r| r - 1).collect::<Vec<_>>(),
        ))
    }

    fn __reduce__<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, PyTuple>> {
        let py = slf.py();
        let this = slf.get();
        let named = match &this.source {
            Source::Named(n) => Some(n.clone()),
            _ => None,
        };
        let restore = py.get_type::<Self>().getattr("_restore")?;
        PyTuple::new(
            py,
            [
                restore.into_any(),
                (this.toml_text()?, named).into_pyobject(py)?.into_any(),
            ],
        )
    }

    /// Unpickling: the preset by name if it was one, else the TOML text.
    #[staticmethod]
    fn _restore(text: &str, named: Option<String>) -> PyResult<Self> {
        match named {
            Some(n) => Self::preset(&n),
            None => Self::from_toml_str(text),
        }
    }

    fn __repr__(&self) -> String {
        let t = &self.inner;
        format!(
            "Truss({:?}: {}D, {} vertices, {} triangles, {} rollers)",
            t.name(),
            t.dim(),
            t.num_vertices(),
            t.num_triangles(),
            t.num_rollers()
        )
    }
}
