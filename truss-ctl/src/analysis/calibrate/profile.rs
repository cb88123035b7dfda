//! [`PlantProfile`]: a plant file (the table's disturbance profile plus the hardware effects)
//! and the bounded parameters [`Param`] a calibration fits in it.

use std::path::Path;

use serde::{Deserialize, Serialize};
use truss_model::Truss;

use super::CalibrationError;
use crate::analysis::table_one::Disturbance;
use crate::control::plant::{BowingGrowth, EdgeBowing, HardwareEffects, VertexLoad};

/// The load a calibration puts on the target vertex (N, along −y, the paper's worst
/// direction): only compliance × load enters the deflection, so the load is fixed and the
/// compliance fitted.
pub const CALIBRATION_LOAD_N: f64 = 10.0;

/// A simulated robot as a file: what `truss table --plant-config` and
/// `truss track --plant-config` read and `truss calibrate` writes (TOML).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(default, deny_unknown_fields)]
pub struct PlantProfile {
    /// Free text: where the file comes from.
    pub note: String,
    /// Speed errors, motor lag and encoders (drawn per seed as in the table).
    pub disturbance: Disturbance,
    /// Compliance, bowing growth, back-drive, velocity loop and backlash.
    pub effects: HardwareEffects,
}

impl PlantProfile {
    /// Parse a profile from TOML text.
    pub fn from_toml_str(text: &str) -> Result<Self, CalibrationError> {
        toml::from_str(text).map_err(|e| CalibrationError::Parse {
            what: "plant file",
            reason: e.message().to_string(),
        })
    }

    /// Read a profile file and check it against `truss`.
    pub fn from_file(path: &Path, truss: &Truss) -> Result<Self, CalibrationError> {
        let text = std::fs::read_to_string(path).map_err(|e| CalibrationError::Io {
            path: path.display().to_string(),
            reason: e.to_string(),
        })?;
        let profile = Self::from_toml_str(&text).map_err(|e| match e {
            CalibrationError::Parse { reason, .. } => CalibrationError::Parse {
                what: "plant file",
                reason: format!("{}: {reason}", path.display()),
            },
            other => other,
        })?;
        profile.validate(truss)?;
        Ok(profile)
    }

    /// The profile as TOML text.
    pub fn to_toml_string(&self) -> Result<String, CalibrationError> {
        toml::to_string(self).map_err(|e| CalibrationError::Parse {
            what: "plant file",
            reason: e.to_string(),
        })
    }

    /// Check the values against `truss`: the effects' indices and ranges
    /// ([`HardwareEffects::validate`]) and the disturbance's ([`Disturbance::validate`]).
    pub fn validate(&self, truss: &Truss) -> Result<(), CalibrationError> {
        self.effects
            .validate(truss.dim(), truss.num_vertices(), truss.num_edges())
            .map_err(|e| CalibrationError::config("plant file", e.to_string()))?;
        self.disturbance
            .validate()
            .map_err(|e| CalibrationError::config("plant file", e.to_string()))?;
        Ok(())
    }
}

/// A parameter a calibration can fit, with its bounds and physical meaning.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum Param {
    /// Std of each roller's speed factor around 1 (velocity-tracking error), in [0, 0.4].
    SpeedError,
    /// Motor time constant τ (s), in [0, 1].
    MotorLag,
    /// Axial tube compliance c (1/N) under [`CALIBRATION_LOAD_N`] on the target, in [0, 0.02].
    Compliance,
    /// Velocity-loop dead band δ (m/s), in [0, 0.02].
    DeadBand,
    /// Speed-dependent velocity error η (s/m), in [0, 4].
    SpeedDroop,
    /// Backlash b (m), in [0, 0.03].
    Backlash,
    /// Bowing growth rate γ of every edge (1/m), in [0, 0.2].
    BowingGrowth,
    /// Back-drive slip s of failed rollers, in [0, 1].
    FailedSlip,
    /// Bowing fraction of every edge of the tube(s) meeting at the target vertex (the
    /// upper triangle of the testbed, where the paper sees the bowing), in [0, 0.1].
    TargetTubeBowing,
}

impl Param {
    /// Every parameter.
    pub const ALL: [Param; 9] = [
        Param::SpeedError,
        Param::MotorLag,
        Param::Compliance,
        Param::DeadBand,
        Param::SpeedDroop,
        Param::Backlash,
        Param::BowingGrowth,
        Param::FailedSlip,
        Param::TargetTubeBowing,
    ];

    /// Name on the command line and in reports.
    pub fn name(self) -> &'static str {
        match self {
            Param::SpeedError => "speed-error",
            Param::MotorLag => "motor-lag",
            Param::Compliance => "compliance",
            Param::DeadBand => "dead-band",
            Param::SpeedDroop => "speed-droop",
            Param::Backlash => "backlash",
            Param::BowingGrowth => "bowing-growth",
            Param::FailedSlip => "failed-slip",
            Param::TargetTubeBowing => "target-tube-bowing",
        }
    }

    /// Unit of the value.
    pub fn unit(self) -> &'static str {
        match self {
            Param::SpeedError | Param::FailedSlip | Param::TargetTubeBowing => "1",
            Param::MotorLag => "s",
            Param::Compliance => "1/N",
            Param::DeadBand => "m/s",
            Param::SpeedDroop => "s/m",
            Param::Backlash => "m",
            Param::BowingGrowth => "1/m",
        }
    }

    /// Parse a name of [`Param::name`].
    pub fn parse(name: &str) -> Result<Self, CalibrationError> {
        Self::ALL
            .into_iter()
            .find(|p| p.name() == name)
            .ok_or_else(|| {
                CalibrationError::config(
                    "parameter",
                    format!(
                        "unknown parameter {name:?} (known: {})",
                        Self::ALL.map(Param::name).join(", ")
                    ),
                )
            })
    }

    /// Lower and upper bound.
    pub fn bounds(self) -> (f64, f64) {
        match self {
            Param::SpeedError => (0.0, 0.4),
            Param::MotorLag => (0.0, 1.0),
            Param::Compliance => (0.0, 0.02),
            Param::DeadBand => (0.0, 0.02),
            Param::SpeedDroop => (0.0, 4.0),
            Param::Backlash => (0.0, 0.03),
            Param::BowingGrowth => (0.0, 0.2),
            Param::FailedSlip => (0.0, 1.0),
            Param::TargetTubeBowing => (0.0, 0.1),
        }
    }

    /// Whether the parameter changes anything in the cells of `conditions` (the back-drive
    /// slip acts only on failed rollers).
    pub fn acts_on_all_on(self) -> bool {
        self != Param::FailedSlip
    }

    /// The value in `profile`.
    pub fn get(self, profile: &PlantProfile) -> f64 {
        let e = &profile.effects;
        match self {
            Param::SpeedError => profile.disturbance.speed_error,
            Param::MotorLag => profile.disturbance.motor_time_constant,
            Param::Compliance => e.compliance,
            Param::DeadBand => e.dead_band,
            Param::SpeedDroop => e.speed_droop,
            Param::Backlash => e.backlash,
            Param::BowingGrowth => e.bowing_growth.first().map_or(0.0, |g| g.rate),
            Param::FailedSlip => e.failed_slip,
            Param::TargetTubeBowing => e.bowing.first().map_or(0.0, |b| b.fraction),
        }
    }

    /// Set the value in `profile` for a truss of `truss`'s shape (compliance also sets the
    /// calibration load on the target; bowing growth sets every edge's rate).
    pub fn set(self, profile: &mut PlantProfile, truss: &Truss, value: f64) {
        let e = &mut profile.effects;
        match self {
            Param::SpeedError => profile.disturbance.speed_error = value,
            Param::MotorLag => profile.disturbance.motor_time_constant = value,
            Param::Compliance => {
                e.compliance = value;
                let mut force = vec![0.0; truss.dim()];
                if truss.dim() > 1 {
                    force[1] = -CALIBRATION_LOAD_N;
                }
                e.loads = vec![VertexLoad {
                    vertex: truss.target(),
                    force,
                }];
            }
            Param::DeadBand => e.dead_band = value,
            Param::SpeedDroop => e.speed_droop = value,
            Param::Backlash => e.backlash = value,
            Param::BowingGrowth => {
                e.bowing_growth = (0..truss.num_edges())
                    .map(|edge| BowingGrowth { edge, rate: value })
                    .collect();
            }
            Param::FailedSlip => e.failed_slip = value,
            Param::TargetTubeBowing => {
                let target = truss.target();
                let edges = truss.edges();
                let tubes: Vec<usize> = edges
                    .iter()
                    .filter(|ed| ed.a == target || ed.b == target)
                    .map(|ed| ed.triangle)
                    .collect();
                e.bowing = (0..edges.len())
                    .filter(|&k| tubes.contains(&edges[k].triangle))
                    .map(|edge| EdgeBowing {
                        edge,
                        fraction: value,
                    })
                    .collect();
            }
        }
    }

    /// What the parameter stands for on the hardware.
    pub fn meaning(self) -> &'static str {
        match self {
            Param::SpeedError => {
                "per-roller steady speed error of the velocity loops (std of the factor)"
            }
            Param::MotorLag => "time constant of the motor velocity loops",
            Param::Compliance => {
                "axial compliance 1/(EA) of the inflated tubes under the target's load"
            }
            Param::DeadBand => {
                "static friction of the drives: commands below it do not move the tube"
            }
            Param::SpeedDroop => {
                "relative speed lost per m/s of command (loop saturating at speed)"
            }
            Param::Backlash => "play between motor (encoder) and tube, taken up at every reversal",
            Param::BowingGrowth => {
                "bowing fraction gained per metre of tube length change (plastic deformation)"
            }
            Param::FailedSlip => "fraction of its tube's motion a failed roller is back-driven by",
            Param::TargetTubeBowing => {
                "joint-to-joint shortening of the bowed tube at the target (earlier plastic deformation)"
            }
        }
    }
}
