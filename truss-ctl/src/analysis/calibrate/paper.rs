//! The paper's Table I as data: `truss-ctl/data/paper-table1.toml` (source cited in the file).

use serde::{Deserialize, Serialize};

use super::CalibrationError;
use crate::analysis::table_one::{Condition, Variant, SCENARIOS};

/// The text of `truss-ctl/data/paper-table1.toml`, compiled in.
pub const PAPER_TABLE1_TOML: &str = include_str!("../../../data/paper-table1.toml");

/// One measured cell of Table I (mm).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PaperCell {
    /// Actuator condition, as [`Condition::label`].
    pub condition: String,
    /// Controller variant, as [`Variant::label`].
    pub variant: String,
    /// RMSE mean over the repetitions (mm).
    pub rmse_mean_mm: f64,
    /// RMSE standard deviation (mm).
    pub rmse_std_mm: f64,
    /// Endpoint standard deviation (mm).
    pub endpoint_std_mm: f64,
}

/// A target table: ten cells in the order of [`SCENARIOS`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TargetTable {
    /// Where the numbers come from.
    pub source: String,
    /// Repetitions per cell on the hardware.
    pub repetitions: u64,
    /// The cells, in the paper's column order.
    #[serde(rename = "cell")]
    pub cells: Vec<PaperCell>,
}

impl TargetTable {
    /// The paper's Table I (parsed from [`PAPER_TABLE1_TOML`]).
    pub fn paper() -> Result<Self, CalibrationError> {
        Self::from_toml_str(PAPER_TABLE1_TOML)
    }

    /// Parse a target table; its cells must be the ten scenarios of [`SCENARIOS`], in order,
    /// with finite positive RMSE means.
    pub fn from_toml_str(text: &str) -> Result<Self, CalibrationError> {
        let table: Self = toml::from_str(text).map_err(|e| CalibrationError::Parse {
            what: "target table",
            reason: e.message().to_string(),
        })?;
        table.check()?;
        Ok(table)
    }

    fn check(&self) -> Result<(), CalibrationError> {
        if self.cells.len() != SCENARIOS.len() {
            return Err(CalibrationError::config(
                "target table",
                format!("{} cells, expected {}", self.cells.len(), SCENARIOS.len()),
            ));
        }
        for (cell, (c, v)) in self.cells.iter().zip(SCENARIOS) {
            if cell.condition != c.label() || cell.variant != v.label() {
                return Err(CalibrationError::config(
                    "target table",
                    format!(
                        "cell {} / {} where {} / {} was expected",
                        cell.condition,
                        cell.variant,
                        c.label(),
                        v.label()
                    ),
                ));
            }
            if !(cell.rmse_mean_mm.is_finite() && cell.rmse_mean_mm > 0.0) {
                return Err(CalibrationError::config(
                    "target table",
                    format!(
                        "{} / {}: RMSE mean must be positive",
                        cell.condition, cell.variant
                    ),
                ));
            }
        }
        Ok(())
    }

    /// The cell of a scenario, if the table has it.
    pub fn cell(&self, condition: Condition, variant: Variant) -> Option<&PaperCell> {
        self.cells
            .iter()
            .find(|c| c.condition == condition.label() && c.variant == variant.label())
    }
}
