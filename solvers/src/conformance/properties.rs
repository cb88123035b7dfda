//! The properties. Each returns an [`Outcome`]; the `check_*` functions panic instead (the
//! earlier interface, kept for callers of it).

use std::collections::HashMap;
use std::sync::{Arc, Mutex, OnceLock};

use nalgebra::DVector;
use proptest::strategy::{Strategy, ValueTree};
use proptest::test_runner::{
    Config, FileFailurePersistence, RngSeed, TestCaseError, TestRng, TestRunner,
};
use truss_opt::{
    defaults, KktOracle, NlpSolver, Prediction, Problem, RollerSpeedLimit, Solution, Status,
    StepInput,
};

use super::{
    honest, measured_solve, paper_problem, scenarios, Failure, MakeSolver, Outcome, Report,
    Scenario, Suite, KKT_TOL, TOL,
};

/// Names of the properties the suite runs, in the order of [`crate::conformance_suite!`].
pub const PROPERTIES: [&str; 11] = [
    "barrier invariance",
    "broken rollers still",
    "constraints hold",
    "agrees with the KKT oracle",
    "infeasible reported",
    "warm equals cold",
    "deterministic",
    "liveness",
    "optimality with the barrier",
    "bad data",
    "classical problems",
];

/// Share of barrier-active steps (where some other backend returns a verified solution)
/// that the backend must solve, verified.
pub const LIVENESS_SHARE: f64 = 0.95;

/// Share of barrier-active steps solved by the backend and by another one on which its
/// objective must be at most the best other objective + 1e-6·(1 + |f|). Below 1 because the
/// step is nonconvex there: backends may stop at different local optima (docs/solvers.md).
pub const OPTIMALITY_SHARE: f64 = 0.8;

/// Barrier-active scenarios used by the liveness and optimality properties, at least.
pub const ACTIVE_CASES: usize = 40;

fn fail(property: &'static str, suite: &Suite, message: impl Into<String>) -> Failure {
    Failure {
        property,
        seed: suite.seed,
        message: message.into(),
    }
}

fn config(suite: &Suite) -> Config {
    Config {
        cases: suite.cases,
        failure_persistence: suite.persistence.map(|p| {
            Box::new(FileFailurePersistence::Direct(p))
                as Box<dyn proptest::test_runner::FailurePersistence>
        }),
        rng_seed: RngSeed::Fixed(suite.seed),
        max_global_rejects: 10_000,
        max_shrink_iters: suite.max_shrink_iters,
        ..Config::default()
    }
}

/// Tally of a per-case property.
#[derive(Default)]
struct Tally {
    cases: usize,
    solved: usize,
    notes: Vec<String>,
    extra: HashMap<String, (usize, usize)>,
    worst: f64,
}

fn tc(e: impl std::fmt::Display) -> TestCaseError {
    TestCaseError::fail(e.to_string())
}

/// Run `body` on `suite.cases` scenarios with at most `max_failures` failed rollers;
/// proptest shrinks a failing case and persists it.
fn run_cases(
    property: &'static str,
    suite: &Suite,
    max_failures: usize,
    body: impl Fn(&Scenario, &mut Tally) -> Result<(), TestCaseError>,
) -> Result<Tally, Failure> {
    let tally = Mutex::new(Tally::default());
    let mut runner = TestRunner::new(config(suite));
    let result = runner.run(&scenarios(max_failures), |s| {
        if suite.skips(&s.truss_name) {
            return Err(TestCaseError::reject("truss skipped (Suite::skip_trusses)"));
        }
        let mut t = tally.lock().unwrap_or_else(|e| e.into_inner());
        t.cases += 1;
        body(&s, &mut t)
    });
    let t = tally.into_inner().unwrap_or_else(|e| e.into_inner());
    match result {
        Ok(()) => Ok(t),
        Err(e) => Err(fail(property, suite, e.to_string())),
    }
}

fn report(t: Tally) -> Report {
    Report {
        cases: t.cases,
        solved: t.solved,
        notes: t.notes,
    }
}

fn solve_checked(
    make: MakeSolver,
    p: &Problem,
    start: Option<&DVector<f64>>,
) -> Result<Solution, TestCaseError> {
    let sol = measured_solve(make, p, start).map_err(tc)?;
    honest(&sol).map_err(tc)?;
    Ok(sol)
}

fn problem(s: &Scenario, prediction: Prediction) -> Result<Problem<'_>, TestCaseError> {
    s.problem_with(prediction)
        .map_err(|e| tc(format!("assembly failed: {e}")))
}

/// The pose the robot reaches when it applies the answer: lengths L(x_k) + Δt Bᵀ ḋ realised
/// from x_k (ḋ from the inverse kinematics at x_k): exactly, or on an over-braced truss in the
/// least-squares sense, as the kinematic prediction defines it (docs/conventions.md §6).
pub fn realised_next_pose(s: &Scenario, sol: &Solution) -> Result<DVector<f64>, String> {
    let ddot = s
        .truss
        .inverse_kinematics(&s.x, &sol.xdot)
        .map_err(|e| e.to_string())?;
    let lengths = s.truss.edge_lengths(&s.x).map_err(|e| e.to_string())?
        + s.truss.roller_matrix() * ddot * defaults::DT;
    s.truss
        .realise_least_squares(&lengths, &s.x)
        .map_err(|e| e.to_string())
}

fn h(s: &Scenario, x: &DVector<f64>) -> Result<f64, String> {
    Ok(s.truss.sigma_crit(x).map_err(|e| e.to_string())? - defaults::SIGMA_MIN)
}

/// **Barrier invariance on the true next pose.** With the kinematic prediction, every solved
/// answer keeps h(x⁺) ≥ (1 − α) h(x_k) − tol at the pose x⁺ realised exactly from the
/// commanded roller velocities (asserted). With the paper's Euler prediction the bound is
/// asserted at x_k + Δt ẋ*, as that problem states it, and the shortfall on the realised pose
/// is reported, not asserted (the Euler model does not describe the plant).
pub fn barrier_invariance(make: MakeSolver, suite: &Suite) -> Outcome {
    const P: &str = "barrier invariance";
    let bound = |h0: f64| (1.0 - defaults::ALPHA) * h0 - TOL;
    let t = run_cases(P, suite, 2, |s, t| {
        let h0 = h(s, &s.x).map_err(tc)?;
        let p = problem(s, Prediction::Kinematic)?;
        let sol = solve_checked(make, &p, None)?;
        if sol.status.is_solved() {
            t.solved += 1;
            let xp = realised_next_pose(s, &sol).map_err(tc)?;
            let h1 = h(s, &xp).map_err(tc)?;
            if h1 < bound(h0) {
                return Err(tc(format!(
                    "{} (kinematic): h(x⁺) = {h1:.6e} < (1−α)h(x_k) − tol = {:.6e} on the realised pose; {s:?}",
                    s.truss_name,
                    bound(h0)
                )));
            }
        }
        let p = problem(s, Prediction::Euler)?;
        let sol = solve_checked(make, &p, None)?;
        if sol.status.is_solved() {
            let h1 = h(s, &(&s.x + &sol.xdot * defaults::DT)).map_err(tc)?;
            if h1 < bound(h0) {
                return Err(tc(format!(
                    "{} (euler): h(x_k + Δt ẋ) = {h1:.6e} < {:.6e}; {s:?}",
                    s.truss_name,
                    bound(h0)
                )));
            }
            let real = realised_next_pose(s, &sol).and_then(|xp| h(s, &xp));
            t.extra.entry("euler".into()).or_default().0 += 1;
            match real {
                Ok(h1) => {
                    let shortfall = (bound(h0) + TOL - h1).max(0.0);
                    if shortfall > TOL {
                        t.extra.entry("euler".into()).or_default().1 += 1;
                        t.worst = t.worst.max(shortfall);
                    }
                }
                Err(_) => t.extra.entry("euler unrealisable".into()).or_default().0 += 1,
            }
        }
        Ok(())
    })?;
    let (euler, broken) = t.extra.get("euler").copied().unwrap_or_default();
    let unrealisable = t.extra.get("euler unrealisable").map_or(0, |e| e.0);
    let worst = t.worst;
    let mut r = report(t);
    r.notes.push(format!(
        "barrier invariance: {} of {} cases solved under the kinematic prediction; under the Euler prediction {broken} of {euler} solved answers break the bound on the realised pose (worst shortfall {worst:.2e}; {unrealisable} not realisable), reported only",
        r.solved, r.cases
    ));
    Ok(r)
}

/// **Broken rollers stay still.** |ḋ_i| ≤ tol for every failed roller on every solved
/// answer (ḋ from the inverse kinematics at x_k, not from the backend). Not vacuous: fails
/// when no case with a failed roller is solved.
pub fn broken_rollers_still(make: MakeSolver, suite: &Suite) -> Outcome {
    const P: &str = "broken rollers still";
    let t = run_cases(P, suite, 3, |s, t| {
        let p = problem(s, Prediction::Kinematic)?;
        let sol = solve_checked(make, &p, None)?;
        if !sol.status.is_solved() {
            return Ok(());
        }
        t.solved += 1;
        let ddot = s.truss.inverse_kinematics(&s.x, &sol.xdot).map_err(tc)?;
        for &i in &s.failed {
            if ddot[i].abs() > TOL {
                return Err(tc(format!(
                    "{}: broken R{} moves at {:.3e} m/s; {s:?}",
                    s.truss_name,
                    i + 1,
                    ddot[i]
                )));
            }
        }
        if !s.failed.is_empty() {
            t.extra.entry("with failures".into()).or_default().0 += 1;
        }
        Ok(())
    })?;
    let with = t.extra.get("with failures").map_or(0, |e| e.0);
    if with == 0 {
        return Err(fail(
            P,
            suite,
            "no case with a failed roller was solved: the property would hold vacuously",
        ));
    }
    let mut r = report(t);
    r.notes.push(format!(
        "broken rollers still: {with} solved cases with failed rollers of {} cases",
        r.cases
    ));
    Ok(r)
}

/// **Constraints hold.** Every equality and inequality of a solved answer, recomputed from the
/// truss model: target velocity, fixed coordinates, perimeter rates, roller speed limit.
pub fn constraints_hold(make: MakeSolver, suite: &Suite) -> Outcome {
    const P: &str = "constraints hold";
    let t = run_cases(P, suite, 2, |s, t| {
        let mut p = paper_problem(&s.truss, s.failed.clone(), Prediction::Kinematic)
            .with(RollerSpeedLimit::default());
        p.set_state(&s.input()).map_err(tc)?;
        let sol = solve_checked(make, &p, None)?;
        if !sol.status.is_solved() {
            return Ok(());
        }
        t.solved += 1;
        let tr = &s.truss;
        let target = &sol.xdot.as_slice()[tr.dim() * tr.target()..tr.dim() * (tr.target() + 1)];
        for k in 0..tr.dim() {
            if (target[k] - s.velocity[k]).abs() > TOL {
                return Err(tc(format!("{}: motion axis {k} off; {s:?}", s.truss_name)));
            }
        }
        for f in tr.fixed() {
            if sol.xdot[tr.coord(f.vertex, f.axis)].abs() > TOL {
                return Err(tc(format!(
                    "{}: a fixed coordinate moves; {s:?}",
                    s.truss_name
                )));
            }
        }
        let rates = tr.loop_matrix(&s.x).map_err(tc)? * &sol.xdot;
        if !(rates.amax() <= TOL) {
            return Err(tc(format!(
                "{}: perimeter rate {:.3e}; {s:?}",
                s.truss_name,
                rates.amax()
            )));
        }
        let ddot = tr.inverse_kinematics(&s.x, &sol.xdot).map_err(tc)?;
        if !(ddot.amax() <= tr.limits().roller_speed_max + TOL) {
            return Err(tc(format!(
                "{}: roller speed {:.3e}; {s:?}",
                s.truss_name,
                ddot.amax()
            )));
        }
        Ok(())
    })?;
    Ok(report(t))
}

/// **Convex steps are solved exactly.** Equality-only steps (the barrier removed) agree with
/// the exact KKT oracle: solved whenever the oracle solves, z within 1e-6 and objective within
/// 1e-6·(1 + |f*|); never solved when the oracle proves them infeasible.
pub fn agrees_with_oracle(make: MakeSolver, suite: &Suite) -> Outcome {
    const P: &str = "agrees with the KKT oracle";
    let t = run_cases(P, suite, 2, |s, t| {
        let mut p = paper_problem(&s.truss, s.failed.clone(), Prediction::Kinematic);
        p.remove("barrier");
        p.set_state(&s.input()).map_err(tc)?;
        let exact = KktOracle::new().solve(&p, None).map_err(tc)?;
        let sol = solve_checked(make, &p, None)?;
        if exact.status == Status::Infeasible {
            if sol.status.is_solved() {
                return Err(tc(format!(
                    "{}: oracle says infeasible, backend solved; {s:?}",
                    s.truss_name
                )));
            }
            return Ok(());
        }
        if !sol.status.is_solved() {
            return Err(tc(format!(
                "{}: convex feasible step not solved: {}; {s:?}",
                s.truss_name, sol.status
            )));
        }
        t.solved += 1;
        let dz = (&sol.z - &exact.z).amax();
        let df = (sol.objective - exact.objective).abs();
        if !(dz <= 1e-6 && df <= 1e-6 * (1.0 + exact.objective.abs())) {
            return Err(tc(format!(
                "{}: |z − z*| = {dz:.3e}, |f − f*| = {df:.3e}; {s:?}",
                s.truss_name
            )));
        }
        Ok(())
    })?;
    Ok(report(t))
}

/// **Infeasible steps are reported.** Two constructions per case, each `Infeasible`: every
/// roller but one broken while the target must move in all D axes, and a roller speed limit
/// of 1e-6 m/s (far below what the target speed ≥ 5 mm/s needs: at σ_crit ≥ σ_min the
/// vertex speeds are at most a few mm/s per m/s of roller speed... ×1e-6).
pub fn infeasible_reported(make: MakeSolver, suite: &Suite) -> Outcome {
    const P: &str = "infeasible reported";
    let t = run_cases(P, suite, 0, |s, t| {
        let m = s.truss.num_rollers();
        let mut all_broken = paper_problem(&s.truss, (0..m - 1).collect(), Prediction::Kinematic);
        all_broken.set_state(&s.input()).map_err(tc)?;
        let limit = RollerSpeedLimit::with_max(1e-6).map_err(tc)?;
        let mut slow = paper_problem(&s.truss, vec![], Prediction::Kinematic).with(limit);
        slow.set_state(&s.input()).map_err(tc)?;
        for (what, p) in [
            ("all rollers but one broken", &all_broken),
            ("ḋ_max = 1e-6 m/s", &slow),
        ] {
            let sol = solve_checked(make, p, None)?;
            if sol.status != Status::Infeasible {
                return Err(tc(format!(
                    "{} ({what}): status {}, expected infeasible; {s:?}",
                    s.truss_name, sol.status
                )));
            }
        }
        t.solved += 1;
        Ok(())
    })?;
    Ok(report(t))
}

/// **Warm equals cold.** The next step (the pose realised from the first answer) solved cold
/// and warm-started from the first answer: both answers honest, the same solved-ness, and
/// objectives within 1e-6·(1 + |f|) when both solve.
pub fn warm_equals_cold(make: MakeSolver, suite: &Suite) -> Outcome {
    const P: &str = "warm equals cold";
    let t = run_cases(P, suite, 1, |s, t| {
        let p = problem(s, Prediction::Kinematic)?;
        let first = solve_checked(make, &p, None)?;
        if !first.status.is_solved() {
            return Ok(());
        }
        let Ok(x1) = realised_next_pose(s, &first) else {
            return Ok(());
        };
        let mut next = paper_problem(&s.truss, s.failed.clone(), Prediction::Kinematic);
        if next
            .set_state(&StepInput::new(x1, s.velocity.clone()))
            .is_err()
        {
            return Ok(());
        }
        let cold = solve_checked(make, &next, None)?;
        let warm = solve_checked(make, &next, Some(&first.z))?;
        if cold.status.is_solved() != warm.status.is_solved() {
            return Err(tc(format!(
                "{}: cold {} but warm {}; {s:?}",
                s.truss_name, cold.status, warm.status
            )));
        }
        if cold.status.is_solved() {
            t.solved += 1;
            let df = (cold.objective - warm.objective).abs();
            if df > 1e-6 * (1.0 + cold.objective.abs()) {
                return Err(tc(format!(
                    "{}: cold {:.9e} warm {:.9e}; {s:?}",
                    s.truss_name, cold.objective, warm.objective
                )));
            }
        }
        Ok(())
    })?;
    Ok(report(t))
}

/// **Deterministic.** Two fresh backends solving the same step from the same start return
/// bit-identical iterates and the same status.
pub fn deterministic(make: MakeSolver, suite: &Suite) -> Outcome {
    const P: &str = "deterministic";
    let t = run_cases(P, suite, 2, |s, t| {
        let p = problem(s, Prediction::Kinematic)?;
        let a = solve_checked(make, &p, None)?;
        let b = solve_checked(make, &p, None)?;
        let same = a.status == b.status
            && a.z.len() == b.z.len()
            && a.z
                .iter()
                .zip(b.z.iter())
                .all(|(u, v)| u.to_bits() == v.to_bits());
        if !same {
            let dz = (&a.z - &b.z).amax();
            return Err(tc(format!(
                "{}: two identical solves differ ({} vs {}, |Δz| = {dz:.3e}); {s:?}",
                s.truss_name, a.status, b.status
            )));
        }
        if a.status.is_solved() {
            t.solved += 1;
        }
        Ok(())
    })?;
    Ok(report(t))
}

/// One reference answer on a barrier-active scenario.
#[derive(Debug, Clone)]
struct Reference {
    backend: String,
    solved: bool,
    objective: f64,
}

/// A barrier-active scenario and every registered backend's verified answer on it.
#[derive(Debug, Clone)]
struct ActiveCase {
    scenario: Scenario,
    references: Vec<Reference>,
}

type Cache = Mutex<HashMap<(u64, u32), Arc<ActiveSet>>>;

/// The barrier-active cases and the draws behind them.
struct ActiveSet {
    cases: Vec<ActiveCase>,
    /// Scenarios drawn, lattices included.
    drawn: usize,
    /// Barrier-active scenarios among them, lattices included.
    active_drawn: usize,
}

/// The barrier-active scenarios of the suite's seed (at least [`ACTIVE_CASES`], lattices
/// excepted) with the answers of every backend compiled into this crate, computed once per
/// process; and how many scenarios (lattices excepted) were drawn to find them.
fn active_cases(suite: &Suite) -> Arc<ActiveSet> {
    static CACHE: OnceLock<Cache> = OnceLock::new();
    let cache = CACHE.get_or_init(|| Mutex::new(HashMap::new()));
    let want = ACTIVE_CASES.max(suite.cases as usize);
    let key = (suite.seed, want as u32);
    // The lock is held while the cases are computed: the properties that need them run on
    // parallel test threads, and the second waits for the first's cases instead of
    // computing them again.
    let mut cache = cache.lock().unwrap_or_else(|e| e.into_inner());
    if let Some(v) = cache.get(&key) {
        return v.clone();
    }
    let mut runner = TestRunner::new_with_rng(
        config(suite),
        TestRng::from_seed(
            proptest::test_runner::RngAlgorithm::ChaCha,
            &seed_bytes(suite.seed),
        ),
    );
    let strategy = scenarios(2);
    let mut cases = Vec::new();
    let (mut drawn, mut active_drawn) = (0, 0);
    while cases.len() < want && drawn < 50 * want {
        let Ok(tree) = strategy.new_tree(&mut runner) else {
            break;
        };
        let s = tree.current();
        drawn += 1;
        if s.barrier_active {
            active_drawn += 1;
        }
        // Lattices are left out of this set (not of the counts). When the kinematic
        // prediction realised lengths exactly, every barrier-active lattice-3 step drawn was
        // infeasible for every backend (15 of 15 measured: its lengths were not realisable
        // near the candidates), which tested no liveness and cost 15–70 s per reference
        // solve. With the least-squares prediction of over-braced trusses
        // (docs/conventions.md §6) these steps take milliseconds and are solvable, but the
        // set was not re-measured with them in it, so they stay out. They are in every other
        // property.
        if s.truss_name.starts_with("lattice") {
            continue;
        }
        if !s.barrier_active {
            continue;
        }
        let Ok(p) = s.problem() else { continue };
        // The references: the backends a workspace sweep falls back on (argmin, which runs to
        // its iteration cap on steps it cannot solve, is not among them: docs/solvers.md).
        let references = crate::fallback_order("")
            .into_iter()
            .filter_map(|name| {
                let make = move || crate::backend(name).ok();
                let mut b = make()?;
                let sol = super::measured_solve_with(b.as_mut(), &p, None).ok()?;
                Some(Reference {
                    backend: name.to_string(),
                    solved: sol.status.is_solved(),
                    objective: sol.objective,
                })
            })
            .collect();
        cases.push(ActiveCase {
            scenario: s.clone(),
            references,
        });
    }
    let v = Arc::new(ActiveSet {
        cases,
        drawn,
        active_drawn,
    });
    cache.insert(key, v.clone());
    v
}

fn seed_bytes(seed: u64) -> [u8; 32] {
    let mut b = [0u8; 32];
    for (i, chunk) in b.chunks_mut(8).enumerate() {
        chunk.copy_from_slice(&(seed.wrapping_add(i as u64 * 0x9E37_79B9_7F4A_7C15)).to_le_bytes());
    }
    b
}

/// The share of barrier-active scenarios among all drawn (the generator's oversampling,
/// ≥ 1/3 asserted), and that enough of them (`used`, lattices excepted) were found.
fn check_oversampling(
    property: &'static str,
    suite: &Suite,
    used: usize,
    active: usize,
    drawn: usize,
) -> Result<String, Failure> {
    let share = active as f64 / drawn.max(1) as f64;
    if used < ACTIVE_CASES.min(suite.cases as usize).max(1) || 3 * active < drawn {
        return Err(fail(
            property,
            suite,
            format!(
                "{active} barrier-active scenarios in {drawn} drawn ({share:.2}, need ≥ 1/3), \
                 {used} of them not on a lattice"
            ),
        ));
    }
    Ok(format!(
        "{active} barrier-active scenarios in {drawn} drawn ({:.0} %)",
        100.0 * share
    ))
}

/// **Liveness.** On barrier-active steps where another backend returns a verified solution,
/// the backend may not report `Infeasible`, and it must return a verified solution on at
/// least [`LIVENESS_SHARE`] of them; the misses are listed in the failure.
pub fn liveness(make: MakeSolver, suite: &Suite) -> Outcome {
    const P: &str = "liveness";
    let cached = active_cases(suite);
    let cases = &cached.cases;
    let mut notes = vec![check_oversampling(
        P,
        suite,
        cases.len(),
        cached.active_drawn,
        cached.drawn,
    )?];
    let (mut eligible, mut solved) = (0usize, 0usize);
    let mut misses = Vec::new();
    let mut infeasible = Vec::new();
    for c in cases
        .iter()
        .filter(|c| !suite.skips(&c.scenario.truss_name))
    {
        let s = &c.scenario;
        let p = s.problem().map_err(|e| fail(P, suite, e.to_string()))?;
        let sol = measured_solve(make, &p, None).map_err(|e| fail(P, suite, e))?;
        honest(&sol).map_err(|e| fail(P, suite, format!("{e}; {s:?}")))?;
        let name = sol.backend.clone();
        let Some(r) = c.references.iter().find(|r| r.backend != name && r.solved) else {
            continue;
        };
        eligible += 1;
        if sol.status.is_solved() {
            solved += 1;
        } else {
            let line = format!(
                "{} ({} solved it): {}; {s:?}",
                s.truss_name, r.backend, sol.status
            );
            if sol.status == Status::Infeasible {
                infeasible.push(line.clone());
            }
            misses.push(line);
        }
    }
    if !infeasible.is_empty() {
        return Err(fail(
            P,
            suite,
            format!(
                "Infeasible reported on {} barrier-active steps another backend solved:\n  {}",
                infeasible.len(),
                infeasible.join("\n  ")
            ),
        ));
    }
    if eligible == 0 {
        return Err(fail(
            P,
            suite,
            "no barrier-active step was solved by a reference backend",
        ));
    }
    let share = solved as f64 / eligible as f64;
    if share < LIVENESS_SHARE {
        return Err(fail(
            P,
            suite,
            format!(
                "solved {solved} of {eligible} barrier-active steps ({:.1} % < {:.0} %); misses:\n  {}",
                100.0 * share,
                100.0 * LIVENESS_SHARE,
                misses.join("\n  ")
            ),
        ));
    }
    notes.push(format!(
        "liveness: solved {solved} of {eligible} barrier-active steps a reference solved; misses: {}",
        if misses.is_empty() { "none".to_string() } else { misses.join(" | ") }
    ));
    Ok(Report {
        cases: cases.len(),
        solved,
        notes,
    })
}

/// **Optimality with the barrier.** On barrier-active steps every solved answer is a verified
/// first-order point (KKT residual ≤ [`KKT_TOL`] with non-negative barrier multipliers,
/// measured by least squares; re-checked here), and where another backend solved too, the
/// objective is at most the best other objective + 1e-6·(1 + |f|) on at least
/// [`OPTIMALITY_SHARE`] of them (misses listed).
pub fn optimality_with_barrier(make: MakeSolver, suite: &Suite) -> Outcome {
    const P: &str = "optimality with the barrier";
    let cached = active_cases(suite);
    let cases = &cached.cases;
    let (mut compared, mut agree, mut solved) = (0usize, 0usize, 0usize);
    let mut misses = Vec::new();
    for c in cases
        .iter()
        .filter(|c| !suite.skips(&c.scenario.truss_name))
    {
        let s = &c.scenario;
        let p = s.problem().map_err(|e| fail(P, suite, e.to_string()))?;
        let sol = measured_solve(make, &p, None).map_err(|e| fail(P, suite, e))?;
        honest(&sol).map_err(|e| fail(P, suite, format!("{e}; {s:?}")))?;
        if !sol.status.is_solved() {
            continue;
        }
        solved += 1;
        let negative = sol.kkt_multipliers.nonlinear.iter().any(|&m| m < 0.0);
        if !(sol.kkt_residual <= KKT_TOL) || negative {
            return Err(fail(
                P,
                suite,
                format!(
                    "{}: KKT residual {:.3e}; {s:?}",
                    s.truss_name, sol.kkt_residual
                ),
            ));
        }
        let best = c
            .references
            .iter()
            .filter(|r| r.backend != sol.backend && r.solved)
            .map(|r| (r.objective, r.backend.as_str()))
            .min_by(|a, b| a.0.total_cmp(&b.0));
        if let Some((f, who)) = best {
            compared += 1;
            if sol.objective <= f + 1e-6 * (1.0 + f.abs()) {
                agree += 1;
            } else {
                misses.push(format!(
                    "{}: f = {:.6e}, {who} f = {f:.6e} ({:+.1} %)",
                    s.truss_name,
                    sol.objective,
                    100.0 * (sol.objective - f) / f.abs().max(1e-12)
                ));
            }
        }
    }
    if compared == 0 {
        return Err(fail(
            P,
            suite,
            "no barrier-active step was solved by this and another backend",
        ));
    }
    let share = agree as f64 / compared as f64;
    if share < OPTIMALITY_SHARE {
        return Err(fail(
            P,
            suite,
            format!(
                "objective at most the best other on {agree} of {compared} steps ({:.1} % < {:.0} %); misses:\n  {}",
                100.0 * share,
                100.0 * OPTIMALITY_SHARE,
                misses.join("\n  ")
            ),
        ));
    }
    Ok(Report {
        cases: cases.len(),
        solved,
        notes: vec![format!(
            "optimality with the barrier: KKT-verified on {solved} solved steps; objective at most the best other on {agree} of {compared}; misses: {}",
            if misses.is_empty() { "none".to_string() } else { misses.join(" | ") }
        )],
    })
}

fn or_panic(o: Outcome) {
    if let Err(f) = o {
        panic!("{f}");
    }
}

/// [`barrier_invariance`] with the default [`Suite`], panicking on failure.
pub fn check_barrier_invariance(make: MakeSolver) {
    or_panic(barrier_invariance(make, &Suite::default()));
}
/// [`broken_rollers_still`] with the default [`Suite`], panicking on failure.
pub fn check_broken_rollers_still(make: MakeSolver) {
    or_panic(broken_rollers_still(make, &Suite::default()));
}
/// [`constraints_hold`] with the default [`Suite`], panicking on failure.
pub fn check_constraints_hold(make: MakeSolver) {
    or_panic(constraints_hold(make, &Suite::default()));
}
/// [`agrees_with_oracle`] with the default [`Suite`], panicking on failure.
pub fn check_agrees_with_oracle(make: MakeSolver) {
    or_panic(agrees_with_oracle(make, &Suite::default()));
}
/// [`infeasible_reported`] with the default [`Suite`], panicking on failure.
pub fn check_infeasible_reported(make: MakeSolver) {
    or_panic(infeasible_reported(make, &Suite::default()));
}
/// [`warm_equals_cold`] with the default [`Suite`], panicking on failure.
pub fn check_warm_equals_cold(make: MakeSolver) {
    or_panic(warm_equals_cold(make, &Suite::default()));
}

/// Run every property of [`PROPERTIES`]; the failures, in order.
pub fn run_all(make: MakeSolver, suite: &Suite) -> Vec<Failure> {
    let all: [fn(MakeSolver, &Suite) -> Outcome; 11] = [
        barrier_invariance,
        broken_rollers_still,
        constraints_hold,
        agrees_with_oracle,
        infeasible_reported,
        warm_equals_cold,
        deterministic,
        liveness,
        optimality_with_barrier,
        super::check_bad_data,
        super::classical_optima,
    ];
    all.iter().filter_map(|p| p(make, suite).err()).collect()
}

/// Two backends on the same scenarios: where both solve, objectives agree within
/// `rel`·(1 + |f|) whenever the barrier is inactive at both solutions (slack > 1e-6); with
/// the barrier active (nonconvex, local optima may differ) both answers must be verified
/// and the number of disagreements is returned. Panics on failure.
pub fn check_backends_agree(a: MakeSolver, b: MakeSolver, rel: f64) -> usize {
    check_backends_agree_with(a, b, rel, &Suite::default())
}

/// [`check_backends_agree`] on the scenarios of `suite` (e.g. fewer cases, or trusses
/// skipped for a slow backend).
pub fn check_backends_agree_with(a: MakeSolver, b: MakeSolver, rel: f64, suite: &Suite) -> usize {
    const P: &str = "backends agree";
    let t = run_cases(P, suite, 2, |s, t| {
        let p = problem(s, Prediction::Kinematic)?;
        let sa = solve_checked(a, &p, None)?;
        let sb = solve_checked(b, &p, None)?;
        if !(sa.status.is_solved() && sb.status.is_solved()) {
            return Ok(());
        }
        let ctx = p.context().map_err(tc)?;
        let barrier = truss_opt::Barrier::default();
        let bound = barrier.bound(ctx).map_err(tc)? - defaults::SIGMA_MIN;
        let slack = |sol: &Solution| {
            barrier
                .h_next(ctx, &sol.xdot)
                .map(|h| h - bound)
                .unwrap_or(0.0)
        };
        let df = (sa.objective - sb.objective).abs();
        let agree = df <= rel * (1.0 + sa.objective.abs().max(sb.objective.abs()));
        if slack(&sa) > 1e-6 && slack(&sb) > 1e-6 {
            if !agree {
                return Err(tc(format!(
                    "{} (barrier inactive): {} = {:.9e}, {} = {:.9e}; {s:?}",
                    s.truss_name, sa.backend, sa.objective, sb.backend, sb.objective
                )));
            }
        } else if !agree {
            t.solved += 1;
        }
        Ok(())
    });
    match t {
        Ok(t) => t.solved,
        Err(f) => panic!("{f}"),
    }
}
