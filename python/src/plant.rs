//! Plants: `isotruss.SimulatedPlant` (the Rust simulated robot) and the adaptor that lets any
//! Python object with the plant protocol (`apply(roller_velocities, dt)`, `encoders()`,
//! optional `positions()`) stand in for it. The GIL is held only inside those callbacks.

use std::sync::Mutex;

use nalgebra::DVector;
use numpy::PyArray1;
use pyo3::prelude::*;
use truss_ctl::{
    EdgeBowing, Plant, PlantError, SimulatedPlant, SimulatedPlantConfig, SpeedFactor, TimedFailure,
};

use crate::arrays;
use crate::errors::lock;
use crate::errors::PyResultExt;
use crate::truss::PyTruss;

/// The simulated robot (docs/conventions.md §3): roller displacements d integrated in
/// substeps, lengths L₀ + Bᵀd realised as positions, per-roller failures (1-based labels,
/// from the start or at a time), speed factors, first-order motor lag, quantised and noisy
/// encoders (seeded) and optional edge bowing.
#[pyclass(name = "SimulatedPlant", module = "isotruss", frozen)]
pub struct PySimulatedPlant {
    /// The truss wrapper.
    pub truss: PyTruss,
    /// The Rust plant.
    pub inner: Mutex<SimulatedPlant>,
}

#[pymethods]
impl PySimulatedPlant {
    #[new]
    #[pyo3(signature = (truss, failed = Vec::new(), failures_at = Vec::new(), speed_factors = Vec::new(), motor_time_constant = 0.0, encoder_step = 0.0, encoder_noise = 0.0, seed = 0, bowing = Vec::new(), substeps = 10, realise_tolerance = 1e-12))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        truss: &PyTruss,
        failed: Vec<usize>,
        failures_at: Vec<(usize, f64)>,
        speed_factors: Vec<(usize, f64)>,
        motor_time_constant: f64,
        encoder_step: f64,
        encoder_noise: f64,
        seed: u64,
        bowing: Vec<(usize, f64)>,
        substeps: usize,
        realise_tolerance: f64,
    ) -> PyResult<Self> {
        let one = |label: usize| truss.indices(&[label]).map(|v| v[0]);
        let config = SimulatedPlantConfig {
            failed: truss.indices(&failed)?,
            failures_at: failures_at
                .iter()
                .map(|&(r, time)| {
                    Ok(TimedFailure {
                        roller: one(r)?,
                        time,
                    })
                })
                .collect::<PyResult<_>>()?,
            speed_factors: speed_factors
                .iter()
                .map(|&(r, factor)| {
                    Ok(SpeedFactor {
                        roller: one(r)?,
                        factor,
                    })
                })
                .collect::<PyResult<_>>()?,
            motor_time_constant,
            encoder_step,
            encoder_noise,
            seed,
            bowing: bowing
                .iter()
                .map(|&(edge, fraction)| EdgeBowing { edge, fraction })
                .collect(),
            substeps,
            realise_tolerance,
            ..SimulatedPlantConfig::default()
        };
        let plant = SimulatedPlant::new(&truss.inner, config).py()?;
        Ok(Self {
            truss: truss.clone(),
            inner: Mutex::new(plant),
        })
    }

    /// Apply roller velocities ``(m,)`` (m/s) for ``dt`` seconds. The GIL is released.
    fn apply(&self, py: Python<'_>, roller_velocities: &Bound<'_, PyAny>, dt: f64) -> PyResult<()> {
        let u = arrays::vector(
            roller_velocities,
            "roller_velocities",
            self.truss.inner.num_rollers(),
        )?;
        let mut guard = lock(&self.inner, "plant")?;
        let p: &mut SimulatedPlant = &mut guard;
        py.allow_threads(|| p.apply(&u, dt)).py()
    }
    /// Encoder readings ``(m,)`` (m).
    fn encoders<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray1<f64>>> {
        Ok(arrays::out1(py, lock(&self.inner, "plant")?.encoders()))
    }
    /// True pose ``(D·N,)`` (ground truth).
    fn positions<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray1<f64>>> {
        Ok(arrays::out1(py, lock(&self.inner, "plant")?.pose()))
    }
    /// True roller displacements d ``(m,)``.
    fn roller_displacements<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray1<f64>>> {
        Ok(arrays::out1(
            py,
            lock(&self.inner, "plant")?.roller_displacements(),
        ))
    }
    /// Simulated time (s).
    #[getter]
    fn time(&self) -> PyResult<f64> {
        Ok(lock(&self.inner, "plant")?.time())
    }
}

/// A Python object with the plant protocol, seen from Rust as a [`Plant`].
///
/// A Python exception raised by a callback (or a malformed return value) is kept in
/// `error` and the call fails with a [`PlantError`], which stops the loop; the caller then
/// re-raises the original exception.
pub struct PyPlant {
    obj: Py<PyAny>,
    rollers: usize,
    coords: usize,
    has_positions: bool,
    encoders: DVector<f64>,
    pose: DVector<f64>,
    time: f64,
    /// The first Python exception raised by the plant.
    pub error: Option<PyErr>,
}

impl PyPlant {
    /// Wrap `obj`, reading its first encoder sample (and pose, if it has `positions()`).
    pub fn new(
        obj: &Bound<'_, PyAny>,
        truss: &truss_model::Truss,
        x0: DVector<f64>,
    ) -> PyResult<Self> {
        let mut p = Self {
            obj: obj.clone().unbind(),
            rollers: truss.num_rollers(),
            coords: truss.num_coords(),
            has_positions: obj.hasattr("positions")?,
            encoders: DVector::zeros(truss.num_rollers()),
            pose: x0,
            time: 0.0,
            error: None,
        };
        p.read(obj.py())?;
        Ok(p)
    }

    fn read(&mut self, py: Python<'_>) -> PyResult<()> {
        let obj = self.obj.bind(py);
        self.encoders = arrays::vector(
            &obj.call_method0("encoders")?,
            "plant.encoders()",
            self.rollers,
        )?;
        if self.has_positions {
            self.pose = arrays::vector(
                &obj.call_method0("positions")?,
                "plant.positions()",
                self.coords,
            )?;
        }
        Ok(())
    }

    /// Whether the plant reports its true pose.
    pub fn has_positions(&self) -> bool {
        self.has_positions
    }
}

impl Plant for PyPlant {
    fn apply(&mut self, roller_velocity: &DVector<f64>, dt: f64) -> Result<(), PlantError> {
        let result = Python::with_gil(|py| -> PyResult<()> {
            let u = arrays::out1(py, roller_velocity);
            self.obj.bind(py).call_method1("apply", (u, dt))?;
            self.read(py)
        });
        match result {
            Ok(()) => {
                self.time += dt;
                Ok(())
            }
            Err(e) => {
                let reason = e.to_string().replace('\n', "; ");
                self.error.get_or_insert(e);
                Err(PlantError::InvalidConfig {
                    field: "python plant",
                    reason,
                })
            }
        }
    }
    fn encoders(&self) -> &DVector<f64> {
        &self.encoders
    }
    fn pose(&self) -> Option<&DVector<f64>> {
        self.has_positions.then_some(&self.pose)
    }
    fn roller_displacements(&self) -> Option<&DVector<f64>> {
        None
    }
    fn time(&self) -> f64 {
        self.time
    }
}
