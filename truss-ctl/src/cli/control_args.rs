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
    /// σ_min relative to the nominal pose: σ_min = F · σ_crit(x_nominal); replaces
    /// --sigma-min. Large trusses have small σ_crit (0.003 on strip-101), below the default
    /// absolute margin.
    #[arg(
        long = "sigma-min-rel",
        value_name = "F",
        conflicts_with = "sigma_min",
        allow_negative_numbers = true
    )]
    pub sigma_min_rel: Option<f64>,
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

    /// The controller configuration for `truss`, with the margin resolved
    /// ([`Self::margin`]) and the start pose `start` checked against it: a start pose inside
    /// the forbidden set (σ_crit(start) ≤ σ_min) is reported on stderr at once, naming the fix,
    /// instead of letting the steps grind through a hopeless recovery.
    pub fn config_for(
        &self,
        truss: &Truss,
        start: &nalgebra::DVector<f64>,
    ) -> Result<ControllerConfig, CliError> {
        let margin = self.margin(truss)?;
        let mut config = self.config();
        config.sigma_min = margin.sigma_min;
        if config.barrier {
            if let Some(warning) = start_pose_warning(truss, start, margin.sigma_min)? {
                eprintln!("warning: {warning}");
            }
        }
        Ok(config)
    }

    /// The margin σ_min these options give for `truss`: `--sigma-min` as is, or
    /// `--sigma-min-rel F` times σ_crit at the nominal pose ([`relative_sigma_min`]).
    pub fn margin(&self, truss: &Truss) -> Result<MarginReport, CliError> {
        match self.sigma_min_rel {
            None => Ok(MarginReport {
                sigma_min: self.sigma_min,
                sigma_min_rel: None,
                sigma_crit_nominal: None,
            }),
            Some(f) => {
                let sigma_crit = truss.sigma_crit(truss.nominal_pose())?;
                Ok(MarginReport {
                    sigma_min: relative_sigma_min(truss, f)?,
                    sigma_min_rel: Some(f),
                    sigma_crit_nominal: Some(sigma_crit),
                })
            }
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

/// The margin a command used, for its `--json` report (present when `--sigma-min-rel` was
/// given).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct MarginReport {
    /// σ_min used by the barrier.
    pub sigma_min: f64,
    /// F of `--sigma-min-rel F` (absent for an absolute `--sigma-min`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub sigma_min_rel: Option<f64>,
    /// σ_crit at the nominal pose, which F multiplies.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub sigma_crit_nominal: Option<f64>,
}

/// σ_min = F · σ_crit(x_nominal), F in (0, 1) (the library equivalent is
/// [`solvers::truss_opt::Barrier::relative_sigma_min`]).
pub fn relative_sigma_min(truss: &Truss, fraction: f64) -> Result<f64, CliError> {
    solvers::truss_opt::Barrier::relative_sigma_min(truss, fraction).map_err(|e| CliError::Input {
        message: format!("--sigma-min-rel {fraction}: {e}"),
    })
}

/// A one-line warning when `start` violates the barrier margin, naming the fix.
pub fn start_pose_warning(
    truss: &Truss,
    start: &nalgebra::DVector<f64>,
    sigma_min: f64,
) -> Result<Option<String>, CliError> {
    let sigma = truss.sigma_crit(start)?;
    if sigma > sigma_min {
        return Ok(None);
    }
    let nominal = truss.sigma_crit(truss.nominal_pose())?;
    Ok(Some(format!(
        "the start pose violates the rigidity barrier: σ_crit = {sigma:.4e} ≤ σ_min = {sigma_min:.4e} \
         (σ_crit at the nominal pose is {nominal:.4e}); use --sigma-min-rel 0.5 for a margin \
         relative to the nominal pose, or a --sigma-min below {sigma:.4e}"
    )))
}
