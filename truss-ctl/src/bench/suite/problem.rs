//! The problem files: one JSON document per subset, each problem with what is needed to
//! rebuild it exactly (the truss by name, the pose, the commanded velocity, the failure set,
//! the controller settings and the pieces they give) and its best known objective.

use std::path::Path;

use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};
use solvers::truss_opt::{NlpProblem, Prediction, Problem, StepInput};

use truss_model::Truss;

use super::{SuiteError, SUITE_VERSION};
use crate::control::controller::{build_problem, ControllerConfig};
use solvers::truss_opt::hs::{hs_problem, HsProblem};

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

/// A proof that a step problem has no solution, checked from the problem's data alone
/// (no backend involved) whenever a problem file is read ([`Infeasibility::check`]). Two
/// kinds:
///
/// - `inconsistent-equalities`: multipliers y of the linear equalities A_eq z = b_eq with
///   A_eqᵀy ≈ 0 and b_eqᵀy ≠ 0 (a Farkas certificate). For every z,
///   yᵀ(A_eq z − b_eq) = (A_eqᵀy)ᵀz − b_eqᵀy, so
///   ‖A_eq z − b_eq‖_∞ ≥ (|b_eqᵀy| − ‖A_eqᵀy‖₂ ‖z‖₂) / ‖y‖₁: every z with ‖z‖₂ at most
///   [`CERTIFICATE_RADIUS`] violates some equality by at least the certified margin.
/// - `barrier-constant-on-equalities` (kinematic prediction only): the equalities are
///   consistent, z₀ solves them, and every direction of their null space N leaves the edge
///   lengths unchanged, R(x_k) N = 0. The kinematic prediction realises the lengths
///   L + Δt R(x_k) ẋ, so x⁺, and with it the barrier, is the same at every solution of the
///   equalities; the barrier's violation at z₀ (measured by truss-opt, a fresh SVD at x⁺)
///   is then the violation of every solution: the margin. A rank argument: the commanded
///   motion with these rollers held leaves no freedom that could move x⁺.
///
/// A certificate is accepted when its recomputed margin is at least
/// [`CERTIFICATE_MIN_MARGIN`]. A backend then succeeds on the problem only by reporting it
/// infeasible.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Infeasibility {
    /// "inconsistent-equalities" or "barrier-constant-on-equalities".
    pub kind: String,
    /// The multipliers y (one per row of A_eq, normalised to b_eqᵀy = 1), or the point z₀.
    pub vector: Vec<f64>,
    /// The certified margin (as computed when the file was written): the least violation
    /// of an equality over ‖z‖₂ ≤ [`CERTIFICATE_RADIUS`], or the barrier's violation on the
    /// solutions of the equalities.
    pub margin: f64,
    /// The pieces whose rows take part: for the equalities kind the pieces with a
    /// multiplier above 10⁻⁹ ‖y‖_∞ ("motion", "broken-rollers", …).
    pub pieces: Vec<String>,
}

/// Radius (in z, m/s) over which an equalities certificate bounds the violation: 1000 m/s,
/// far beyond any velocity a step problem could return.
pub const CERTIFICATE_RADIUS: f64 = 1e3;

/// Least certified margin of an accepted [`Infeasibility`]: 10⁻⁶, six orders of magnitude
/// above the rounding error of the quantities it is computed from.
pub const CERTIFICATE_MIN_MARGIN: f64 = 1e-6;

/// Relative size below which R(x_k) N counts as zero, and A_eq z₀ − b_eq as solved.
const RANK_RTOL: f64 = 1e-9;

const EQUALITIES: &str = "inconsistent-equalities";
const BARRIER: &str = "barrier-constant-on-equalities";

impl Infeasibility {
    /// The margin certified by `y` for the equalities (A, b): (|bᵀy| − ‖Aᵀy‖₂ R)/‖y‖₁ with R
    /// = [`CERTIFICATE_RADIUS`]; −∞ for a y of the wrong length.
    pub fn margin_of(a: &DMatrix<f64>, b: &DVector<f64>, y: &[f64]) -> f64 {
        if y.len() != a.nrows() || b.len() != a.nrows() || y.iter().any(|v| !v.is_finite()) {
            return f64::NEG_INFINITY;
        }
        let y = DVector::from_column_slice(y);
        let l1 = y.lp_norm(1);
        if l1 == 0.0 {
            return f64::NEG_INFINITY;
        }
        (b.dot(&y).abs() - (a.transpose() * &y).norm() * CERTIFICATE_RADIUS) / l1
    }

    /// The barrier kind's margin for the point `z0`, or why it does not hold: z₀ solves
    /// the equalities, R(x_k) is zero on their null space, and the barrier is violated at
    /// z₀ by the returned amount. The null space is recomputed here (SVD of A_eq).
    fn barrier_margin(problem: &Problem<'_>, r: &DMatrix<f64>, z0: &[f64]) -> Result<f64, String> {
        let (a, b) = (problem.a_eq(), problem.b_eq());
        let n = problem.num_vars();
        if z0.len() != n || z0.iter().any(|v| !v.is_finite()) {
            return Err(format!("the point must be {n} finite numbers"));
        }
        let z0 = DVector::from_column_slice(z0);
        let residual = (a * &z0 - b).amax();
        if residual > RANK_RTOL * (1.0 + b.amax()) {
            return Err(format!("the point misses the equalities by {residual:.3e}"));
        }
        // Null space of A_eq (n columns): right singular vectors of zero singular value.
        let mut padded = DMatrix::zeros(a.nrows().max(n), n);
        padded.view_mut((0, 0), (a.nrows(), n)).copy_from(a);
        let svd = padded.svd(false, true);
        let vt = svd.v_t.ok_or("no SVD of A_eq")?;
        let top = svd.singular_values.max().max(1.0);
        let rnorm = r.norm().max(f64::MIN_POSITIVE);
        let dof = r.ncols();
        for k in 0..n {
            if svd.singular_values[k] > RANK_RTOL * top {
                continue;
            }
            let d = vt.row(k).transpose();
            let moved = (r * d.rows(0, dof)).norm();
            if moved > RANK_RTOL * rnorm {
                return Err(format!(
                    "a solution direction of the equalities changes the lengths (‖R n‖ = {moved:.3e})"
                ));
            }
        }
        let violations = problem.verify(&z0).map_err(|e| e.to_string())?;
        Ok(violations
            .iter()
            .filter(|v| v.piece == "barrier")
            .map(|v| {
                if v.worst.is_nan() {
                    f64::INFINITY
                } else {
                    v.worst
                }
            })
            .fold(0.0, f64::max))
    }

    /// Find a certificate for `problem` (at pose `x` of `truss`), if it has one of the two
    /// kinds: y = b − A A⁺b over a few rank cut-offs of the SVD of A (the residual of the
    /// least-squares solution, orthogonal to the range of A), the one certifying the
    /// largest margin kept; else, with `kinematic` prediction, the barrier kind at the
    /// least-squares solution z₀ = A⁺b. None unless the margin reaches
    /// [`CERTIFICATE_MIN_MARGIN`].
    pub fn find(
        problem: &Problem<'_>,
        truss: &Truss,
        x: &DVector<f64>,
        kinematic: bool,
    ) -> Option<Self> {
        let (a, b) = (problem.a_eq(), problem.b_eq());
        if a.nrows() == 0 {
            return None;
        }
        let svd = a.clone().svd(true, true);
        let u = svd.u.as_ref()?;
        let top = svd.singular_values.max();
        let mut best: Option<(f64, DVector<f64>)> = None;
        for cut in [1e-12, 1e-10, 1e-8, 1e-6] {
            let mut y = b.clone();
            for (k, &sv) in svd.singular_values.iter().enumerate() {
                if sv > cut * top {
                    let uk = u.column(k);
                    y -= uk * uk.dot(b);
                }
            }
            let gap = b.dot(&y);
            if !(gap.is_finite() && gap > 0.0) {
                continue;
            }
            y /= gap;
            let margin = Self::margin_of(a, b, y.as_slice());
            if best.as_ref().is_none_or(|(m, _)| margin > *m) {
                best = Some((margin, y));
            }
        }
        if let Some((margin, y)) = best.filter(|(m, _)| *m >= CERTIFICATE_MIN_MARGIN) {
            let big = y.amax() * 1e-9;
            let mut pieces: Vec<String> = Vec::new();
            for (k, piece) in problem.pieces().iter().enumerate() {
                let Some(rows) = problem.piece_rows(k) else {
                    continue;
                };
                if rows
                    .eq
                    .clone()
                    .any(|i| y.get(i).is_some_and(|v| v.abs() > big))
                {
                    pieces.push(piece.name().to_string());
                }
            }
            return Some(Self {
                kind: EQUALITIES.into(),
                vector: y.iter().copied().collect(),
                margin,
                pieces,
            });
        }
        if !kinematic {
            return None;
        }
        let z0 = svd.solve(b, 1e-12 * top).ok()?;
        let r = truss.rigidity_matrix(x).ok()?;
        let margin = Self::barrier_margin(problem, &r, z0.as_slice()).ok()?;
        (margin >= CERTIFICATE_MIN_MARGIN).then(|| Self {
            kind: BARRIER.into(),
            vector: z0.iter().copied().collect(),
            margin,
            pieces: problem
                .pieces()
                .iter()
                .map(|p| p.name().to_string())
                .collect(),
        })
    }

    /// Check the certificate against `problem`'s data (at pose `x` of `truss`, `kinematic`
    /// prediction or not): its kind, its vector, and a recomputed margin of at least
    /// [`CERTIFICATE_MIN_MARGIN`]. The error says what fails.
    pub fn check(
        &self,
        problem: &Problem<'_>,
        truss: &Truss,
        x: &DVector<f64>,
        kinematic: bool,
    ) -> Result<(), String> {
        let margin = match self.kind.as_str() {
            EQUALITIES => Self::margin_of(problem.a_eq(), problem.b_eq(), &self.vector),
            BARRIER if kinematic => {
                let r = truss.rigidity_matrix(x).map_err(|e| e.to_string())?;
                Self::barrier_margin(problem, &r, &self.vector)
                    .map_err(|e| format!("infeasibility certificate does not hold: {e}"))?
            }
            BARRIER => {
                return Err(format!(
                    "a {BARRIER} certificate needs the kinematic prediction"
                ))
            }
            other => {
                return Err(format!(
                "unknown infeasibility certificate kind {other:?} (known: {EQUALITIES}, {BARRIER})"
            ))
            }
        };
        if margin >= CERTIFICATE_MIN_MARGIN {
            Ok(())
        } else {
            Err(format!(
                "infeasibility certificate does not hold: it certifies a margin of {margin:.3e}, \
                 at least {CERTIFICATE_MIN_MARGIN:.0e} needed"
            ))
        }
    }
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
    /// The problem is proven infeasible (then `best_known` is None): a backend succeeds on
    /// it by reporting `infeasible`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub infeasible: Option<Infeasibility>,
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
            if let Some(cert) = &p.infeasible {
                let x = step_pose(truss, s);
                let kinematic = s.controller.prediction == Prediction::Kinematic;
                cert.check(&problem, truss, &x, kinematic).map_err(bad)?;
            }
        }
    }
    if p.infeasible.is_some() && (p.best_known.is_some() || matches!(p.spec, ProblemSpec::Hs(_))) {
        return Err(bad(
            "only a step problem without a best known objective can be infeasible".into(),
        ));
    }
    Ok(())
}

/// The pose x_k of a step problem (the nominal pose for a nominal-pose problem).
pub fn step_pose(truss: &Truss, spec: &StepSpec) -> DVector<f64> {
    if spec.nominal_pose {
        truss.nominal_pose().clone()
    } else {
        DVector::from_column_slice(&spec.x)
    }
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
