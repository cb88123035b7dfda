//! The four subsets of the library, each built deterministically (fixed seeds, fixed
//! backends, no timing involved), so that the same version gives the same problems.
//!
//! - **paper**: the testbed and the octahedron. Poses: evenly spaced states of one
//!   failure-free square-path run (ideal plant, exact state) and states of radial pushes
//!   into the rigidity boundary; at each pose, the step with every failure set of at most
//!   two rollers (none, every single, every double).
//! - **boundary**: poses with σ_crit at 1.05, 1.25 and 1.45 σ_min on both presets and the
//!   small generators, with and without R1 failed, each accepted only when the barrier is
//!   verified active there (as for `truss bench`'s near-boundary case: the barrier-free
//!   optimum breaks the DTCBF and the reference backend's solution has slack within 1e-6).
//! - **scale**: the nominal-pose step of strips, lattices and octahedron chains from 3 to
//!   1001 triangles, σ_min lowered to ½ σ_crit(x_nominal) where that is smaller
//!   ([`scale_sigma_min`]). Trusses above [`LibraryOptions::build_cap`] are recorded without
//!   building them (their construction alone takes long) and rebuilt when run.
//! - **hs**: the Hock–Schittkowski problems of [`solvers::truss_opt::hs`].

use nalgebra::DVector;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use solvers::truss_opt::{defaults, NlpSolver};
use truss_model::Truss;

use super::problem::{HsSpec, ProblemFile, ProblemSpec, StepSpec, SuiteProblem};
use super::{Progress, SuiteError, SUITE_VERSION};
use crate::bench::cases::{barrier_of, binds};
use crate::control::controller::{build_problem, Controller, ControllerConfig};
use crate::control::path::SquarePath;
use crate::control::plant::{Plant, SimulatedPlant, SimulatedPlantConfig};
use solvers::truss_opt::hs::{hs_problem, HS_NAMES};

/// σ_min of a scale problem: min(σ_min, ½ σ_crit(x_nominal)), as in the scaling study. A
/// long strip's nominal pose has σ_crit below the default σ_min (0.011 on strip-51), so with
/// it the step would be a recovery from inside the forbidden region, not the routine step
/// the subset measures; with this margin the barrier is present and evaluated but does not
/// bind.
pub fn scale_sigma_min(sigma_min: f64, sigma_crit: f64) -> f64 {
    sigma_min.min(0.5 * sigma_crit)
}

/// Subset names, in the order `--suite` runs them.
pub const SUBSETS: [&str; 4] = ["paper", "boundary", "scale", "hs"];

/// Objective floor of step problems: their objectives are of order 10⁻³ (speeds of a few
/// cm/s, squared), so an optimum near 0 is judged to 10⁻⁶ · tol absolutely.
pub const STEP_OBJECTIVE_FLOOR: f64 = 1e-6;
/// Objective floor of the Hock–Schittkowski problems (their usual 1 + |f*| scale).
pub const HS_OBJECTIVE_FLOOR: f64 = 1.0;

/// What the subsets contain. [`LibraryOptions::default`] is the library of
/// [`SUITE_VERSION`]; tests use smaller ones.
#[derive(Debug, Clone, PartialEq)]
pub struct LibraryOptions {
    /// Backend that drives the runs the paper poses come from and that verifies the
    /// boundary poses active.
    pub reference: String,
    /// Trusses of the paper subset.
    pub paper_trusses: Vec<String>,
    /// Square-path poses per truss (evenly spaced over the run, the first the nominal).
    pub square_poses: usize,
    /// Radial push directions per truss (in the x–y plane).
    pub radial_directions: usize,
    /// Periods of each radial push; poses are taken at its middle and its last period.
    pub radial_steps: usize,
    /// Largest failure set (rollers) of the paper subset.
    pub max_failures: usize,
    /// Trusses of the boundary subset.
    pub boundary_trusses: Vec<String>,
    /// σ_crit / σ_min of the boundary poses.
    pub boundary_margins: Vec<f64>,
    /// Failure sets of the boundary subset (0-based).
    pub boundary_failures: Vec<Vec<usize>>,
    /// Trusses of the scale subset.
    pub scale_trusses: Vec<String>,
    /// Scale trusses with more triangles are recorded without being built.
    pub build_cap: usize,
    /// Hock–Schittkowski problems.
    pub hs: Vec<String>,
}

impl Default for LibraryOptions {
    fn default() -> Self {
        let s = |v: &[&str]| v.iter().map(|x| x.to_string()).collect::<Vec<_>>();
        let mut scale = Vec::new();
        for n in [3, 11, 51, 101, 251, 501, 1001] {
            scale.push(format!("strip-{n}"));
        }
        for k in [2, 4, 7, 10, 14, 22, 40] {
            scale.push(format!("lattice-{k}"));
        }
        for n in [1, 4, 17, 34, 84, 167, 200] {
            scale.push(format!("octahedron-chain-{n}"));
        }
        Self {
            reference: reference_name().to_string(),
            paper_trusses: s(&["testbed-2d", "octahedron-3d"]),
            square_poses: 4,
            radial_directions: 4,
            radial_steps: 12,
            max_failures: 2,
            boundary_trusses: s(&[
                "testbed-2d",
                "octahedron-3d",
                "strip-5",
                "lattice-3",
                "octahedron-chain-2",
            ]),
            boundary_margins: vec![1.05, 1.25, 1.45],
            boundary_failures: vec![Vec::new(), vec![0]],
            scale_trusses: scale,
            build_cap: 60,
            hs: s(&HS_NAMES),
        }
    }
}

/// The default backend when compiled in, else the first compiled-in one.
pub fn reference_name() -> &'static str {
    let available = solvers::available();
    if available.contains(&solvers::DEFAULT_BACKEND) {
        solvers::DEFAULT_BACKEND
    } else {
        available
            .first()
            .copied()
            .unwrap_or(solvers::DEFAULT_BACKEND)
    }
}

/// Triangles of a generator name ("strip-51", "lattice-7", "octahedron-chain-17") without
/// building it; None for another name.
pub fn generator_triangles(name: &str) -> Option<usize> {
    let num = |prefix: &str| name.strip_prefix(prefix)?.parse::<usize>().ok();
    if let Some(k) = num("octahedron-chain-") {
        return Some(4 + 3 * k.saturating_sub(1));
    }
    if let Some(n) = num("strip-") {
        return Some(n);
    }
    num("lattice-").map(|k| k * (k + 1) / 2)
}

/// The velocity of the first step of a square-path run at the nominal pose: towards the
/// first corner at the default target speed.
pub fn first_corner_velocity(truss: &Truss) -> DVector<f64> {
    let centre = truss.target_position(truss.nominal_pose());
    let square = SquarePath::centred(&centre, 0.45);
    let towards = square
        .corners
        .first()
        .map(|c| c - &centre)
        .unwrap_or_else(|| DVector::zeros(truss.dim()));
    at_speed(towards, truss.dim())
}

fn at_speed(v: DVector<f64>, dim: usize) -> DVector<f64> {
    let norm = v.norm();
    if norm > 0.0 && norm.is_finite() {
        v * (defaults::TARGET_SPEED_MAX / norm)
    } else {
        let mut e = DVector::zeros(dim);
        e[0] = defaults::TARGET_SPEED_MAX;
        e
    }
}

/// Build subset `name` (without best known objectives: [`super::fill_best_known`]).
pub fn build_subset(name: &str, options: &LibraryOptions) -> Result<ProblemFile, SuiteError> {
    build_subset_with(name, options, &super::no_progress)
}

/// [`build_subset`], reporting its progress (one item per truss, or per truss and failure
/// set for the boundary subset).
pub fn build_subset_with(
    name: &str,
    options: &LibraryOptions,
    progress: &dyn Fn(Progress<'_>),
) -> Result<ProblemFile, SuiteError> {
    let problems = match name {
        "paper" => paper(options, progress)?,
        "boundary" => boundary(options, progress)?,
        "scale" => scale(options, progress)?,
        "hs" => hs(options)?,
        _ => {
            return Err(SuiteError::UnknownSubset {
                name: name.to_string(),
            })
        }
    };
    Ok(ProblemFile {
        suite_version: SUITE_VERSION,
        subset: name.to_string(),
        problems,
    })
}

fn piece_names(
    truss: &Truss,
    config: &ControllerConfig,
    failures: &[usize],
) -> Result<Vec<String>, SuiteError> {
    Ok(build_problem(truss, config, failures)?
        .pieces()
        .iter()
        .map(|p| p.name().to_string())
        .collect())
}

fn step(
    subset: &str,
    id: String,
    truss: &Truss,
    config: &ControllerConfig,
    x: &DVector<f64>,
    velocity: &DVector<f64>,
    failures: &[usize],
    sigma_crit: Option<f64>,
) -> Result<SuiteProblem, SuiteError> {
    Ok(SuiteProblem {
        id,
        subset: subset.to_string(),
        spec: ProblemSpec::Step(StepSpec {
            truss: truss.name().to_string(),
            triangles: truss.num_triangles(),
            x: x.iter().copied().collect(),
            velocity: velocity.iter().copied().collect(),
            nominal_pose: false,
            broken: failures.iter().map(|i| i + 1).collect(),
            controller: config.clone(),
            pieces: piece_names(truss, config, failures)?,
            sigma_crit,
        }),
        objective_floor: STEP_OBJECTIVE_FLOOR,
        best_known: None,
        infeasible: None,
    })
}

/// Every set of at most `max` rollers out of `m`, by size then lexicographically.
pub fn failure_sets(m: usize, max: usize) -> Vec<Vec<usize>> {
    let mut sets = vec![Vec::new()];
    let mut frontier = vec![Vec::new()];
    for _ in 0..max.min(m) {
        let mut next = Vec::new();
        for s in &frontier {
            let from = s.last().map_or(0, |&l: &usize| l + 1);
            for i in from..m {
                let mut t: Vec<usize> = s.clone();
                t.push(i);
                next.push(t);
            }
        }
        sets.extend(next.iter().cloned());
        frontier = next;
    }
    sets
}

/// (label, pose, velocity) of the states the paper subset is built at.
fn paper_poses(
    truss: &Truss,
    config: &ControllerConfig,
    options: &LibraryOptions,
) -> Result<Vec<(String, DVector<f64>, DVector<f64>)>, SuiteError> {
    let mut out = Vec::new();
    // One failure-free square-path run on the ideal plant, the controller given the exact
    // state.
    let mut controller = Controller::new(
        truss,
        config.clone(),
        solvers::backend(&options.reference)?,
        Vec::new(),
    )?;
    let mut plant = SimulatedPlant::new(truss, SimulatedPlantConfig::default())?;
    let square = SquarePath::centred(&truss.target_position(truss.nominal_pose()), 0.45);
    let mut states = Vec::new();
    let mut corner = 0;
    for _ in 0..600 {
        let x = plant.pose().clone();
        while corner < square.corners.len()
            && (truss.target_position(&x) - &square.corners[corner]).norm() <= square.tolerance
        {
            corner += 1;
        }
        if corner == square.corners.len() {
            break;
        }
        let s = controller.step(&x, &square.corners[corner]);
        states.push((x, s.target_velocity.clone()));
        plant.apply(&s.command, config.dt)?;
    }
    let k = options.square_poses.min(states.len());
    for i in 0..k {
        let (x, v) = &states[i * states.len() / k];
        out.push((format!("square-{i}"), x.clone(), v.clone()));
    }
    // Radial pushes into the boundary.
    let dirs = options.radial_directions;
    for j in 0..dirs {
        let angle = std::f64::consts::TAU * (j as f64 + 0.5) / dirs as f64;
        let mut unit = DVector::zeros(truss.dim());
        unit[0] = angle.cos();
        unit[1] = angle.sin();
        let mut controller = Controller::new(
            truss,
            config.clone(),
            solvers::backend(&options.reference)?,
            Vec::new(),
        )?;
        let mut plant = SimulatedPlant::new(truss, SimulatedPlantConfig::default())?;
        let goal = truss.target_position(truss.nominal_pose()) + &unit * 1.0;
        let n = options.radial_steps.max(2);
        for k in 0..n {
            let x = plant.pose().clone();
            let s = controller.step(&x, &goal);
            if k == n / 2 || k == n - 1 {
                out.push((format!("radial-{j}-{k}"), x, s.target_velocity.clone()));
            }
            plant.apply(&s.command, config.dt)?;
        }
    }
    Ok(out)
}

fn paper(
    options: &LibraryOptions,
    progress: &dyn Fn(Progress<'_>),
) -> Result<Vec<SuiteProblem>, SuiteError> {
    let config = ControllerConfig::default();
    let mut problems = Vec::new();
    progress(Progress::Stage {
        name: "paper poses",
        total: options.paper_trusses.len(),
    });
    for name in &options.paper_trusses {
        let truss = truss_model::named(name)?;
        let sets = failure_sets(truss.num_rollers(), options.max_failures);
        for (label, x, v) in paper_poses(&truss, &config, options)? {
            let sigma = truss.sigma_crit(&x).ok();
            for f in &sets {
                let id = format!(
                    "paper/{}/{label}/{}",
                    truss.name(),
                    Truss::failure_set_label(f)
                );
                problems.push(step("paper", id, &truss, &config, &x, &v, f, sigma)?);
            }
        }
        progress(Progress::Item { name });
    }
    Ok(problems)
}

/// Roller-space directions tried per (truss, failure set) before giving up on a margin.
pub const BOUNDARY_DIRECTIONS: usize = 64;

/// Relative accuracy of σ_crit at a boundary pose: the bisection along a ray stops once
/// σ_crit is within this of the target (from above).
pub const MARGIN_RTOL: f64 = 1e-6;

/// The pose at roller displacements `d`, realised from the nearby pose `warm` (the fixed
/// coordinates are the same on every pose, so the result is the realisation on the branch
/// `warm` lies on); None when it does not realise.
fn realise_near(truss: &Truss, d: &DVector<f64>, warm: &DVector<f64>) -> Option<DVector<f64>> {
    let lengths = truss.nominal_lengths() + truss.roller_matrix() * d;
    truss.realise(&lengths, warm).ok()
}

/// Along the roller-space ray s·`dir` from the nominal pose, for each target of `targets`
/// the first pose where σ_crit has fallen to just above it (within [`MARGIN_RTOL`]) and
/// its scale s; None for a target the ray does not reach before s = 2 or before the
/// realisation fails.
///
/// One march serves every target: s grows from `first` by factors of 1.5, each pose
/// realised from the previous one, until σ_crit is below the smallest target; each target
/// is then bisected inside its bracket, again realising from the bracket's lower pose. This
/// is the search of [`Truss::pose_at_margin`] run once per ray instead of once per target,
/// with warm-started realisations (a few Newton steps each instead of a continuation from
/// the nominal pose).
pub fn ray_poses(
    truss: &Truss,
    dir: &DVector<f64>,
    targets: &[f64],
    first: f64,
) -> Vec<Option<(DVector<f64>, f64)>> {
    let sigma = |x: &DVector<f64>| truss.sigma_crit(x).ok();
    let lowest = targets.iter().copied().fold(f64::INFINITY, f64::min);
    // The march: (s, pose, σ_crit) with σ above `lowest`, then the first point below (or
    // unrealisable, σ = None).
    let mut march: Vec<(f64, DVector<f64>, f64)> = Vec::new();
    let mut end: Option<f64> = None;
    let mut warm = truss.nominal_pose().clone();
    let mut s = first;
    while s < 2.0 {
        match realise_near(truss, &(dir * s), &warm).and_then(|x| sigma(&x).map(|v| (x, v))) {
            Some((x, v)) if v > lowest => {
                warm = x.clone();
                march.push((s, x, v));
            }
            _ => {
                end = Some(s);
                break;
            }
        }
        s *= 1.5;
    }
    targets
        .iter()
        .map(|&target| {
            // The bracket: the last march point above the target, the next one not.
            let k = march.iter().position(|p| p.2 <= target);
            let (lo_i, hi) = match k {
                Some(0) => return None,
                Some(k) => (k - 1, march[k].0),
                None => (march.len().checked_sub(1)?, end?),
            };
            let (mut lo, mut x_lo, mut v_lo) = march[lo_i].clone();
            let mut hi = hi;
            for _ in 0..60 {
                if v_lo <= target * (1.0 + MARGIN_RTOL) {
                    break;
                }
                let mid = 0.5 * (lo + hi);
                match realise_near(truss, &(dir * mid), &x_lo)
                    .and_then(|x| sigma(&x).map(|v| (x, v)))
                {
                    Some((x, v)) if v > target => (lo, x_lo, v_lo) = (mid, x, v),
                    _ => hi = mid,
                }
            }
            Some((x_lo, lo))
        })
        .collect()
}

/// Whether the barrier is active at pose `x` with commanded velocity `velocity` for
/// `failures` (module documentation): the barrier-free optimum breaks the DTCBF and the
/// reference backend's solution has slack within [`ACTIVE_SLACK`](crate::bench::cases::ACTIVE_SLACK).
fn barrier_active(
    truss: &Truss,
    failures: &[usize],
    config: &ControllerConfig,
    x: &DVector<f64>,
    velocity: &DVector<f64>,
    reference: &mut dyn NlpSolver,
) -> Result<bool, SuiteError> {
    let barrier = barrier_of(config)?;
    let mut free = config.clone();
    free.barrier = false;
    let input = solvers::truss_opt::StepInput {
        x: x.clone(),
        dt: config.dt,
        target_velocity: velocity.clone(),
    };
    let (Ok(mut with), Ok(mut without)) = (
        build_problem(truss, config, failures),
        build_problem(truss, &free, failures),
    ) else {
        return Ok(false);
    };
    if with.set_state(&input).is_err() || without.set_state(&input).is_err() {
        return Ok(false);
    }
    Ok(binds(&with, &without, &barrier, reference)?)
}

/// For each margin of `margins`, a pose with σ_crit = margin·σ_min (from above, within
/// [`MARGIN_RTOL`]) at which the barrier is active for `failures`, with its commanded
/// velocity (towards where the ray heads) and σ_crit; from up to [`BOUNDARY_DIRECTIONS`]
/// seeded roller-space directions (the failed rollers' components zero), each direction's
/// ray serving every margin not yet found.
fn boundary_poses(
    truss: &Truss,
    failures: &[usize],
    config: &ControllerConfig,
    margins: &[f64],
    seed: u64,
    reference: &mut dyn NlpSolver,
) -> Result<Vec<Option<(DVector<f64>, DVector<f64>, f64)>>, SuiteError> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let m = truss.num_rollers();
    let mut found: Vec<Option<(DVector<f64>, DVector<f64>, f64)>> = vec![None; margins.len()];
    for _ in 0..BOUNDARY_DIRECTIONS {
        if found.iter().all(Option::is_some) {
            break;
        }
        let mut dir: DVector<f64> = DVector::from_fn(m, |i, _| {
            if failures.contains(&i) {
                0.0
            } else {
                StandardNormal.sample(&mut rng)
            }
        });
        let norm = dir.norm();
        if norm.is_nan() || norm <= 1e-6 {
            continue;
        }
        dir /= norm;
        let open: Vec<usize> = (0..margins.len()).filter(|&i| found[i].is_none()).collect();
        let targets: Vec<f64> = open
            .iter()
            .map(|&i| margins[i] * config.sigma_min)
            .collect();
        for (&i, pose) in open.iter().zip(ray_poses(truss, &dir, &targets, 0.02)) {
            let Some((x, s)) = pose else { continue };
            let Some(ahead) = realise_near(truss, &(&dir * (s + 1e-3)), &x) else {
                continue;
            };
            let velocity = at_speed(
                truss.target_position(&ahead) - truss.target_position(&x),
                truss.dim(),
            );
            let Ok(sigma) = truss.sigma_crit(&x) else {
                continue;
            };
            if barrier_active(truss, failures, config, &x, &velocity, reference)? {
                found[i] = Some((x, velocity, sigma));
            }
        }
    }
    Ok(found)
}

fn boundary(
    options: &LibraryOptions,
    progress: &dyn Fn(Progress<'_>),
) -> Result<Vec<SuiteProblem>, SuiteError> {
    let config = ControllerConfig::default();
    let mut reference = solvers::backend(&options.reference)?;
    let mut problems = Vec::new();
    progress(Progress::Stage {
        name: "boundary poses",
        total: options.boundary_trusses.len() * options.boundary_failures.len(),
    });
    for (t, name) in options.boundary_trusses.iter().enumerate() {
        let truss = truss_model::named(name)?;
        for (fi, failures) in options.boundary_failures.iter().enumerate() {
            let label = format!("{name} {}", Truss::failure_set_label(failures));
            if failures.iter().any(|&i| i >= truss.num_rollers()) {
                progress(Progress::Item { name: &label });
                continue;
            }
            let seed = 1000 * t as u64 + 100 * fi as u64 + 17;
            let poses = boundary_poses(
                &truss,
                failures,
                &config,
                &options.boundary_margins,
                seed,
                reference.as_mut(),
            )?;
            for (&margin, pose) in options.boundary_margins.iter().zip(poses) {
                let Some((x, v, sigma)) = pose else { continue };
                let id = format!(
                    "boundary/{}/margin-{margin}/{}",
                    truss.name(),
                    Truss::failure_set_label(failures)
                );
                problems.push(step(
                    "boundary",
                    id,
                    &truss,
                    &config,
                    &x,
                    &v,
                    failures,
                    Some(sigma),
                )?);
            }
            progress(Progress::Item { name: &label });
        }
    }
    Ok(problems)
}

fn scale(
    options: &LibraryOptions,
    progress: &dyn Fn(Progress<'_>),
) -> Result<Vec<SuiteProblem>, SuiteError> {
    let config = ControllerConfig::default();
    let small = truss_model::named("testbed-2d")?;
    let mut problems = Vec::new();
    progress(Progress::Stage {
        name: "scale trusses",
        total: options.scale_trusses.len(),
    });
    for name in &options.scale_trusses {
        let triangles = generator_triangles(name).ok_or_else(|| SuiteError::BadProblem {
            id: name.clone(),
            reason: "scale trusses are strip-N, lattice-K or octahedron-chain-N".into(),
        })?;
        let id = format!("scale/{name}/nominal");
        if triangles <= options.build_cap {
            let truss = truss_model::named(name)?;
            let x = truss.nominal_pose().clone();
            let v = first_corner_velocity(&truss);
            let sigma = truss.sigma_crit(&x)?;
            let config = ControllerConfig {
                sigma_min: scale_sigma_min(config.sigma_min, sigma),
                ..config.clone()
            };
            problems.push(step(
                "scale",
                id,
                &truss,
                &config,
                &x,
                &v,
                &[],
                Some(sigma),
            )?);
        } else {
            problems.push(SuiteProblem {
                id,
                subset: "scale".into(),
                spec: ProblemSpec::Step(StepSpec {
                    truss: name.clone(),
                    triangles,
                    x: Vec::new(),
                    velocity: Vec::new(),
                    nominal_pose: true,
                    broken: Vec::new(),
                    controller: config.clone(),
                    // The pieces depend on the settings and failures only.
                    pieces: piece_names(&small, &config, &[])?,
                    sigma_crit: None,
                }),
                objective_floor: STEP_OBJECTIVE_FLOOR,
                best_known: None,
                infeasible: None,
            });
        }
        progress(Progress::Item { name });
    }
    Ok(problems)
}

fn hs(options: &LibraryOptions) -> Result<Vec<SuiteProblem>, SuiteError> {
    let mut problems = Vec::new();
    for name in &options.hs {
        let p = hs_problem(name).ok_or_else(|| SuiteError::UnknownHs { name: name.clone() })??;
        problems.push(SuiteProblem {
            id: format!("hs/{}", p.name),
            subset: "hs".into(),
            spec: ProblemSpec::Hs(HsSpec {
                name: p.name.to_string(),
                start: p.start.iter().copied().collect(),
                published_optimum: p.optimum,
            }),
            objective_floor: HS_OBJECTIVE_FLOOR,
            best_known: None,
            infeasible: None,
        });
    }
    Ok(problems)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn failure_sets_are_every_set_up_to_the_size() {
        let s = failure_sets(6, 2);
        assert_eq!(s.len(), 1 + 6 + 15);
        let mut sorted: Vec<Vec<usize>> = s.clone();
        sorted.dedup();
        assert_eq!(sorted.len(), s.len());
        assert!(s.iter().all(|f| f.windows(2).all(|w| w[0] < w[1])));
    }

    #[test]
    fn generator_triangle_counts_match_the_generators() {
        for name in ["strip-5", "lattice-4", "octahedron-chain-3"] {
            let t = truss_model::named(name).expect("builds");
            assert_eq!(generator_triangles(name), Some(t.num_triangles()), "{name}");
        }
        assert_eq!(generator_triangles("testbed-2d"), None);
    }
}
