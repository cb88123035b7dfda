//! The controller, the estimators and the failure detector (docs/conventions.md §3) as
//! Python classes. Settings are keyword arguments named as the Rust config fields; roller
//! labels are 1-based.

use std::sync::{Arc, Mutex};

use nalgebra::DVector;
use numpy::PyArray1;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use self_cell::self_cell;
use truss_ctl::{
    Controller, DetectorConfig, Estimator, FailureDetection, FailureDetector,
    ForwardKinematicsConfig, ForwardKinematicsEstimator, OpenLoopEstimator,
};
use truss_model::Truss;

use crate::arrays;
use crate::errors::{lock, PyResultExt};
use crate::problem::{controller_config, PySolution};
use crate::truss::PyTruss;

type Ctl<'a> = Controller<'a>;

self_cell!(
    /// A Rust controller together with the truss it borrows.
    pub struct ControllerCell {
        owner: Arc<Truss>,
        #[covariant]
        dependent: Ctl,
    }
);

/// Settings of type `T` from keyword arguments (its serde field names), defaults elsewhere.
pub fn settings<T: serde::de::DeserializeOwned + Default>(
    what: &str,
    kwargs: Option<&Bound<'_, PyDict>>,
) -> PyResult<T> {
    match kwargs {
        None => Ok(T::default()),
        Some(d) => pythonize::depythonize(d.as_any())
            .map_err(|e| PyValueError::new_err(format!("{what}: {e}"))),
    }
}

/// The failure-aware (or -unaware) kinematic controller: goal → b_move → step problem →
/// roller command, halting (zero command) on an unverified solve.
///
/// ``Controller(truss, solver="sqp-clarabel", known_failures=[1], dt=0.5, ...)``: settings as
/// in ``Problem.controller``; ``known_failures`` are 1-based roller labels put in A_broken.
#[pyclass(name = "Controller", module = "isotruss", frozen)]
pub struct PyController {
    /// The truss wrapper.
    pub truss: PyTruss,
    /// The Rust controller.
    pub cell: Mutex<ControllerCell>,
}

/// One control period as a dict: command, xdot, target_velocity, halted, halt_reason,
/// solution.
pub fn step_dict<'py>(
    py: Python<'py>,
    s: truss_ctl::control::ControlStep,
) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("command", arrays::out1(py, &s.command))?;
    d.set_item("xdot", arrays::out1(py, &s.xdot))?;
    d.set_item("target_velocity", arrays::out1(py, &s.target_velocity))?;
    d.set_item("halted", s.halted)?;
    d.set_item("halt_reason", s.halt_reason)?;
    d.set_item(
        "solution",
        s.solution.map(|inner| PySolution {
            inner,
            step_time: None,
        }),
    )?;
    Ok(d)
}

#[pymethods]
impl PyController {
    #[new]
    #[pyo3(signature = (truss, solver = solvers::DEFAULT_BACKEND, known_failures = Vec::new(), **settings), text_signature = "(truss, solver='sqp-clarabel', known_failures=(), **settings)")]
    fn new(
        truss: &PyTruss,
        solver: &str,
        known_failures: Vec<usize>,
        settings: Option<&Bound<'_, PyDict>>,
    ) -> PyResult<Self> {
        let config = controller_config(settings)?;
        let known = truss.indices(&known_failures)?;
        let backend = solvers::backend(solver).py()?;
        let cell = ControllerCell::try_new(truss.inner.clone(), |t| {
            Controller::new(t, config, backend, known).py()
        })?;
        Ok(Self {
            truss: truss.clone(),
            cell: Mutex::new(cell),
        })
    }

    /// One period from the estimate x̂ (pose) towards ``goal`` (``(D,)``, m). The GIL is
    /// released while the step problem is solved.
    fn step<'py>(
        &self,
        py: Python<'py>,
        estimate: &Bound<'py, PyAny>,
        goal: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let t = &self.truss.inner;
        let x = arrays::pose(estimate, "estimate", t.num_vertices(), t.dim())?;
        let goal = arrays::vector(goal, "goal", t.dim())?;
        let mut guard = lock(&self.cell, "controller")?;
        let cell: &mut ControllerCell = &mut guard;
        let out = py.allow_threads(|| cell.with_dependent_mut(|_, c| c.step(&x, &goal)));
        step_dict(py, out)
    }

    /// Put roller ``label`` (1-based) into A_broken from the next period.
    fn add_failure(&self, label: usize) -> PyResult<()> {
        let i = self.truss.indices(&[label])?[0];
        lock(&self.cell, "controller")?
            .with_dependent_mut(|_, c| c.add_failure(i))
            .py()
    }

    /// Compensate per-roller speed factors ``(m,)`` (commands are divided by them), or
    /// ``None`` for none.
    #[pyo3(signature = (factors = None))]
    fn set_speed_factors(&self, factors: Option<&Bound<'_, PyAny>>) -> PyResult<()> {
        let f = factors
            .map(|f| arrays::vector(f, "factors", self.truss.inner.num_rollers()))
            .transpose()?;
        lock(&self.cell, "controller")?
            .with_dependent_mut(|_, c| c.set_speed_factors(f))
            .py()
    }

    /// Backend name.
    #[getter]
    fn solver(&self) -> PyResult<String> {
        Ok(lock(&self.cell, "controller")?
            .borrow_dependent()
            .solver_name()
            .to_string())
    }
    /// Control period Δt (s).
    #[getter]
    fn dt(&self) -> PyResult<f64> {
        Ok(lock(&self.cell, "controller")?
            .borrow_dependent()
            .config()
            .dt)
    }
    /// Known failed rollers, 1-based labels.
    #[getter]
    fn known_failures(&self) -> PyResult<Vec<usize>> {
        Ok(lock(&self.cell, "controller")?
            .borrow_dependent()
            .known_failures()
            .iter()
            .map(|i| i + 1)
            .collect())
    }
    /// Periods stepped so far.
    #[getter]
    fn steps(&self) -> PyResult<usize> {
        Ok(lock(&self.cell, "controller")?.borrow_dependent().steps())
    }
    /// Halted periods: ``[(period, reason), …]``.
    #[getter]
    fn halts(&self) -> PyResult<Vec<(usize, String)>> {
        Ok(lock(&self.cell, "controller")?
            .borrow_dependent()
            .halts()
            .iter()
            .map(|h| (h.step, h.reason.clone()))
            .collect())
    }
}

/// The estimator kinds.
pub enum EstimatorKind {
    /// Integrates the commanded ẋ*.
    Open(OpenLoopEstimator),
    /// Forward kinematics of the encoder differences.
    Forward(ForwardKinematicsEstimator),
}

impl EstimatorKind {
    /// As the Rust trait object.
    pub fn as_dyn(&mut self) -> &mut dyn Estimator {
        match self {
            EstimatorKind::Open(e) => e,
            EstimatorKind::Forward(e) => e,
        }
    }
}

/// A state estimator: ``OpenLoopEstimator(truss)`` or ``ForwardKinematicsEstimator(truss,
/// substeps=10, integrator="euler"|"rk4", window=1, roller_offset=None)``.
#[pyclass(name = "Estimator", module = "isotruss", subclass, frozen)]
pub struct PyEstimator {
    /// The truss wrapper.
    pub truss: PyTruss,
    /// The Rust estimator.
    pub inner: Mutex<EstimatorKind>,
}

#[pymethods]
impl PyEstimator {
    /// Start from pose ``x0`` with encoder readings ``encoders0`` ``(m,)``.
    fn reset(&self, x0: &Bound<'_, PyAny>, encoders0: &Bound<'_, PyAny>) -> PyResult<()> {
        let t = &self.truss.inner;
        let x0 = arrays::pose(x0, "x0", t.num_vertices(), t.dim())?;
        let e = arrays::vector(encoders0, "encoders0", t.num_rollers())?;
        lock(&self.inner, "estimator")?.as_dyn().reset(&x0, &e).py()
    }
    /// Advance one period ``dt`` given the commanded ẋ* and the new readings; returns x̂.
    fn update<'py>(
        &self,
        py: Python<'py>,
        xdot: &Bound<'py, PyAny>,
        encoders: &Bound<'py, PyAny>,
        dt: f64,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let t = &self.truss.inner;
        let xdot = arrays::vector(xdot, "xdot", t.num_coords())?;
        let e = arrays::vector(encoders, "encoders", t.num_rollers())?;
        let mut guard = lock(&self.inner, "estimator")?;
        let est: &mut EstimatorKind = &mut guard;
        let x = py
            .allow_threads(|| est.as_dyn().update(&xdot, &e, dt).cloned())
            .py()?;
        Ok(arrays::out1(py, &x))
    }
    /// The current estimate x̂, ``(D·N,)``.
    #[getter]
    fn estimate<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let mut est = lock(&self.inner, "estimator")?;
        Ok(arrays::out1(py, est.as_dyn().estimate()))
    }
}

/// Open loop: the estimate integrates the commanded ẋ*.
#[pyclass(name = "OpenLoopEstimator", module = "isotruss", extends = PyEstimator, frozen)]
pub struct PyOpenLoopEstimator;
#[pymethods]
impl PyOpenLoopEstimator {
    #[new]
    fn new(truss: &PyTruss) -> (Self, PyEstimator) {
        let inner = Mutex::new(EstimatorKind::Open(OpenLoopEstimator::new(&truss.inner)));
        (
            Self,
            PyEstimator {
                truss: truss.clone(),
                inner,
            },
        )
    }
}

/// Closed loop: roller velocities from encoder differences mapped through J(x̂).
#[pyclass(name = "ForwardKinematicsEstimator", module = "isotruss", extends = PyEstimator, frozen)]
pub struct PyForwardKinematicsEstimator;
#[pymethods]
impl PyForwardKinematicsEstimator {
    #[new]
    #[pyo3(signature = (truss, **settings))]
    fn new(truss: &PyTruss, settings: Option<&Bound<'_, PyDict>>) -> PyResult<(Self, PyEstimator)> {
        let config: ForwardKinematicsConfig = self::settings("estimator settings", settings)?;
        let e = ForwardKinematicsEstimator::new(&truss.inner, config).py()?;
        Ok((
            Self,
            PyEstimator {
                truss: truss.clone(),
                inner: Mutex::new(EstimatorKind::Forward(e)),
            },
        ))
    }
}

/// A detection as a dict: roller (label), time, period, gain, standard_error.
pub fn detection_dict<'py>(py: Python<'py>, d: &FailureDetection) -> PyResult<Bound<'py, PyDict>> {
    let out = PyDict::new(py);
    out.set_item("roller", Truss::roller_label(d.roller))?;
    out.set_item("time", d.time)?;
    out.set_item("period", d.period)?;
    out.set_item("gain", d.gain)?;
    out.set_item("standard_error", d.standard_error)?;
    Ok(out)
}

/// Online detection of failed rollers and speed factors from encoder readings.
/// ``FailureDetector(truss, interval=..., ...)`` (settings as ``DetectorConfig`` fields).
#[pyclass(name = "FailureDetector", module = "isotruss", frozen)]
pub struct PyFailureDetector {
    /// Rollers.
    pub rollers: usize,
    /// The Rust detector.
    pub inner: Mutex<FailureDetector>,
}

#[pymethods]
impl PyFailureDetector {
    #[new]
    #[pyo3(signature = (truss, **settings))]
    fn new(truss: &PyTruss, settings: Option<&Bound<'_, PyDict>>) -> PyResult<Self> {
        let config: DetectorConfig = self::settings("detector settings", settings)?;
        let m = truss.inner.num_rollers();
        Ok(Self {
            rollers: m,
            inner: Mutex::new(FailureDetector::new(m, config).py()?),
        })
    }
    /// Start from the readings ``encoders0``.
    fn reset(&self, encoders0: &Bound<'_, PyAny>) -> PyResult<()> {
        let e = arrays::vector(encoders0, "encoders0", self.rollers)?;
        lock(&self.inner, "detector")?.reset(&e).py()
    }
    /// One period: the command applied and the readings after it. Returns the newly flagged
    /// rollers as dicts (``roller`` is the label, e.g. ``"R1"``).
    fn update<'py>(
        &self,
        py: Python<'py>,
        command: &Bound<'py, PyAny>,
        encoders: &Bound<'py, PyAny>,
        dt: f64,
    ) -> PyResult<Vec<Bound<'py, PyDict>>> {
        let u = arrays::vector(command, "command", self.rollers)?;
        let e = arrays::vector(encoders, "encoders", self.rollers)?;
        let new = lock(&self.inner, "detector")?.update(&u, &e, dt).py()?;
        new.iter().map(|d| detection_dict(py, d)).collect()
    }
    /// Rollers flagged failed so far, 1-based labels.
    #[getter]
    fn failed(&self) -> PyResult<Vec<usize>> {
        Ok(lock(&self.inner, "detector")?
            .failed()
            .iter()
            .map(|i| i + 1)
            .collect())
    }
    /// Speed factors to compensate, ``(m,)`` (1 where unknown or not confident).
    #[getter]
    fn compensation<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let c: DVector<f64> = lock(&self.inner, "detector")?.compensation();
        Ok(arrays::out1(py, &c))
    }
}

/// Add the control classes to the module.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyController>()?;
    m.add_class::<PyEstimator>()?;
    m.add_class::<PyOpenLoopEstimator>()?;
    m.add_class::<PyForwardKinematicsEstimator>()?;
    m.add_class::<PyFailureDetector>()?;
    Ok(())
}
