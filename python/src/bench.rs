//! `isotruss._isotruss.BenchProblem` and `bench_summary`: the benchmark suite's problems
//! (truss-ctl `bench::suite`) for Python solvers. The problem data, the measurements of a
//! point (objective, violation by truss-opt) and the success rule are the suite's own, so a
//! Python solver is judged exactly as the Rust backends are.

use std::sync::Arc;
use std::time::Duration;

use nalgebra::{DMatrix, DVector};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use solvers::truss_opt::{NlpProblem, Problem, Status};
use truss_ctl::bench::suite::problem::{load_hs, ProblemFile, ProblemSpec, SuiteProblem};
use truss_ctl::bench::suite::report::summarise;
use truss_ctl::bench::suite::run::{
    checked_step_problem, run_problem, verdict, Instance, Record, RunOptions,
};
use truss_ctl::bench::suite::HsProblem;
use truss_model::Truss;

use crate::arrays;
use crate::errors::{ProblemError, PyResultExt};
use crate::problem::ProblemCell;

enum Inner {
    Step(ProblemCell),
    Hs(Box<HsProblem>),
}

/// One problem of the benchmark suite, as recorded in a problem file (``truss bench --suite
/// --write-problems DIR``): its data for a solver, and truss-opt's measurement of a point.
#[pyclass(name = "BenchProblem", module = "isotruss")]
pub struct PyBenchProblem {
    spec: SuiteProblem,
    inner: Inner,
}

fn suite_err(e: impl std::fmt::Display) -> PyErr {
    ProblemError::new_err(e.to_string())
}

impl PyBenchProblem {
    fn build(spec: SuiteProblem) -> PyResult<Self> {
        let inner = match &spec.spec {
            ProblemSpec::Hs(h) => Inner::Hs(Box::new(load_hs(h).map_err(suite_err)?)),
            ProblemSpec::Step(s) => {
                let truss = Arc::new(truss_model::named(&s.truss).py()?);
                let cell = ProblemCell::try_new(truss, |t: &Arc<Truss>| {
                    checked_step_problem(&spec, t).map_err(suite_err)
                })?;
                Inner::Step(cell)
            }
        };
        Ok(Self { spec, inner })
    }

    fn nlp(&self) -> &dyn NlpProblem {
        match &self.inner {
            Inner::Step(c) => c.borrow_dependent() as &Problem as &dyn NlpProblem,
            Inner::Hs(h) => &h.nlp,
        }
    }

    fn instance(&self) -> Instance<'_, '_> {
        match &self.inner {
            Inner::Step(c) => Instance::Step(c.borrow_dependent()),
            Inner::Hs(h) => Instance::Hs(h),
        }
    }

    fn constant(&self) -> f64 {
        match &self.inner {
            Inner::Step(_) => 0.0,
            Inner::Hs(h) => h.constant,
        }
    }

    fn point(&self, z: &Bound<'_, PyAny>) -> PyResult<DVector<f64>> {
        arrays::vector(z, "z", self.nlp().num_vars())
    }
}

#[pymethods]
impl PyBenchProblem {
    /// Every problem of a problem file within ``size_cap`` triangles, checked as the suite
    /// checks it (version, truss, pieces).
    #[staticmethod]
    #[pyo3(signature = (path, size_cap = 100))]
    fn load(path: std::path::PathBuf, size_cap: usize) -> PyResult<Vec<Self>> {
        let file = ProblemFile::read(&path).map_err(suite_err)?;
        file.problems
            .into_iter()
            .filter(|p| p.triangles() <= size_cap)
            .map(Self::build)
            .collect()
    }

    /// Problem id, "hs/HS71".
    #[getter]
    fn id(&self) -> &str {
        &self.spec.id
    }
    /// Subset.
    #[getter]
    fn subset(&self) -> &str {
        &self.spec.subset
    }
    /// "step" or "hs".
    #[getter]
    fn kind(&self) -> &'static str {
        match self.spec.spec {
            ProblemSpec::Step(_) => "step",
            ProblemSpec::Hs(_) => "hs",
        }
    }
    /// Number of variables n.
    #[getter]
    fn num_vars(&self) -> usize {
        self.nlp().num_vars()
    }
    /// The start: zero for a step problem, the standard start for an HS problem.
    #[getter]
    fn start<'py>(&self, py: Python<'py>) -> Bound<'py, numpy::PyArray1<f64>> {
        arrays::out1(py, &self.instance().start())
    }
    /// Best known objective (None: no verified solution known).
    #[getter]
    fn best_known(&self) -> Option<f64> {
        self.spec.best_known.as_ref().map(|b| b.objective)
    }
    /// The linear data: ``P, q, A_eq, b_eq, A_in, b_in`` (objective ½zᵀPz + qᵀz + f(z),
    /// ``A_eq z = b_eq``, ``A_in z ≤ b_in``), the counts ``num_ineq`` (g(z) ≥ 0) and
    /// ``num_eq`` (h(z) = 0) and ``nonlinear_objective``.
    fn data<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let p = self.nlp();
        let d = PyDict::new(py);
        d.set_item("P", arrays::out2(py, p.p()))?;
        d.set_item("q", arrays::out1(py, p.q()))?;
        d.set_item("A_eq", arrays::out2(py, p.a_eq()))?;
        d.set_item("b_eq", arrays::out1(py, p.b_eq()))?;
        d.set_item("A_in", arrays::out2(py, p.a_ineq()))?;
        d.set_item("b_in", arrays::out1(py, p.b_ineq()))?;
        d.set_item("num_ineq", p.num_nonlinear())?;
        d.set_item("num_eq", p.num_nonlinear_eq())?;
        d.set_item("nonlinear_objective", p.has_nonlinear_objective())?;
        Ok(d)
    }
    /// ``(f(z), ∇f(z))``: the whole objective (an HS problem's with its constant).
    fn objective<'py>(
        &self,
        py: Python<'py>,
        z: &Bound<'_, PyAny>,
    ) -> PyResult<(f64, Bound<'py, numpy::PyArray1<f64>>)> {
        let z = self.point(z)?;
        let p = self.nlp();
        let f = p.total_objective(&z).py()? + self.constant();
        let g = p.total_gradient(&z).py()?;
        Ok((f, arrays::out1(py, &g)))
    }
    /// ``(g(z), J_g(z))`` of the nonlinear inequalities g(z) ≥ 0.
    fn ineq<'py>(
        &self,
        py: Python<'py>,
        z: &Bound<'_, PyAny>,
    ) -> PyResult<(
        Bound<'py, numpy::PyArray1<f64>>,
        Bound<'py, numpy::PyArray2<f64>>,
    )> {
        let z = self.point(z)?;
        let p = self.nlp();
        let (m, n) = (p.num_nonlinear(), p.num_vars());
        let (mut g, mut j) = (DVector::zeros(m), DMatrix::zeros(m, n));
        p.nonlinear(&z, &mut g, &mut j).py()?;
        Ok((arrays::out1(py, &g), arrays::out2(py, &j)))
    }
    /// ``(h(z), J_h(z))`` of the nonlinear equalities h(z) = 0.
    fn eq<'py>(
        &self,
        py: Python<'py>,
        z: &Bound<'_, PyAny>,
    ) -> PyResult<(
        Bound<'py, numpy::PyArray1<f64>>,
        Bound<'py, numpy::PyArray2<f64>>,
    )> {
        let z = self.point(z)?;
        let p = self.nlp();
        let (m, n) = (p.num_nonlinear_eq(), p.num_vars());
        let (mut h, mut j) = (DVector::zeros(m), DMatrix::zeros(m, n));
        p.nonlinear_eq(&z, &mut h, &mut j).py()?;
        Ok((arrays::out1(py, &h), arrays::out2(py, &j)))
    }
    /// ``(objective, max_violation)`` of a point, measured by truss-opt as the suite does
    /// for its backends (a step problem: every piece's own measure, the barrier by a fresh
    /// SVD at x⁺; an HS problem: every row). A non-finite z is infinitely violated.
    fn measure(&self, z: &Bound<'_, PyAny>) -> PyResult<(f64, f64)> {
        let p = self.nlp();
        let z = match arrays::vector(z, "z", p.num_vars()) {
            Ok(z) => z,
            Err(_) => return Ok((f64::INFINITY, f64::INFINITY)),
        };
        let v = match &self.inner {
            Inner::Step(c) => c
                .borrow_dependent()
                .verify(&z)
                .py()?
                .iter()
                .map(|v| {
                    if v.worst.is_nan() {
                        f64::INFINITY
                    } else {
                        v.worst
                    }
                })
                .fold(0.0, f64::max),
            Inner::Hs(h) => h.nlp.max_violation(&z).py()?,
        };
        let f = p.total_objective(&z).py()? + self.constant();
        Ok((
            if f.is_nan() { f64::INFINITY } else { f },
            if v.is_nan() { f64::INFINITY } else { v },
        ))
    }
    /// Whether the problem is proven infeasible (its file carries a certificate, checked
    /// when loaded): a solver succeeds on it by reporting ``"infeasible"``.
    #[getter]
    fn infeasible(&self) -> bool {
        self.spec.infeasible.is_some()
    }
    /// The success rule at each accuracy (low 1e-3, medium 1e-6, high 1e-9) for a point
    /// measured as ``(objective, max_violation)`` and the status the solver claimed: on a
    /// problem with a best known objective the point is judged, on a problem proven
    /// infeasible only the claim ``"infeasible"`` succeeds; all False without either.
    #[pyo3(signature = (objective, max_violation, claimed_status = None))]
    fn success(
        &self,
        objective: f64,
        max_violation: f64,
        claimed_status: Option<&str>,
    ) -> Vec<bool> {
        let claimed = if claimed_status == Some(Status::Infeasible.as_str()) {
            Status::Infeasible
        } else {
            Status::NumericalFailure
        };
        verdict(&self.spec, claimed, objective, max_violation)
    }
    /// One isotruss backend on this problem, as ``truss bench --suite`` runs it: a record
    /// (dict) with the keys of the suite's records.
    #[pyo3(signature = (solver, repeats = 3, time_limit = 1.0))]
    fn run_backend<'py>(
        &self,
        py: Python<'py>,
        solver: &str,
        repeats: usize,
        time_limit: f64,
    ) -> PyResult<Bound<'py, PyAny>> {
        let mut backend = solvers::backend(solver).py()?;
        let options = RunOptions {
            repeats: repeats.max(1),
            time_limit: Duration::from_secs_f64(time_limit.max(0.0)),
            ..RunOptions::default()
        };
        let record = run_problem(&self.spec, self.instance(), backend.as_mut(), &options);
        pythonize::pythonize(py, &record).map_err(suite_err)
    }
    fn __repr__(&self) -> String {
        format!(
            "BenchProblem({}, n={})",
            self.spec.id,
            self.nlp().num_vars()
        )
    }
}

/// The suite's summaries (per solver: success rates, claimed-but-unverified counts, shifted
/// geometric means, performance profiles, wins) of records given as JSON, the format of
/// ``BenchProblem.run_backend`` and of ``truss bench --suite --json``'s ``records``.
#[pyfunction]
#[pyo3(signature = (records_json, solvers, time_limit = 1.0))]
pub fn bench_summary(
    records_json: &str,
    solvers: Vec<String>,
    time_limit: f64,
) -> PyResult<String> {
    let records: Vec<Record> = serde_json::from_str(records_json).map_err(suite_err)?;
    let options = RunOptions {
        time_limit: Duration::from_secs_f64(time_limit.max(0.0)),
        ..RunOptions::default()
    };
    let summary = summarise(&records, &solvers, &options, |_| true);
    serde_json::to_string(&summary).map_err(suite_err)
}

/// Add the class and the function to the module.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyBenchProblem>()?;
    m.add_function(wrap_pyfunction!(bench_summary, m)?)?;
    Ok(())
}
