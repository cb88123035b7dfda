//! `isotruss.Problem`, `isotruss.solve` and `isotruss.Solution`: the per-step problem,
//! composed from pieces or as the paper/controller state it, solved by a registry backend.

use std::sync::{Arc, Mutex};
use std::time::Instant;

use nalgebra::DVector;
use numpy::PyArray1;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use self_cell::self_cell;
use solvers::truss_opt::{
    Barrier, LengthRateObjective, NlpSolver, Prediction, Problem, Solution, StepInput,
};
use truss_ctl::ControllerConfig;
use truss_model::Truss;

use crate::arrays;
use crate::errors::PyResultExt;
use crate::pieces::{PieceSpec, PyPiece};
use crate::truss::PyTruss;

type Dependent<'a> = Problem<'a>;

self_cell!(
    /// A Rust problem together with the truss it borrows.
    pub struct ProblemCell {
        owner: Arc<Truss>,
        #[covariant]
        dependent: Dependent,
    }
    impl {Debug}
);

/// The controller settings of `kwargs` (keys as `ControllerConfig` fields), defaults elsewhere.
pub fn controller_config(kwargs: Option<&Bound<'_, PyDict>>) -> PyResult<ControllerConfig> {
    match kwargs {
        None => Ok(ControllerConfig::default()),
        Some(d) => pythonize::depythonize(d.as_any())
            .map_err(|e| PyValueError::new_err(format!("controller settings: {e}"))),
    }
}

/// The per-step optimisation problem (docs/conventions.md §2):
/// ``minimise ‖R ẋ‖² + k_f ΔLᵀ R ẋ`` subject to the pieces.
///
/// Build it with ``Problem(truss, [Motion(), RigidBody(), LoopClosure(), BrokenRollers([1]),
/// Barrier()], k_f=1.0)``, ``Problem.paper(truss, broken=[1])`` (the paper's Eq. 11, Euler
/// prediction) or ``Problem.controller(truss, broken=[1], **settings)`` (the controller's and
/// ``truss step``'s problem). Then ``problem.set_state(x, velocity)`` and
/// ``isotruss.solve(problem)``.
#[pyclass(name = "Problem", module = "isotruss")]
pub struct PyProblem {
    /// The truss wrapper (for shapes and labels).
    pub truss: PyTruss,
    /// The Rust problem.
    pub cell: ProblemCell,
    /// The barrier's settings, if the problem has one (for `barrier_values`).
    barrier: Option<Barrier>,
    names: Vec<String>,
}

impl PyProblem {
    fn from_problem(
        truss: &PyTruss,
        barrier: Option<Barrier>,
        build: impl for<'a> FnOnce(&'a Truss) -> PyResult<Problem<'a>>,
    ) -> PyResult<Self> {
        let cell = ProblemCell::try_new(truss.inner.clone(), |t| build(t))?;
        let names = cell
            .borrow_dependent()
            .pieces()
            .iter()
            .map(|p| p.name().to_string())
            .collect();
        Ok(Self {
            truss: truss.clone(),
            cell,
            barrier,
            names,
        })
    }

    /// The Rust problem.
    pub fn problem(&self) -> &Problem<'_> {
        self.cell.borrow_dependent()
    }
}

#[pymethods]
impl PyProblem {
    #[new]
    #[pyo3(signature = (truss, pieces, k_f = ::solvers::truss_opt::defaults::K_F), text_signature = "(truss, pieces, k_f=1.0)")]
    fn new(truss: &PyTruss, pieces: Vec<PyRef<'_, PyPiece>>, k_f: f64) -> PyResult<Self> {
        let specs: Vec<PieceSpec> = pieces.iter().map(|p| p.spec.clone()).collect();
        let objective = LengthRateObjective::with_k_f(k_f).py()?;
        let barrier = specs.iter().rev().find_map(|s| match s {
            PieceSpec::Barrier(s, a, p) => Barrier::new(*s, *a).ok().map(|b| b.with_prediction(*p)),
            _ => None,
        });
        Self::from_problem(truss, barrier, |t| {
            let mut p = Problem::new(t).with_objective(objective);
            for s in &specs {
                p.push(s.build(t)?);
            }
            Ok(p)
        })
    }

    /// The paper's problem as stated (Eq. 11): motion, rigid body, loop closure, the broken
    /// rollers (1-based labels) and the DTCBF with σ_min = 0.05, α = 0.2 and the Euler
    /// prediction.
    #[staticmethod]
    #[pyo3(signature = (truss, broken = Vec::new()), text_signature = "(truss, broken=())")]
    fn paper(truss: &PyTruss, broken: Vec<usize>) -> PyResult<Self> {
        let failed = truss.indices(&broken)?;
        let barrier = Barrier::default().with_prediction(Prediction::Euler);
        Self::from_problem(truss, Some(barrier), |t| Ok(Problem::paper(t, failed)))
    }

    /// The controller's step problem (and ``truss step``'s) for the broken rollers (1-based)
    /// and controller settings given as keywords: ``dt``, ``k_f``, ``barrier``,
    /// ``sigma_min``, ``alpha``, ``prediction`` (``"kinematic"``/``"euler"``),
    /// ``speed_limit``, ``soft_motion``, ``target_speed``.
    #[staticmethod]
    #[pyo3(signature = (truss, broken = Vec::new(), **settings), text_signature = "(truss, broken=(), **settings)")]
    fn controller(
        truss: &PyTruss,
        broken: Vec<usize>,
        settings: Option<&Bound<'_, PyDict>>,
    ) -> PyResult<Self> {
        let failed = truss.indices(&broken)?;
        let config = controller_config(settings)?;
        let barrier = if config.barrier {
            Some(
                Barrier::new(config.sigma_min, config.alpha)
                    .py()?
                    .with_prediction(config.prediction),
            )
        } else {
            None
        };
        Self::from_problem(truss, barrier, |t| {
            truss_ctl::control::build_problem(t, &config, &failed).py()
        })
    }

    /// Set the state of the step: pose ``x`` (``(D·N,)`` or ``(N, D)``), target velocity
    /// ``velocity`` (``(D,)``, m/s) and period ``dt`` (s). Assembles every piece.
    #[pyo3(signature = (x, velocity, dt = ::solvers::truss_opt::defaults::DT), text_signature = "(self, x, velocity, dt=0.5)")]
    fn set_state(
        &mut self,
        py: Python<'_>,
        x: &Bound<'_, PyAny>,
        velocity: &Bound<'_, PyAny>,
        dt: f64,
    ) -> PyResult<()> {
        let t = &self.truss.inner;
        let input = StepInput {
            x: arrays::pose(x, "x", t.num_vertices(), t.dim())?,
            dt,
            target_velocity: arrays::vector(velocity, "velocity", t.dim())?,
        };
        let cell = &mut self.cell;
        py.allow_threads(|| cell.with_dependent_mut(|_, p| p.set_state(&input)))
            .py()
    }

    /// The truss.
    #[getter]
    fn truss(&self) -> PyTruss {
        self.truss.clone()
    }
    /// Piece names, in order.
    #[getter]
    fn pieces(&self) -> Vec<String> {
        self.names.clone()
    }
    /// Number of variables (ẋ, then any slack).
    #[getter]
    fn num_vars(&self) -> usize {
        self.problem().num_vars()
    }
    /// Whether ``set_state`` has assembled the problem.
    #[getter]
    fn is_assembled(&self) -> bool {
        self.problem().is_assembled()
    }

    /// Barrier values at the assembled state for a step ``xdot``: ``{"h_before", "h_after",
    /// "bound"}`` as in ``truss step --json``, or ``None`` without a barrier.
    fn barrier_values<'py>(
        &self,
        py: Python<'py>,
        xdot: &Bound<'py, PyAny>,
    ) -> PyResult<Option<Bound<'py, PyDict>>> {
        let Some(b) = &self.barrier else {
            return Ok(None);
        };
        let xdot = arrays::vector(xdot, "xdot", self.truss.inner.num_coords())?;
        let ctx = self.problem().context().py()?;
        let h_before = b.h_now(ctx).py()?;
        let h_after = b.h_next(ctx, &xdot).py()?;
        let d = PyDict::new(py);
        d.set_item("h_before", h_before)?;
        d.set_item("h_after", h_after)?;
        d.set_item("bound", (1.0 - b.alpha()) * h_before)?;
        Ok(Some(d))
    }

    fn __repr__(&self) -> String {
        format!(
            "Problem({:?}, pieces={:?})",
            self.truss.inner.name(),
            self.names
        )
    }
}

/// A verified solution of one step (truss-opt measures every piece itself).
#[pyclass(name = "Solution", module = "isotruss", frozen)]
pub struct PySolution {
    /// The Rust solution.
    pub inner: Solution,
    /// Wall time of the Rust `NlpSolver::solve` call (backend and verification), s; `None`
    /// for a solution from the controller.
    pub step_time: Option<f64>,
}

#[pymethods]
impl PySolution {
    /// Backend name.
    #[getter]
    fn solver(&self) -> &str {
        &self.inner.backend
    }
    /// Verified status: ``solved``, ``almost_solved``, ``infeasible``, ``iteration_limit``,
    /// ``numerical_failure`` or ``constraint_violation``.
    #[getter]
    fn status(&self) -> &'static str {
        self.inner.status.as_str()
    }
    /// The status the backend claimed.
    #[getter]
    fn claimed_status(&self) -> &'static str {
        self.inner.claimed_status.as_str()
    }
    /// Whether the step may be applied (solved or almost solved).
    #[getter]
    fn solved(&self) -> bool {
        self.inner.status.is_solved()
    }
    /// Joint velocity ẋ*, ``(D·N,)`` (m/s).
    #[getter]
    fn xdot<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        arrays::out1(py, &self.inner.xdot)
    }
    /// All variables z (ẋ, then any slack).
    #[getter]
    fn z<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        arrays::out1(py, &self.inner.z)
    }
    /// Roller velocities ḋ* = (Bᵀ)⁺R ẋ*, ``(m,)`` (m/s), R1 first.
    #[getter]
    fn roller_velocities<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        arrays::out1(py, &self.inner.roller_velocities)
    }
    /// Objective value.
    #[getter]
    fn objective(&self) -> f64 {
        self.inner.objective
    }
    /// Backend iterations.
    #[getter]
    fn iterations(&self) -> usize {
        self.inner.iterations
    }
    /// Backend wall time (s).
    #[getter]
    fn solve_time(&self) -> f64 {
        self.inner.solve_time.as_secs_f64()
    }
    /// Wall time (s) of the whole Rust step call ``isotruss.solve`` wraps (backend
    /// construction when the solver is given by name, the solve, then truss-opt's
    /// verification); ``None`` for a controller's solution. The benchmark
    /// (python/benchmarks) subtracts it from the Python call's time.
    #[getter]
    fn step_time(&self) -> Option<f64> {
        self.step_time
    }
    /// Worst violation over all pieces.
    #[getter]
    fn max_violation(&self) -> f64 {
        self.inner.max_violation
    }
    /// Worst violation per piece, ``{name: value}`` in piece order.
    #[getter]
    fn violations<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        for v in &self.inner.violations {
            d.set_item(&v.piece, v.worst)?;
        }
        Ok(d)
    }
    fn __repr__(&self) -> String {
        format!(
            "Solution({}: {}, objective {:.6e}, {} iterations)",
            self.inner.backend, self.inner.status, self.inner.objective, self.inner.iterations
        )
    }
}

/// One backend, kept across steps as a Rust controller keeps its backend:
/// ``Solver("nlopt-slsqp").solve(problem)``. ``isotruss.solve(problem, "name")`` builds a
/// fresh one per call instead (as ``truss step`` does).
#[pyclass(name = "Solver", module = "isotruss", frozen)]
pub struct PySolver {
    name: &'static str,
    inner: Mutex<Box<dyn NlpSolver>>,
}

#[pymethods]
impl PySolver {
    #[new]
    fn new(name: &str) -> PyResult<Self> {
        let inner = ::solvers::backend(name).py()?;
        let name = ::solvers::available()
            .into_iter()
            .find(|n| *n == name)
            .unwrap_or("unknown");
        Ok(Self {
            name,
            inner: Mutex::new(inner),
        })
    }
    /// Registry name.
    #[getter]
    fn name(&self) -> &'static str {
        self.name
    }
    /// Solve ``problem`` (see ``isotruss.solve``).
    #[pyo3(signature = (problem, warm_start = None))]
    fn solve(
        &self,
        py: Python<'_>,
        problem: PyRef<'_, PyProblem>,
        warm_start: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<PySolution> {
        let mut guard = crate::errors::lock(&self.inner, "solver")?;
        run(py, Backend::Kept(&mut guard), &problem, warm_start)
    }
    fn __repr__(&self) -> String {
        format!("Solver({:?})", self.name)
    }
}

/// Which backend a call uses: one the caller keeps, or one built for this call by name.
enum Backend<'a> {
    Kept(&'a mut Box<dyn NlpSolver>),
    ByName(&'a str),
}

/// The Rust step, timed, with the GIL released: `backend.solve(problem, warm)` for a kept
/// backend; for a name, what `truss step` does: build the backend, solve, drop the backend.
fn run(
    py: Python<'_>,
    backend: Backend<'_>,
    problem: &PyProblem,
    warm_start: Option<&Bound<'_, PyAny>>,
) -> PyResult<PySolution> {
    let p = problem.problem();
    let warm: Option<DVector<f64>> = match warm_start {
        Some(w) => Some(arrays::vector(w, "warm_start", p.num_vars())?),
        None => None,
    };
    let (inner, elapsed) = py.allow_threads(|| {
        let t0 = Instant::now();
        let s = match backend {
            Backend::Kept(b) => Ok(b.solve(p, warm.as_ref())),
            Backend::ByName(name) => ::solvers::backend(name).map(|mut b| {
                let s = b.solve(p, warm.as_ref());
                drop(b);
                s
            }),
        };
        (s, t0.elapsed())
    });
    Ok(PySolution {
        inner: inner.py()?.py()?,
        step_time: Some(elapsed.as_secs_f64()),
    })
}

/// Solve an assembled problem with the backend ``solver``: a name from ``solvers()`` (a fresh
/// backend for this call, as ``truss step`` uses) or a ``Solver`` (kept across calls),
/// optionally warm-started from ``warm_start`` (``(num_vars,)``). The GIL is released while
/// the backend runs. A failed solve is a status, not an exception.
#[pyfunction]
#[pyo3(signature = (problem, solver = None, warm_start = None), text_signature = "(problem, solver='sqp-clarabel', warm_start=None)")]
pub fn solve(
    py: Python<'_>,
    problem: PyRef<'_, PyProblem>,
    solver: Option<&Bound<'_, PyAny>>,
    warm_start: Option<&Bound<'_, PyAny>>,
) -> PyResult<PySolution> {
    if let Some(kept) = solver.and_then(|s| s.downcast::<PySolver>().ok()) {
        let kept = kept.get();
        let mut guard = crate::errors::lock(&kept.inner, "solver")?;
        return run(py, Backend::Kept(&mut guard), &problem, warm_start);
    }
    let name: String = match solver {
        None => ::solvers::DEFAULT_BACKEND.to_string(),
        Some(s) => s.extract().map_err(|_| {
            PyValueError::new_err("solver: expected a backend name or an isotruss.Solver")
        })?,
    };
    // By name, the Rust step is what `truss step` does (build, solve, drop the backend), all
    // of it inside `step_time`, so the benchmark's difference is the binding alone.
    run(py, Backend::ByName(&name), &problem, warm_start)
}

/// Names of the backends compiled into this build, in registry order.
#[pyfunction]
#[pyo3(name = "solvers")]
pub fn list_solvers() -> Vec<&'static str> {
    ::solvers::available()
}

/// Add the problem classes and functions to the module.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyProblem>()?;
    m.add_class::<PySolution>()?;
    m.add_class::<PySolver>()?;
    m.add_function(wrap_pyfunction!(solve, m)?)?;
    m.add_function(wrap_pyfunction!(list_solvers, m)?)?;
    m.add("DEFAULT_SOLVER", solvers::DEFAULT_BACKEND)?;
    Ok(())
}
