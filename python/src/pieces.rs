//! The constraint pieces of the step problem as Python classes (docs/conventions.md §2).
//! Each holds only its settings; `Problem` turns them into the Rust pieces.

use pyo3::prelude::*;
use solvers::truss_opt::{
    Barrier, BrokenRollers, ConstraintSet, EdgeLengthBounds, LoopClosure, Motion, Prediction,
    RigidBody, RollerSpeedLimit, SoftMotion,
};
use truss_model::Truss;

use crate::errors::PyResultExt;

/// The settings of one piece.
#[derive(Debug, Clone, PartialEq)]
pub enum PieceSpec {
    /// Target motion on some axes (all if `None`).
    Motion(Option<Vec<usize>>),
    /// Rigid-body rows.
    RigidBody,
    /// Loop closure.
    LoopClosure,
    /// Broken rollers, 1-based labels.
    BrokenRollers(Vec<usize>),
    /// DTCBF: σ_min, α, prediction.
    Barrier(f64, f64, Prediction),
    /// Roller speed limit (the truss's if `None`).
    RollerSpeedLimit(Option<f64>),
    /// Edge-length bounds (the truss's if `None`).
    EdgeLengthBounds(Option<(f64, f64)>),
    /// Soft motion: weight, axes.
    SoftMotion(Option<f64>, Option<Vec<usize>>),
}

impl PieceSpec {
    /// The Rust piece on `truss` (roller labels checked against it).
    pub fn build(&self, truss: &Truss) -> PyResult<Box<dyn ConstraintSet>> {
        Ok(match self {
            PieceSpec::Motion(None) => Box::new(Motion::all_axes()),
            PieceSpec::Motion(Some(a)) => Box::new(Motion::axes(a.clone())),
            PieceSpec::RigidBody => Box::new(RigidBody),
            PieceSpec::LoopClosure => Box::new(LoopClosure),
            PieceSpec::BrokenRollers(labels) => {
                Box::new(BrokenRollers::new(truss.roller_indices(labels).py()?))
            }
            PieceSpec::Barrier(s, a, p) => Box::new(Barrier::new(*s, *a).py()?.with_prediction(*p)),
            PieceSpec::RollerSpeedLimit(None) => Box::new(RollerSpeedLimit::default()),
            PieceSpec::RollerSpeedLimit(Some(m)) => Box::new(RollerSpeedLimit::with_max(*m).py()?),
            PieceSpec::EdgeLengthBounds(None) => Box::new(EdgeLengthBounds::default()),
            PieceSpec::EdgeLengthBounds(Some((lo, hi))) => {
                Box::new(EdgeLengthBounds::with_bounds(*lo, *hi).py()?)
            }
            PieceSpec::SoftMotion(w, axes) => {
                let mut s = SoftMotion::default();
                if let Some(w) = w {
                    s = s.with_weight(*w).py()?;
                }
                if let Some(a) = axes {
                    s = s.with_axes(a.clone());
                }
                Box::new(s)
            }
        })
    }
}

/// Base class of the constraint pieces; compose them with ``Problem(truss, [pieces…])``.
#[pyclass(name = "Piece", module = "isotruss", subclass, frozen)]
#[derive(Debug, Clone)]
pub struct PyPiece {
    /// The piece's settings.
    pub spec: PieceSpec,
}

#[pymethods]
impl PyPiece {
    fn __repr__(&self) -> String {
        format!("{:?}", self.spec)
    }
    fn __eq__(&self, other: &Self) -> bool {
        self.spec == other.spec
    }
}

fn piece(spec: PieceSpec) -> PyClassInitializer<PyPiece> {
    PyClassInitializer::from(PyPiece { spec })
}

/// A_move ẋ = b_move: the target moves with the commanded velocity on ``axes`` (0-based;
/// default all D axes).
#[pyclass(name = "Motion", module = "isotruss", extends = PyPiece, frozen)]
pub struct PyMotion;
#[pymethods]
impl PyMotion {
    #[new]
    #[pyo3(signature = (axes = None))]
    fn new(axes: Option<Vec<usize>>) -> (Self, PyPiece) {
        (
            Self,
            PyPiece {
                spec: PieceSpec::Motion(axes),
            },
        )
    }
}

/// A_fixed ẋ = 0: the pinned coordinates do not move.
#[pyclass(name = "RigidBody", module = "isotruss", extends = PyPiece, frozen)]
pub struct PyRigidBody;
#[pymethods]
impl PyRigidBody {
    #[new]
    fn new() -> (Self, PyPiece) {
        (
            Self,
            PyPiece {
                spec: PieceSpec::RigidBody,
            },
        )
    }
}

/// A_loop ẋ = 0: every tube keeps its perimeter.
#[pyclass(name = "LoopClosure", module = "isotruss", extends = PyPiece, frozen)]
pub struct PyLoopClosure;
#[pymethods]
impl PyLoopClosure {
    #[new]
    fn new() -> (Self, PyPiece) {
        (
            Self,
            PyPiece {
                spec: PieceSpec::LoopClosure,
            },
        )
    }
}

/// Rows i ∈ F of (Bᵀ)⁺R ẋ = 0: the failed rollers, 1-based labels (``[1, 4]`` is R1, R4).
#[pyclass(name = "BrokenRollers", module = "isotruss", extends = PyPiece, frozen)]
pub struct PyBrokenRollers;
#[pymethods]
impl PyBrokenRollers {
    #[new]
    #[pyo3(signature = (rollers = Vec::new()), text_signature = "(rollers=())")]
    fn new(rollers: Vec<usize>) -> (Self, PyPiece) {
        (
            Self,
            PyPiece {
                spec: PieceSpec::BrokenRollers(rollers),
            },
        )
    }
}

/// The DTCBF h(x⁺) ≥ (1 − α) h(x_k), h = σ_crit − σ_min. ``prediction`` is ``"kinematic"``
/// (x⁺ = realise(L + Δt R ẋ), the default) or ``"euler"`` (x⁺ = x + Δt ẋ, the paper's).
#[pyclass(name = "Barrier", module = "isotruss", extends = PyPiece, frozen)]
pub struct PyBarrier;
#[pymethods]
impl PyBarrier {
    #[new]
    #[pyo3(signature = (sigma_min = solvers::truss_opt::defaults::SIGMA_MIN, alpha = solvers::truss_opt::defaults::ALPHA, prediction = "kinematic"), text_signature = "(sigma_min=0.05, alpha=0.2, prediction='kinematic')")]
    fn new(sigma_min: f64, alpha: f64, prediction: &str) -> PyResult<PyClassInitializer<Self>> {
        let p: Prediction = prediction.parse().py()?;
        Barrier::new(sigma_min, alpha).py()?;
        Ok(piece(PieceSpec::Barrier(sigma_min, alpha, p)).add_subclass(Self))
    }
}

/// |(Bᵀ)⁺R ẋ| ≤ ḋ_max (default: the truss's limit, 0.1 m/s for the presets).
#[pyclass(name = "RollerSpeedLimit", module = "isotruss", extends = PyPiece, frozen)]
pub struct PyRollerSpeedLimit;
#[pymethods]
impl PyRollerSpeedLimit {
    #[new]
    #[pyo3(signature = (max = None))]
    fn new(max: Option<f64>) -> PyResult<PyClassInitializer<Self>> {
        if let Some(m) = max {
            RollerSpeedLimit::with_max(m).py()?;
        }
        Ok(piece(PieceSpec::RollerSpeedLimit(max)).add_subclass(Self))
    }
}

/// L_min ≤ L + Δt R ẋ ≤ L_max (default: the truss's limits).
#[pyclass(name = "EdgeLengthBounds", module = "isotruss", extends = PyPiece, frozen)]
pub struct PyEdgeLengthBounds;
#[pymethods]
impl PyEdgeLengthBounds {
    #[new]
    #[pyo3(signature = (min = None, max = None))]
    fn new(min: Option<f64>, max: Option<f64>) -> PyResult<PyClassInitializer<Self>> {
        let bounds = match (min, max) {
            (None, None) => None,
            (lo, hi) => Some((lo.unwrap_or(0.0), hi.unwrap_or(f64::INFINITY))),
        };
        if let Some((lo, hi)) = bounds {
            EdgeLengthBounds::with_bounds(lo, hi).py()?;
        }
        Ok(piece(PieceSpec::EdgeLengthBounds(bounds)).add_subclass(Self))
    }
}

/// The motion rows as a penalised slack (weight, default 1e4) instead of an equality.
#[pyclass(name = "SoftMotion", module = "isotruss", extends = PyPiece, frozen)]
pub struct PySoftMotion;
#[pymethods]
impl PySoftMotion {
    #[new]
    #[pyo3(signature = (weight = None, axes = None))]
    fn new(weight: Option<f64>, axes: Option<Vec<usize>>) -> PyResult<PyClassInitializer<Self>> {
        if let Some(w) = weight {
            SoftMotion::default().with_weight(w).py()?;
        }
        Ok(piece(PieceSpec::SoftMotion(weight, axes)).add_subclass(Self))
    }
}

/// Add the piece classes to the module.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyPiece>()?;
    m.add_class::<PyMotion>()?;
    m.add_class::<PyRigidBody>()?;
    m.add_class::<PyLoopClosure>()?;
    m.add_class::<PyBrokenRollers>()?;
    m.add_class::<PyBarrier>()?;
    m.add_class::<PyRollerSpeedLimit>()?;
    m.add_class::<PyEdgeLengthBounds>()?;
    m.add_class::<PySoftMotion>()?;
    Ok(())
}
