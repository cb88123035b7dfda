//! Options shared by the subcommands that solve control steps: backend, barrier and piece
//! selection, failures.

use clap::Args;

use crate::cli::CliError;
use crate::control::controller::ControllerConfig;
use solvers::truss_opt::{defaults, Prediction};
use truss_model::Truss;

/// Help text of `--solver` wherever it appears: the backends compiled into this build.
pub fn solver_help() -> String {
    format!("Backend: {}", solvers::available().join(", "))
}

/// Help text of `--broken` wherever it appears.
pub const BROKEN_HELP: &str = "Broken rollers, 1-based labels as in the paper (e.g. 1,4)";

/// Help text of `--prediction` wherever it appears.
pub const PREDICTION_HELP: &str = "DTCBF pose prediction: kinematic (x⁺ = realise(L + Δt R ẋ), \
     under which the barrier holds on the exact kinematics) or euler (x⁺ = x + Δt ẋ, the paper's)";

/// Help text of `--sigma-min` wherever it appears (a subcommand may add what it guards).
pub const SIGMA_MIN_HELP: &str = "Rigidity margin σ_min";

/// Backend and problem options.
#[derive(Debug, Clone, Args)]
pub struct ControlArgs {
    /// Backend ([`solver_help`]).
    #[arg(long, value_name = "NAME", default_value = solvers::DEFAULT_BACKEND, help = solver_help())]
    pub solver: String,
    /// Control period Δt (s)
    #[arg(long, default_value_t = defaults::DT, allow_negative_numbers = true)]
    pub dt: f64,
    /// Formation gain k_f
    #[arg(long = "k-f", default_value_t = defaults::K_F, allow_negative_numbers = true)]
    pub k_f: f64,
    /// Rigidity margin σ_min of the barrier ([`SIGMA_MIN_HELP`]).
    #[arg(long = "sigma-min", default_value_t = defaults::SIGMA_MIN, allow_negative_numbers = true, help = SIGMA_MIN_HELP)]
    pub sigma_min: f64,
    /// Barrier decay rate α ∈ (0, 1]
    #[arg(long, default_value_t = defaults::ALPHA, allow_negative_numbers = true)]
    pub alpha: f64,
    /// Leave the DTCBF piece out
    #[arg(long = "no-barrier")]
    pub no_barrier: bool,
    /// DTCBF pose prediction ([`PREDICTION_HELP`]).
    #[arg(long, value_name = "PREDICTION", default_value_t = Prediction::default(), value_parser = prediction_parser(), help = PREDICTION_HELP)]
    pub prediction: Prediction,
    /// Add the roller speed limit |ḋ| ≤ ḋ_max (0.1 m/s)
    #[arg(long = "speed-limit")]
    pub speed_limit: bool,
    /// Use soft motion (penalised slack) instead of the hard motion constraint
    #[arg(long = "soft-motion")]
    pub soft_motion: bool,
    /// Keep non-adjacent tubes at least this far apart (m): the clearance piece
    #[arg(long, value_name = "M", allow_negative_numbers = true)]
    pub clearance: Option<f64>,
    /// Broken rollers, 1-based ([`BROKEN_HELP`]).
    #[arg(long, value_delimiter = ',', value_name = "R,..", allow_hyphen_values = true, help = BROKEN_HELP)]
    pub broken: Vec<usize>,
}

impl ControlArgs {
    /// The controller configuration these options describe.
    pub fn config(&self) -> ControllerConfig {
        ControllerConfig {
            dt: self.dt,
            k_f: self.k_f,
            barrier: !self.no_barrier,
            sigma_min: self.sigma_min,
            alpha: self.alpha,
            prediction: self.prediction,
            speed_limit: self.speed_limit,
            soft_motion: self.soft_motion,
            clearance: self.clearance,
            ..ControllerConfig::default()
        }
    }

    /// The broken rollers as 0-based indices, checked against the truss.
    pub fn broken(&self, truss: &Truss) -> Result<Vec<usize>, CliError> {
        Ok(truss.roller_indices(&self.broken)?)
    }
}

/// Parse `--degrade R:F` entries (1-based roller, speed factor in [0, 1]) into 0-based pairs.
pub fn parse_degrade(entries: &[String], truss: &Truss) -> Result<Vec<(usize, f64)>, CliError> {
    entries
        .iter()
        .map(|e| {
            let bad = || CliError::Input {
                message: format!("--degrade {e:?}: expected ROLLER:FACTOR, e.g. 6:0.66"),
            };
            let (r, f) = e.split_once(':').ok_or_else(bad)?;
            let r: usize = r.trim().parse().map_err(|_| bad())?;
            let f: f64 = f.trim().parse().map_err(|_| bad())?;
            if !(0.0..=1.0).contains(&f) {
                return Err(CliError::Input {
                    message: format!("--degrade {e:?}: the factor must lie in [0, 1]"),
                });
            }
            Ok((truss.roller_indices(&[r])?[0], f))
        })
        .collect()
}

/// The parser of `--prediction`: the names of [`Prediction::ALL`], shown as possible values.
pub fn prediction_parser() -> impl clap::builder::TypedValueParser<Value = Prediction> {
    use clap::builder::TypedValueParser;
    clap::builder::PossibleValuesParser::new(Prediction::ALL.map(Prediction::name))
        .try_map(|s| s.parse::<Prediction>())
}
