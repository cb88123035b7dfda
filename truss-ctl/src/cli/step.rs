//! `truss step`: one control step (docs/conventions.md §5).

use std::io::Write;
use std::path::PathBuf;

use clap::Args;
use nalgebra::DVector;
use serde::{Deserialize, Serialize};
use solvers::truss_opt::{Barrier, StepInput};
use truss_model::Truss;

use super::{CommonArgs, ControlArgs};
use crate::cli::CliError;
use crate::control::controller::build_problem;

/// Arguments of `truss step`.
#[derive(Debug, Clone, Args)]
pub struct StepArgs {
    /// Truss selection and output options.
    #[command(flatten)]
    pub common: CommonArgs,
    /// Backend and problem options.
    #[command(flatten)]
    pub control: ControlArgs,
    /// Pose file, JSON {"positions": [[x, y], …]} (m), one entry per vertex [default: nominal]
    #[arg(long, value_name = "FILE")]
    pub state: Option<PathBuf>,
    /// Target-vertex velocity (m/s): VX,VY, or VX,VY,VZ in 3D.
    #[arg(
        long,
        help = "Target-vertex velocity VX,VY[,VZ] (m/s)",
        value_delimiter = ',',
        allow_hyphen_values = true,
        required = true,
        value_name = "VX,VY[,VZ]"
    )]
    pub velocity: Vec<f64>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct StateFile {
    positions: Vec<Vec<f64>>,
}

/// Barrier values before and after the step.
#[derive(Debug, Clone, Serialize)]
pub struct BarrierReport {
    /// h(x_k) = σ_crit(x_k) − σ_min.
    pub h_before: f64,
    /// h(x⁺) with the prediction in use.
    pub h_after: f64,
    /// (1 − α) h(x_k), the bound h_after must respect.
    pub bound: f64,
}

/// The `--json` report of `truss step`.
#[derive(Debug, Clone, Serialize)]
pub struct StepReport {
    /// Backend.
    pub solver: String,
    /// Verified status.
    pub status: String,
    /// Status the backend claimed.
    pub claimed_status: String,
    /// ẋ* (D·N, m/s).
    pub xdot: Vec<f64>,
    /// ḋ* per active roller, R1 first (m/s).
    pub roller_velocities: Vec<f64>,
    /// Objective value.
    pub objective: f64,
    /// Backend iterations.
    pub iterations: usize,
    /// Solve wall time (µs).
    pub solve_time_us: f64,
    /// Worst violation over all pieces, measured by truss-opt.
    pub max_violation: f64,
    /// Per-piece worst violations.
    pub violations: Vec<(String, f64)>,
    /// Barrier values (null without the barrier).
    pub barrier: Option<BarrierReport>,
    /// The margin used, when given relative to the nominal pose (`--sigma-min-rel`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub margin: Option<super::MarginReport>,
}

/// Read a pose file.
pub fn read_state(path: &std::path::Path, truss: &Truss) -> Result<DVector<f64>, CliError> {
    let text = std::fs::read_to_string(path).map_err(|e| CliError::Input {
        message: format!("cannot read state file {}: {e}", path.display()),
    })?;
    let state: StateFile = serde_json::from_str(&text).map_err(|e| CliError::Input {
        message: format!("state file {}: {e}", path.display()),
    })?;
    if state.positions.len() != truss.num_vertices() {
        return Err(CliError::Input {
            message: format!(
                "state file {}: {} positions for a truss of {} vertices",
                path.display(),
                state.positions.len(),
                truss.num_vertices()
            ),
        });
    }
    let mut x = DVector::zeros(truss.num_coords());
    for (v, p) in state.positions.iter().enumerate() {
        if p.len() != truss.dim() {
            return Err(CliError::Input {
                message: format!(
                    "state file {}: vertex {} has {} coordinates, expected {}",
                    path.display(),
                    truss.labels()[v],
                    p.len(),
                    truss.dim()
                ),
            });
        }
        for (k, c) in p.iter().enumerate() {
            x[truss.coord(v, k)] = *c;
        }
    }
    truss.check_pose(&x)?;
    Ok(x)
}

/// Run `truss step`.
pub fn run(args: &StepArgs, out: &mut dyn Write) -> Result<(), CliError> {
    let truss = args.common.truss.load()?;
    let x = match &args.state {
        Some(path) => read_state(path, &truss)?,
        None => truss.nominal_pose().clone(),
    };
    if args.velocity.len() != truss.dim() {
        return Err(CliError::Input {
            message: format!(
                "--velocity has {} components, the truss is {}D",
                args.velocity.len(),
                truss.dim()
            ),
        });
    }
    if args.velocity.iter().any(|v| !v.is_finite()) {
        return Err(CliError::Input {
            message: "--velocity must be finite".into(),
        });
    }
    let config = args.control.config_for(&truss, &x)?;
    let margin = args.control.margin(&truss)?;
    let failed = args.control.broken(&truss)?;
    let mut solver = solvers::backend(&args.control.solver)?;
    let mut problem = build_problem(&truss, &config, &failed)?;
    let input = StepInput {
        x: x.clone(),
        dt: config.dt,
        target_velocity: DVector::from_vec(args.velocity.clone()),
    };
    problem.set_state(&input)?;
    let sol = solver.solve(&problem, None)?;
    let barrier = if config.barrier {
        let b = Barrier::new(config.sigma_min, config.alpha)?.with_prediction(config.prediction);
        let ctx = problem.context()?;
        let h_before = b.h_now(ctx)?;
        Some(BarrierReport {
            h_before,
            h_after: b.h_next(ctx, &sol.xdot)?,
            bound: (1.0 - config.alpha) * h_before,
        })
    } else {
        None
    };
    let report = StepReport {
        solver: sol.backend.clone(),
        status: sol.status.to_string(),
        claimed_status: sol.claimed_status.to_string(),
        xdot: sol.xdot.iter().copied().collect(),
        roller_velocities: sol.roller_velocities.iter().copied().collect(),
        objective: sol.objective,
        iterations: sol.iterations,
        solve_time_us: sol.solve_time.as_secs_f64() * 1e6,
        max_violation: sol.max_violation,
        violations: sol
            .violations
            .iter()
            .map(|v| (v.piece.clone(), v.worst))
            .collect(),
        barrier,
        margin: margin.sigma_min_rel.map(|_| margin),
    };
    args.common.print(out, &report, || text(&truss, &report))
}

fn text(truss: &Truss, r: &StepReport) -> String {
    let mut s = format!(
        "{}: {} (claimed {}), objective {:.6e}, {} iterations, {:.1} µs, max violation {:.2e}\n",
        r.solver,
        r.status,
        r.claimed_status,
        r.objective,
        r.iterations,
        r.solve_time_us,
        r.max_violation
    );
    s += "roller velocities (m/s):\n";
    for (i, v) in r.roller_velocities.iter().enumerate() {
        s += &format!("  {:<4} {:+.6}\n", Truss::roller_label(i), v);
    }
    s += "joint velocities (m/s):\n";
    for v in 0..truss.num_vertices() {
        let d = truss.dim();
        let c: Vec<String> = (0..d)
            .map(|k| format!("{:+.6}", r.xdot[d * v + k]))
            .collect();
        s += &format!("  {:<6} {}\n", truss.labels()[v], c.join(" "));
    }
    if let Some(b) = &r.barrier {
        s += &format!(
            "barrier: h before {:.6}, h after {:.6} (bound {:.6})\n",
            b.h_before, b.h_after, b.bound
        );
    }
    s
}
