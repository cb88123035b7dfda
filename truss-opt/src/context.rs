//! The per-step context shared by every piece: the state, the period and the kinematic
//! quantities at x_k computed once per step.

use nalgebra::{DMatrix, DVector};
use truss_model::{RigiditySpectrum, Truss};

use crate::{OptError, Result};

/// What changes from one control step to the next.
#[derive(Debug, Clone, PartialEq)]
pub struct StepInput {
    /// Current pose x_k (D·N, m).
    pub x: DVector<f64>,
    /// Control period Δt (s). Default 0.5.
    pub dt: f64,
    /// Commanded target-vertex velocity b_move (D, m/s), read by the motion pieces.
    pub target_velocity: DVector<f64>,
}

impl StepInput {
    /// A step input with the Default period Δt = 0.5 s.
    pub fn new(x: DVector<f64>, target_velocity: DVector<f64>) -> Self {
        Self {
            x,
            dt: crate::defaults::DT,
            target_velocity,
        }
    }
}

/// Quantities at x_k (docs/conventions.md §2), computed once per step by [`crate::Problem::set_state`].
#[derive(Debug, Clone)]
pub struct StepContext<'a> {
    /// The truss.
    pub truss: &'a Truss,
    /// Pose x_k (D·N, m).
    pub x: DVector<f64>,
    /// Period Δt (s).
    pub dt: f64,
    /// Commanded target velocity b_move (D, m/s).
    pub target_velocity: DVector<f64>,
    /// R(x_k) (N_L × D·N).
    pub rigidity: DMatrix<f64>,
    /// (Bᵀ)⁺ R(x_k) (active rollers × D·N): ḋ = this · ẋ.
    pub inverse_kinematics: DMatrix<f64>,
    /// L(x_k) (N_L, m).
    pub lengths: DVector<f64>,
    /// ΔL = L(x_k) − L_0 (N_L, m).
    pub delta_lengths: DVector<f64>,
    /// SVD of R(x_k), present when some piece asked for it.
    pub spectrum: Option<RigiditySpectrum>,
}

impl<'a> StepContext<'a> {
    /// Compute the context at `input`; the spectrum only when `with_spectrum`.
    pub fn new(truss: &'a Truss, input: &StepInput, with_spectrum: bool) -> Result<Self> {
        truss.check_pose(&input.x)?;
        if !(input.dt.is_finite() && input.dt > 0.0) {
            return Err(OptError::InvalidParameter {
                name: "dt".into(),
                value: input.dt,
                reason: "the period must be positive and finite".into(),
            });
        }
        if input.target_velocity.len() != truss.dim() {
            return Err(OptError::SizeMismatch {
                what: "target velocity".into(),
                expected: truss.dim(),
                got: input.target_velocity.len(),
            });
        }
        if input.target_velocity.iter().any(|v| !v.is_finite()) {
            return Err(OptError::NonFinite {
                what: "target velocity".into(),
            });
        }
        let rigidity = truss.rigidity_matrix(&input.x)?;
        let lengths = truss.edge_lengths(&input.x)?;
        // (Bᵀ)⁺ R block by block: one small block per tube (truss_model::RollerBlocks).
        let inverse_kinematics = truss.roller_pinv_times(&rigidity)?;
        let delta_lengths = &lengths - truss.nominal_lengths();
        let spectrum = if with_spectrum {
            Some(RigiditySpectrum::from_matrix(
                truss,
                &input.x,
                rigidity.clone(),
            )?)
        } else {
            None
        };
        Ok(Self {
            truss,
            x: input.x.clone(),
            dt: input.dt,
            target_velocity: input.target_velocity.clone(),
            rigidity,
            inverse_kinematics,
            lengths,
            delta_lengths,
            spectrum,
        })
    }

    /// Whether this step takes the large-truss (sparse) path: the truss's
    /// [`truss_model::SpectrumMethod`] resolved by size is sparse (D·N ≥
    /// [`truss_model::SPARSE_MIN_COORDS`] under `Auto`). Below it every assembly and
    /// verification step is the dense one, bit for bit as before.
    pub fn is_sparse(&self) -> bool {
        self.truss.uses_sparse()
    }

    /// The spectrum at x_k, computing nothing (error if no piece asked for it).
    pub fn spectrum(&self) -> Result<&RigiditySpectrum> {
        self.spectrum
            .as_ref()
            .ok_or_else(|| OptError::InconsistentPiece {
                piece: "context".into(),
                reason: "spectrum requested by a piece that did not declare needs_spectrum".into(),
            })
    }
}
