//! The problem files: one JSON document per subset, each problem with what is needed to
//! rebuild it exactly (the truss by name, the pose, the commanded velocity, the failure set,
//! the controller settings and the pieces they give) and its best known objective.

use std::path::Path;

use nalgebra::DVector;
use serde::{Deserialize, Serialize};
use solvers::truss_opt::{NlpProblem, Problem, StepInput};

use truss_model::Truss;

use super::hs::{hs_problem, HsProblem};
use super::{SuiteError, SUITE_VERSION};
use crate::control::controller::{build_problem, ControllerConfig};

/// A step problem of the controller.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StepSpec {
    /// Truss, by anything [`truss_model::named`] accepts ("testbed-2d", "strip-51", …).
    pub truss: String,
    /// Triangles of the truss (the size cap compares with this).
    pub triangles: usize,
    /// Pose x_k (D·N, m); empty with `nominal_pose`.
    pub x: Vec<f64>,
    /// Commanded target velocity b_move (D, m/s); empty with `nominal_pose`.
    pub velocity: Vec<f64>,
    /// The pose is the truss's nominal pose and the velocity heads for the square path's
    /// first corner at the default target speed, both computed when the problem is built
    /// (the scale subset's largest trusses, whose construction alone takes long, are
    /// recorded so). σ_min is then lowered to ½ σ_crit(x_nominal) where that is smaller, as
    /// for the scale subset's built problems ([`super::library::scale_sigma_min`]).
    #[serde(default)]
    pub nominal_pose: bool,
    /// Failed rollers, 1-based labels (R1 is 1), entered into A_broken.
    pub broken: Vec<usize>,
    /// Controller settings the problem is composed from.
    pub controller: ControllerConfig,
    /// Names of the pieces those settings give, in order (checked when the problem is
    /// rebuilt).
    pub pieces: Vec<String>,
    /// σ_crit(x_k), when computed.
    pub sigma_crit: Option<f64>,
}

/// A Hock–Schittkowski problem, by name.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HsSpec {
    /// Name in the collection ("HS71").
    pub name: String,
    /// The standard start.
    pub start: Vec<f64>,
    /// The published optimal objective.
    pub published_optimum: f64,
}

/// What a problem is.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case")]
pub enum ProblemSpec {
    /// A truss step problem.
    Step(StepSpec),
    /// A Hock–Schittkowski problem.
    Hs(HsSpec),
}

/// The best verified solution found for a problem.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BestKnown {
    /// Objective (for HS problems with the collection's constant).
    pub objective: f64,
    /// Backend (and start) that found it, "sqp-clarabel", "nlopt-slsqp start 3".
    pub found_by: String,
    /// Its largest constraint violation as truss-opt measures it.
    pub max_violation: f64,
}

/// One problem of the library.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SuiteProblem {
    /// Unique, stable name: "paper/testbed-2d/square-2/R1+R4".
    pub id: String,
    /// Subset it belongs to.
    pub subset: String,
    /// The problem.
    pub spec: ProblemSpec,
    /// Objective scale floor: the optimality test is |f − f*| ≤ tol · max(|f*|, floor).
    pub objective_floor: f64,
    /// Best known objective (None: no backend found a verified solution, or not computed).
    pub best_known: Option<BestKnown>,
}

impl SuiteProblem {
    /// Triangles of the truss (0 for an HS problem).
    pub fn triangles(&self) -> usize {
        match &self.spec {
            ProblemSpec::Step(s) => s.triangles,
            ProblemSpec::Hs(_) => 0,
        }
    }
}

/// A problem file: one subset, versioned.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ProblemFile {
    /// Library version ([`SUITE_VERSION`]); files of another version are refused.
    pub suite_version: u32,
    /// Subset name.
    pub subset: String,
    /// The problems.
    pub problems: Vec<SuiteProblem>,
}

impl ProblemFile {
    /// Write as pretty JSON to `path`, creating the directory if needed.
    pub fn write(&self, path: &Path) -> Result<(), SuiteError> {
        let io = |e: std::io::Error| SuiteError::Io {
            path: path.display().to_string(),
            message: e.to_string(),
        };
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(io)?;
        }
        let text = serde_json::to_string_pretty(self).map_err(|e| SuiteError::BadFile {
            path: path.display().to_string(),
            message: e.to_string(),
        })?;
        std::fs::write(path, text + "\n").map_err(io)
    }

    /// Read and check a problem file: the version, and every problem rebuildable (truss
    /// known, shapes consistent, pieces as recorded).
    pub fn read(path: &Path) -> Result<Self, SuiteError> {
        let text = std::fs::read_to_string(path).map_err(|e| SuiteError::Io {
            path: path.display().to_string(),
            message: e.to_string(),
        })?;
        Self::parse(&text).map_err(|e| match e {
            SuiteError::BadFile { message, .. } => SuiteError::BadFile {
                path: path.display().to_string(),
                message,
            },
            other => other,
        })
    }

    /// Parse and check a problem file from its JSON text.
    pub fn parse(text: &str) -> Result<Self, SuiteError> {
        let bad = |message: String| SuiteError::BadFile {
            path: "<text>".into(),
            message,
        };
        let file: ProblemFile = serde_json::from_str(text).map_err(|e| bad(e.to_string()))?;
        if file.suite_version != SUITE_VERSION {
            return Err(bad(format!(
                "suite version {} (this build reads version {SUITE_VERSION})",
                file.suite_version
            )));
        }
        let mut trusses = TrussCache::default();
        for p in &file.problems {
            check_problem(p, &mut trusses)?;
        }
        Ok(file)
    }
}

/// Check that a problem can be rebuilt as recorded.
fn check_problem(p: &SuiteProblem, trusses: &mut TrussCache) -> Result<(), SuiteError> {
    let bad = |reason: String| SuiteError::BadProblem {
        id: p.id.clone(),
        reason,
    };
    if !(p.objective_floor.is_finite() && p.objective_floor > 0.0) {
        return Err(bad(format!(
            "objective_floor {} must be positive",
            p.objective_floor
        )));
    }
    match &p.spec {
        ProblemSpec::Hs(h) => {
            let hs = load_hs(h).map_err(|e| bad(e.to_string()))?;
            if (hs.optimum - h.published_optimum).abs() > 1e-9 * (1.0 + hs.optimum.abs()) {
                return Err(bad(format!(
                    "published optimum {} differs from the catalogue's {}",
                    h.published_optimum, hs.optimum
                )));
            }
        }
        ProblemSpec::Step(s) if s.nominal_pose => {
            if !(s.x.is_empty() && s.velocity.is_empty()) {
                return Err(bad(
                    "a nominal-pose problem records no pose or velocity".into()
                ));
            }
        }
        ProblemSpec::Step(s) => {
            let truss = trusses.get(&s.truss)?;
            if truss.num_triangles() != s.triangles {
                return Err(bad(format!(
                    "{} has {} triangles, the file says {}",
                    s.truss,
                    truss.num_triangles(),
                    s.triangles
                )));
            }
            let problem = step_problem(truss, s).map_err(|e| bad(e.to_string()))?;
            let names: Vec<String> = problem
                .pieces()
                .iter()
                .map(|p| p.name().to_string())
                .collect();
            if names != s.pieces {
                return Err(bad(format!(
                    "the settings give pieces {names:?}, the file says {:?}",
                    s.pieces
                )));
            }
        }
    }
    Ok(())
}

/// The catalogue problem of an [`HsSpec`], its start taken from the file (checked for size).
pub fn load_hs(h: &HsSpec) -> Result<HsProblem, SuiteError> {
    let mut p = hs_problem(&h.name)
        .ok_or_else(|| SuiteError::UnknownHs {
            name: h.name.clone(),
        })?
        .map_err(SuiteError::Opt)?;
    if h.start.len() != p.nlp.num_vars() || h.start.iter().any(|v| !v.is_finite()) {
        return Err(SuiteError::BadProblem {
            id: h.name.clone(),
            reason: format!(
                "start must be {} finite numbers, got {}",
                p.nlp.num_vars(),
                h.start.len()
            ),
        });
    }
    p.start = DVector::from_column_slice(&h.start);
    Ok(p)
}

/// The controller's step problem of `spec` on `truss`, assembled at its state.
pub fn step_problem<'a>(truss: &'a Truss, spec: &StepSpec) -> Result<Problem<'a>, SuiteError> {
    let failures = truss.roller_indices(&spec.broken)?;
    let (x, velocity) = if spec.nominal_pose {
        (
            truss.nominal_pose().clone(),
            super::library::first_corner_velocity(truss),
        )
    } else {
        (
            DVector::from_column_slice(&spec.x),
            DVector::from_column_slice(&spec.velocity),
        )
    };
    if x.len() != truss.num_coords() || velocity.len() != truss.dim() {
        return Err(SuiteError::BadProblem {
            id: spec.truss.clone(),
            reason: format!(
                "pose of {} and velocity of {} numbers expected, got {} and {}",
                truss.num_coords(),
                truss.dim(),
                x.len(),
                velocity.len()
            ),
        });
    }
    let mut config = spec.controller.clone();
    if spec.nominal_pose {
        config.sigma_min = super::library::scale_sigma_min(config.sigma_min, truss.sigma_crit(&x)?);
    }
    let mut p = build_problem(truss, &config, &failures)?;
    p.set_state(&StepInput {
        x,
        dt: config.dt,
        target_velocity: velocity,
    })?;
    Ok(p)
}

/// Trusses built once per name.
#[derive(Default)]
pub struct TrussCache {
    built: Vec<Truss>,
}

impl TrussCache {
    /// The truss called `name`, built on first use.
    pub fn get(&mut self, name: &str) -> Result<&Truss, SuiteError> {
        if let Some(i) = self.built.iter().position(|t| t.name() == name) {
            return Ok(&self.built[i]);
        }
        let t = truss_model::named(name)?;
        self.built.push(t);
        Ok(&self.built[self.built.len() - 1])
    }

    /// The truss called `name` if already built.
    pub fn built(&self, name: &str) -> Option<&Truss> {
        self.built.iter().find(|t| t.name() == name)
    }

    /// Build every truss the step problems within `size_cap` triangles name.
    pub fn load_for(
        &mut self,
        problems: &[SuiteProblem],
        size_cap: usize,
    ) -> Result<(), SuiteError> {
        for p in problems {
            if let ProblemSpec::Step(s) = &p.spec {
                if s.triangles <= size_cap {
                    self.get(&s.truss)?;
                }
            }
        }
        Ok(())
    }
}
