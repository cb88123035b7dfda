//! Beyond the paper: the farthest target displacement along a direction over every
//! configuration the (failed) robot can hold, as a nonlinear program.
//!
//! **Program.** For a unit direction u of the horizontal plane and failure set F, over poses
//! x (D·N, m) and the distance t (m):
//!
//! max t   s.t.   p_target(x) = p₀ + t u          (planar; in 3D with z held also z = z₀)
//!                A_fixed (x − x₀) = 0
//!                N (L(x) − L₀) = 0              (lengths are tube lengths L₀ + Bᵀd: N spans
//!                                                 the complement of range Bᵀ, the perimeters)
//!                [(Bᵀ)⁺]_i (L(x) − L₀) = 0, i ∈ F   (failed rollers at d_i = 0)
//!                σ_j(R(x)) ≥ σ_min, j < K        (the K smallest non-structural values)
//!                L_e(x) ≥ L_min                  (when length bounds are on)
//!                L_a + L_b − L_c ≥ margin        (triangle inequality, every corner)
//!
//! Every feasible x is a configuration of the tubes with d = (Bᵀ)⁺(L(x) − L₀), d_F = 0, that
//! holds rigid with margin σ_min: a failure adds equality rows, so the feasible set can only
//! shrink. Rows j ≥ 1 of the σ block are implied by row 0 but carry the gradients of the other
//! singular pairs, which matters where σ_crit is repeated (SPEC §1).
//!
//! **Solution.** A local solver (any backend of the registry, on a [`GenericNlp`] in
//! variables z = [x − x_s; t − t_s], so z = 0 is the start) is run from each start given —
//! the nominal pose, and the end pose of the sweep along the same direction. The solver's
//! word is not taken: each returned point is *certified* by [`certify`]: d is recomputed
//! from the lengths, d_F set to exactly 0, the pose realised from those tube lengths, and σ_crit
//! (a fresh SVD), lengths, triangle margins and the distance to the ray are measured; the
//! pose must also be the realisation reached by continuation along the straight roller
//! segment from the start (the same branch, not a mirror image). The direction's reach is the
//! largest certified t. It is a lower bound on the true maximum (the solver is local), never
//! an overestimate: every reported point is a verified configuration.

use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};
use solvers::truss_opt::{GenericNlp, SolverSettings, Status, VectorFn};
use truss_model::{RigiditySpectrum, Truss};

use super::sweep::VerticalMotion;
use super::AnalysisError;

/// Margin added to σ_min (and to the length and triangle bounds, in m) by the polish
/// program, so that its point certifies at the tolerance with room to spare.
const POLISH_MARGIN: f64 = 1e-5;

/// Settings of the reachability program. Defaults: σ_min 0.05, length bounds on, margin
/// 1 mm, 6 singular values, 300 iterations, the default backend.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ReachConfig {
    /// Rigidity margin σ_min. Default 0.05.
    pub sigma_min: f64,
    /// Impose L ≥ L_min (the truss's limit). Default true.
    pub length_bounds: bool,
    /// Triangle-inequality margin (m). Default 1e-3.
    pub triangle_margin: f64,
    /// Number K of smallest singular values constrained (capped at their count). Default 6.
    pub singular_values: usize,
    /// Vertical motion of the target in 3D. Default free, as the sweep.
    pub vertical: VerticalMotion,
    /// Upper bound on t (m); `None`: [`super::sweep::displacement_bound`].
    pub max_distance: Option<f64>,
    /// Backend. Default [`solvers::DEFAULT_BACKEND`].
    pub solver: String,
    /// Backend iteration cap. Default 300.
    pub max_iter: usize,
    /// Certification tolerance on σ, lengths and margins (1) and on the distance to the ray
    /// (m). Default 1e-6.
    pub tolerance: f64,
    /// Largest roller change (m) between realisations along the certification segment.
    /// Default 0.01.
    pub segment_step: f64,
    /// Largest number of continuation laps around the directions (see
    /// [`crate::analysis::workspace`]). Default 4.
    pub laps: usize,
    /// Random starts per direction in the first pass. Default 8.
    pub random_starts: usize,
    /// Half-width of the random roller displacements (m). Default 0.5.
    pub random_scale: f64,
}

impl Default for ReachConfig {
    fn default() -> Self {
        Self {
            sigma_min: solvers::truss_opt::defaults::SIGMA_MIN,
            length_bounds: true,
            triangle_margin: 1e-3,
            singular_values: 6,
            vertical: VerticalMotion::Free,
            max_distance: None,
            solver: solvers::DEFAULT_BACKEND.to_string(),
            max_iter: 300,
            tolerance: 1e-6,
            segment_step: 0.01,
            laps: 4,
            random_starts: 8,
            random_scale: 0.5,
        }
    }
}

impl ReachConfig {
    /// Check the settings; the message names the offending field.
    pub fn validate(&self) -> Result<(), AnalysisError> {
        for (name, v) in [
            ("sigma_min", self.sigma_min),
            ("tolerance", self.tolerance),
            ("segment_step", self.segment_step),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(AnalysisError::config(name, format!("{v} must be positive")));
            }
        }
        if !(self.triangle_margin.is_finite() && self.triangle_margin >= 0.0) {
            return Err(AnalysisError::config(
                "triangle_margin",
                format!("{} m must be non-negative", self.triangle_margin),
            ));
        }
        if self.singular_values == 0 || self.max_iter == 0 {
            return Err(AnalysisError::config(
                "singular_values / max_iter",
                "must be at least 1",
            ));
        }
        if let Some(d) = self.max_distance {
            if !(d.is_finite() && d > 0.0) {
                return Err(AnalysisError::config(
                    "max_distance",
                    format!("{d} m must be positive"),
                ));
            }
        }
        solvers::backend(&self.solver)?;
        Ok(())
    }

    fn max_distance_for(&self, truss: &Truss) -> f64 {
        self.max_distance
            .unwrap_or_else(|| super::sweep::displacement_bound(truss))
    }
}

/// Where a candidate configuration came from.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum ReachSource {
    /// The program started from the nominal pose.
    Nominal,
    /// The program started from the sweep's end pose.
    Sweep,
    /// The program started from the best configuration of a neighbouring direction.
    Neighbour,
    /// The program started from a random configuration.
    Random,
    /// A certified configuration of a larger failure set (valid here too: its failed
    /// rollers include ours).
    Superset {
        /// The larger failure set, 1-based labels.
        rollers: Vec<usize>,
    },
    /// No certified configuration (the reach is 0, the nominal pose).
    None,
}

impl ReachSource {
    /// Short name: "nominal", "sweep", "neighbour", "R1+R4" (a larger failure set), "none".
    pub fn name(&self) -> String {
        match self {
            ReachSource::Nominal => "nominal".into(),
            ReachSource::Sweep => "sweep".into(),
            ReachSource::Neighbour => "neighbour".into(),
            ReachSource::Random => "random".into(),
            ReachSource::Superset { rollers } => rollers
                .iter()
                .map(|r| format!("R{r}"))
                .collect::<Vec<_>>()
                .join("+"),
            ReachSource::None => "none".into(),
        }
    }
}

/// A start of the program: a configuration on the nominal branch.
#[derive(Debug, Clone, PartialEq)]
pub struct ReachStart {
    /// Where it comes from.
    pub source: ReachSource,
    /// Roller displacements d (m).
    pub rollers: DVector<f64>,
    /// Its pose x (D·N, m).
    pub pose: DVector<f64>,
}

/// A certified configuration.
#[derive(Debug, Clone, PartialEq)]
pub struct Certified {
    /// Distance along the ray, (p − p₀)·u (m).
    pub reach: f64,
    /// Target position in the plane (m).
    pub end: (f64, f64),
    /// σ_crit at the pose.
    pub sigma: f64,
    /// Roller displacements d (m), failed ones exactly 0.
    pub rollers: DVector<f64>,
    /// The pose.
    pub pose: DVector<f64>,
    /// Whether every realisation along the straight roller segment from the start also
    /// satisfied σ_crit ≥ σ_min and the length bounds (a certified path, not only a pose).
    pub segment_feasible: bool,
}

/// One run of the program.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ReachRun {
    /// Its start.
    pub source: ReachSource,
    /// Whether this is the polish stage (nearest feasible point to the stage-1 result).
    pub polish: bool,
    /// The backend's verified status.
    pub status: String,
    /// Backend iterations.
    pub iterations: usize,
    /// Certified distance (m), or `None`.
    pub reach: Option<f64>,
    /// Why certification failed, if it did.
    pub rejected: Option<String>,
}

/// The program along one direction.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DirectionReach {
    /// Direction angle θ (degrees).
    pub angle_deg: f64,
    /// Largest certified distance along the ray (m; 0 when nothing was certified).
    pub reach: f64,
    /// Target position in the plane there (m).
    pub end: (f64, f64),
    /// Which start (or failure set) gave it.
    pub source: ReachSource,
    /// σ_crit at the best configuration.
    pub sigma: f64,
    /// Whether its straight roller segment from its start was feasible throughout.
    pub segment_feasible: bool,
    /// Every run.
    pub runs: Vec<ReachRun>,
    /// The best configuration (`None` when nothing was certified).
    #[serde(skip)]
    pub best: Option<Certified>,
}

/// Fixed data of the program for one truss, direction and failure set.
struct Setup<'a> {
    truss: &'a Truss,
    config: &'a ReachConfig,
    failed: Vec<usize>,
    u: (f64, f64),
    p0: DVector<f64>,
    /// Rows spanning the complement of range Bᵀ (count × N_L).
    complement: DMatrix<f64>,
}

impl<'a> Setup<'a> {
    fn new(truss: &'a Truss, config: &'a ReachConfig, failed: &[usize], u: (f64, f64)) -> Self {
        Self {
            truss,
            config,
            failed: failed.to_vec(),
            u,
            p0: truss.target_position(truss.nominal_pose()),
            complement: range_complement(truss.roller_matrix()),
        }
    }

    /// Axes of the target held by the ray equation: x, y and, in 3D with z held, z.
    fn target_axes(&self) -> usize {
        match (self.truss.dim(), self.config.vertical) {
            (3, VerticalMotion::Held) => 3,
            _ => 2,
        }
    }

    fn radial(&self, p: &DVector<f64>) -> f64 {
        (p[0] - self.p0[0]) * self.u.0 + (p[1] - self.p0[1]) * self.u.1
    }

    /// Distance of the target from the ray (and from z₀ when held), m.
    fn off_ray(&self, p: &DVector<f64>) -> f64 {
        let t = self.radial(p);
        let ex = p[0] - self.p0[0] - t * self.u.0;
        let ey = p[1] - self.p0[1] - t * self.u.1;
        let ez = if self.target_axes() == 3 {
            p[2] - self.p0[2]
        } else {
            0.0
        };
        (ex * ex + ey * ey + ez * ez).sqrt()
    }

    /// The program from pose `xs`, in z = [x − x_s; t − t_s]: maximise t (`polish` false), or
    /// (`polish` true) find the feasible point nearest to x_s, min ½‖z‖², with σ_min raised
    /// by the polish margin so that the result certifies with room to spare.
    fn program(&self, xs: &DVector<f64>, polish: bool) -> Result<GenericNlp, AnalysisError> {
        let truss = self.truss;
        let n = truss.num_coords();
        let nz = n + 1;
        let ps = truss.target_position(xs);
        let ts = self.radial(&ps);
        let t_max = self.config.max_distance_for(truss);
        // Linear equalities: fixed coordinates, and the ray.
        let axes = self.target_axes();
        let nf = truss.fixed().len();
        let mut a = DMatrix::zeros(nf + axes, nz);
        let mut b = DVector::zeros(nf + axes);
        let x0 = truss.nominal_pose();
        for (r, f) in truss.fixed().iter().enumerate() {
            let i = truss.coord(f.vertex, f.axis);
            a[(r, i)] = 1.0;
            b[r] = x0[i] - xs[i];
        }
        let dir = [self.u.0, self.u.1, 0.0];
        for k in 0..axes {
            let r = nf + k;
            a[(r, truss.coord(truss.target(), k))] = 1.0;
            a[(r, n)] = -dir[k];
            b[r] = self.p0[k] + ts * dir[k] - ps[k];
        }
        let mut q = DVector::zeros(nz);
        let mut p = DMatrix::zeros(nz, nz);
        if polish {
            p.fill_with_identity();
        } else {
            q[n] = -1.0;
        }
        let box_width = 2.0 * t_max;
        let mut lo = vec![-box_width; nz];
        let mut hi = vec![box_width; nz];
        lo[n] = -ts;
        hi[n] = t_max - ts;
        let nlp = GenericNlp::new(nz)
            .quadratic(p, q)?
            .equalities(a, b)?
            .bounds(&lo, &hi)?;
        let (m_eq, eq) = self.equality_rows(xs);
        let extra = if polish { POLISH_MARGIN } else { 0.0 };
        let (m_in, ineq) = self.inequality_rows(xs, extra);
        Ok(nlp
            .nonlinear_equalities(m_eq, eq)
            .nonlinear_inequalities(m_in, ineq))
    }

    /// h(z) = [N; P_F] (L(x) − L₀) with Jacobian [N; P_F] R(x).
    fn equality_rows(&self, xs: &DVector<f64>) -> (usize, VectorFn) {
        let truss = self.truss.clone();
        let pinv = self.truss.roller_matrix_pinv();
        let mut list: Vec<_> = self.complement.row_iter().map(|r| r.into_owned()).collect();
        list.extend(self.failed.iter().map(|&i| pinv.row(i).into_owned()));
        let m = list.len();
        let rows = if m == 0 {
            DMatrix::zeros(0, self.truss.num_edges())
        } else {
            DMatrix::from_rows(&list)
        };
        let xs = xs.clone();
        let f: VectorFn = Box::new(move |z, h, jac| {
            let n = truss.num_coords();
            let x = &xs + z.rows(0, n);
            match (truss.edge_lengths(&x), truss.rigidity_matrix(&x)) {
                (Ok(l), Ok(r)) => {
                    h.copy_from(&(&rows * (l - truss.nominal_lengths())));
                    jac.view_mut((0, 0), (m, n)).copy_from(&(&rows * r));
                }
                _ => h.fill(f64::NAN),
            }
        });
        (m, f)
    }

    /// g(z) = [σ_j − σ_min; L − L_min; L_a + L_b − L_c − margin] ≥ 0 with Jacobians.
    /// `extra` raises every bound (σ_min, L_min, the margin) by that much.
    fn inequality_rows(&self, xs: &DVector<f64>, extra: f64) -> (usize, VectorFn) {
        let truss = self.truss.clone();
        let count = truss.num_edges().min(truss.num_coords()) - truss.num_rigid_modes();
        let k = self.config.singular_values.min(count.max(1));
        let n_len = if self.config.length_bounds {
            truss.num_edges()
        } else {
            0
        };
        let n_tri = 3 * truss.num_triangles();
        // The branch row: sign(det K(x)) = sign(det K(x₀)), K = [R; A_fixed] (square trusses).
        let branch = branch_reference(&truss);
        let m = k + n_len + n_tri + usize::from(branch.is_some());
        let sigma_min = self.config.sigma_min + extra;
        let l_min = truss.limits().length_min + extra;
        let margin = self.config.triangle_margin + extra;
        let xs = xs.clone();
        let f: VectorFn = Box::new(move |z, g, jac| {
            let n = truss.num_coords();
            let x = &xs + z.rows(0, n);
            let (l, r) = match (truss.edge_lengths(&x), truss.rigidity_matrix(&x)) {
                (Ok(l), Ok(r)) => (l, r),
                _ => {
                    g.fill(f64::NAN);
                    return;
                }
            };
            let spectrum = match RigiditySpectrum::from_matrix(&truss, &x, r.clone()) {
                Ok(s) => s,
                Err(_) => {
                    g.fill(f64::NAN);
                    return;
                }
            };
            for j in 0..k {
                let jj = j.min(spectrum.sigma.len() - 1);
                g[j] = spectrum.sigma[jj] - sigma_min;
                let grad = spectrum.value_gradient(&truss, jj);
                jac.view_mut((j, 0), (1, n)).copy_from(&grad.transpose());
            }
            for e in 0..n_len {
                g[k + e] = l[e] - l_min;
                jac.view_mut((k + e, 0), (1, n)).copy_from(&r.row(e));
            }
            for t in 0..n_tri / 3 {
                for c in 0..3 {
                    let row = k + n_len + 3 * t + c;
                    let (e1, e2, e3) = (3 * t + c, 3 * t + (c + 1) % 3, 3 * t + (c + 2) % 3);
                    g[row] = l[e1] + l[e2] - l[e3] - margin;
                    let grad = r.row(e1) + r.row(e2) - r.row(e3);
                    jac.view_mut((row, 0), (1, n)).copy_from(&grad);
                }
            }
            if let Some(scale) = branch {
                let row = k + n_len + n_tri;
                match scaled_determinant(&truss, &x, &r, scale) {
                    Some((value, grad)) => {
                        g[row] = value;
                        jac.view_mut((row, 0), (1, n)).copy_from(&grad.transpose());
                    }
                    None => g[row] = f64::NAN,
                }
            }
        });
        (m, f)
    }

    /// Roller displacements of pose `x`, d = (Bᵀ)⁺(L(x) − L₀), with d_F set to exactly 0.
    fn rollers_of(&self, x: &DVector<f64>) -> Result<DVector<f64>, String> {
        let lengths = self.truss.edge_lengths(x).map_err(|e| e.to_string())?;
        let mut d = self.truss.roller_matrix_pinv() * (lengths - self.truss.nominal_lengths());
        for &i in &self.failed {
            d[i] = 0.0;
        }
        Ok(d)
    }

    /// Realise roller displacements `d` continuing from pose `from`.
    fn realise(&self, d: &DVector<f64>, from: &DVector<f64>) -> Result<DVector<f64>, String> {
        let lengths = self.truss.nominal_lengths() + self.truss.roller_matrix() * d;
        self.truss
            .realise(&lengths, from)
            .map_err(|e| e.to_string())
    }

    /// Whether pose `x` satisfies σ_crit ≥ σ_min, the length bounds and the triangle margins
    /// within tolerance; with σ_crit.
    fn holds(&self, x: &DVector<f64>) -> Result<(bool, f64), String> {
        let tol = self.config.tolerance;
        let sigma = self.truss.sigma_crit(x).map_err(|e| e.to_string())?;
        let l = self.truss.edge_lengths(x).map_err(|e| e.to_string())?;
        let short = self.config.length_bounds && l.min() < self.truss.limits().length_min - tol;
        let flat = (0..self.truss.num_triangles()).any(|t| {
            (0..3).any(|c| {
                let (a, b, o) = (l[3 * t + c], l[3 * t + (c + 1) % 3], l[3 * t + (c + 2) % 3]);
                a + b - o < self.config.triangle_margin - tol
            })
        });
        Ok((
            sigma >= self.config.sigma_min - tol && !short && !flat,
            sigma,
        ))
    }
}

/// det K(x₀) of K = [R; A_fixed] at the nominal pose when K is square (minimally rigid
/// trusses), the scale of the branch row; `None` otherwise.
fn branch_reference(truss: &Truss) -> Option<f64> {
    let r = truss.rigidity_matrix(truss.nominal_pose()).ok()?;
    let k = truss.constraint_matrix(&r);
    let det = (k.nrows() == k.ncols()).then(|| k.determinant())?;
    (det.is_finite() && det != 0.0).then_some(det)
}

/// det K(x)/det K(x₀) and its gradient, ∂det/∂x_k = det · tr(K⁻¹ ∂R/∂x_k) (Jacobi's formula;
/// ∂K/∂x_k is ∂R/∂x_k above the constant A_fixed rows). Positive on the nominal branch.
fn scaled_determinant(
    truss: &Truss,
    x: &DVector<f64>,
    r: &DMatrix<f64>,
    scale: f64,
) -> Option<(f64, DVector<f64>)> {
    let k = truss.constraint_matrix(r);
    let lu = k.lu();
    let det = lu.determinant();
    let value = det / scale;
    let n = truss.num_coords();
    let mut grad = DVector::zeros(n);
    if let Some(inv) = lu.try_inverse() {
        for c in 0..n {
            let mut e = DVector::zeros(n);
            e[c] = 1.0;
            let dr = truss.rigidity_matrix_derivative(x, &e).ok()?;
            // tr(K⁻¹ [dR; 0]) = Σ_ij (K⁻¹)_ji dR_ij over the rows of R.
            let mut tr = 0.0;
            for i in 0..dr.nrows() {
                for j in 0..n {
                    tr += inv[(j, i)] * dr[(i, j)];
                }
            }
            grad[c] = value * tr;
        }
    }
    value.is_finite().then_some((value, grad))
}

/// Rows spanning the orthogonal complement of the column space of `bt` (N_L × m), from its
/// SVD: the left singular vectors of (numerically) zero singular values.
fn range_complement(bt: &DMatrix<f64>) -> DMatrix<f64> {
    let rows = bt.nrows();
    // Pad to a square matrix so that the SVD returns a full set of left singular vectors.
    let mut padded = DMatrix::zeros(rows, rows);
    padded.columns_mut(0, bt.ncols()).copy_from(bt);
    let svd = padded.svd(true, false);
    let smax = svd.singular_values.max().max(1.0);
    let list: Vec<_> = match &svd.u {
        Some(u) => svd
            .singular_values
            .iter()
            .enumerate()
            .filter(|(_, s)| **s <= 1e-9 * smax)
            .map(|(j, _)| u.column(j).transpose())
            .collect(),
        None => Vec::new(),
    };
    if list.is_empty() {
        DMatrix::zeros(0, rows)
    } else {
        DMatrix::from_rows(&list)
    }
}

/// Certify the candidate pose `x` reached from `start` (see the module docs).
fn certify(setup: &Setup, start: &ReachStart, x: &DVector<f64>) -> Result<Certified, String> {
    let truss = setup.truss;
    let tol = setup.config.tolerance;
    let lengths = truss.edge_lengths(x).map_err(|e| e.to_string())?;
    let d = setup.rollers_of(x)?;
    let tube = truss.nominal_lengths() + truss.roller_matrix() * &d;
    let off_tube = (&tube - &lengths).amax();
    if off_tube > 1e3 * tol {
        return Err(format!(
            "not a configuration of the tubes (|L − (L₀ + Bᵀd)| = {off_tube:.1e} m)"
        ));
    }
    let mut anchor = x.clone();
    for f in truss.fixed() {
        let i = truss.coord(f.vertex, f.axis);
        anchor[i] = truss.nominal_pose()[i];
    }
    let pose = setup.realise(&d, &anchor)?;
    // The branch: follow the straight line from the start pose to the candidate, each point's
    // tube configuration realised from the previous one (a continuous path of the robot).
    let span = (&d - &start.rollers).amax().max((x - &start.pose).amax());
    let pieces = ((span / setup.config.segment_step).ceil() as usize).max(1);
    let mut along = start.pose.clone();
    let mut segment_feasible = true;
    for s in 1..=pieces {
        let xs = &start.pose + (x - &start.pose) * (s as f64 / pieces as f64);
        let ds = if s == pieces {
            d.clone()
        } else {
            setup.rollers_of(&xs)?
        };
        along = setup
            .realise(&ds, &along)
            .map_err(|e| format!("the path from the start has no realisation: {e}"))?;
        if s < pieces {
            segment_feasible &= setup.holds(&along)?.0;
        }
    }
    let branch = (&along - &pose).amax();
    if branch > 1e3 * tol {
        return Err(format!(
            "another realisation of the same tube lengths ({branch:.2e} m from the one \
             reached by the path from the start)"
        ));
    }
    let (holds, sigma) = setup.holds(&pose)?;
    if !holds {
        return Err(format!(
            "σ_crit {sigma:.6}, a length or a triangle margin violates the limits"
        ));
    }
    let p = truss.target_position(&pose);
    let off = setup.off_ray(&p);
    if off > 10.0 * tol {
        return Err(format!("the target is {off:.1e} m off the ray"));
    }
    Ok(Certified {
        reach: setup.radial(&p),
        end: (p[0], p[1]),
        sigma,
        rollers: d,
        pose,
        segment_feasible,
    })
}

/// The program along direction `u` (unit, planar) with angle `angle_deg`, for failure set
/// `failed` (0-based), from each start. Deterministic. `Err` only for a setup failure.
pub fn reach_direction(
    truss: &Truss,
    config: &ReachConfig,
    failed: &[usize],
    angle_deg: f64,
    u: (f64, f64),
    starts: &[ReachStart],
) -> Result<DirectionReach, AnalysisError> {
    let setup = Setup::new(truss, config, failed, u);
    let settings = SolverSettings {
        max_iter: config.max_iter,
        ..SolverSettings::default()
    };
    let mut solver = solvers::backend_with(&config.solver, settings)?;
    let mut runs = Vec::with_capacity(starts.len());
    let mut best: Option<(Certified, ReachSource)> = None;
    let n = truss.num_coords();
    for start in starts {
        // Stage 0: the feasible point nearest the start; stage 1: maximise t from the start;
        // stage 2: the feasible point nearest the stage-1 result.
        let mut from = start.pose.clone();
        for (stage, polish) in [(0, true), (1, false), (2, true)] {
            if stage == 1 {
                from = start.pose.clone();
            }
            let program = setup.program(&from, polish)?;
            let z0 = DVector::zeros(n + 1);
            let (status, iterations, x) = match solver.solve_generic(&program, &z0) {
                Ok((raw, _)) => (raw.status, raw.iterations, &from + raw.z.rows(0, n)),
                Err(e) => {
                    runs.push(ReachRun {
                        source: start.source.clone(),
                        polish,
                        status: Status::NumericalFailure.to_string(),
                        iterations: 0,
                        reach: None,
                        rejected: Some(e.to_string()),
                    });
                    break;
                }
            };
            let certified = certify(&setup, start, &x);
            runs.push(ReachRun {
                source: start.source.clone(),
                polish,
                status: status.to_string(),
                iterations,
                reach: certified.as_ref().ok().map(|c| c.reach),
                rejected: certified.as_ref().err().cloned(),
            });
            if let Ok(c) = certified {
                if !best.as_ref().is_some_and(|(b, _)| c.reach <= b.reach) {
                    best = Some((c, start.source.clone()));
                }
            }
            from = x;
        }
    }
    let p0 = truss.target_position(truss.nominal_pose());
    Ok(match best {
        Some((c, source)) if c.reach > 0.0 => DirectionReach {
            angle_deg,
            reach: c.reach,
            end: c.end,
            source,
            sigma: c.sigma,
            segment_feasible: c.segment_feasible,
            runs,
            best: Some(c),
        },
        _ => DirectionReach {
            angle_deg,
            reach: 0.0,
            end: (p0[0], p0[1]),
            source: ReachSource::None,
            sigma: truss.sigma_crit(truss.nominal_pose())?,
            segment_feasible: true,
            runs,
            best: None,
        },
    })
}
