//! The solver benchmark suite (`truss bench --suite`): the success rule refuses suboptimal
//! and lying backends, the performance profiles have their defining properties on synthetic
//! timings, problem files round-trip, two runs give the same success table, and the CLI's
//! JSON carries what docs/benchmarks.md promises. A small library keeps this to seconds; no
//! time is asserted.

use std::sync::OnceLock;

use nalgebra::{DMatrix, DVector};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use solvers::truss_opt::{NlpProblem, NlpSolver, OptError, RawSolution, SolverSettings, Status};
use truss_ctl::bench::suite::problem::TrussCache;
use truss_ctl::bench::suite::report::{evaluate, report_of};
use truss_ctl::bench::suite::stats::profile_at;
use truss_ctl::bench::suite::{
    build_subset, fill_best_known, no_progress, performance_profile, run_rollouts, wins, Cell,
    LibraryOptions, ProblemFile, Record, RolloutOptions, RunOptions, SuiteError, ACCURACIES,
    SUITE_VERSION,
};
use truss_ctl::cli::{execute, parse_from};

type TestResult = Result<(), Box<dyn std::error::Error>>;

/// A small library: the testbed at two square-path poses and two radial poses with every
/// single failure, and the HS problems without nonlinear equalities.
fn small_library() -> LibraryOptions {
    LibraryOptions {
        paper_trusses: vec!["testbed-2d".into()],
        square_poses: 2,
        radial_directions: 1,
        radial_steps: 8,
        max_failures: 1,
        hs: [
            "HS3", "HS11", "HS12", "HS14", "HS18", "HS21", "HS22", "HS28", "HS35", "HS43", "HS48",
            "HS51", "HS65", "HS76",
        ]
        .iter()
        .map(|s| s.to_string())
        .collect(),
        ..LibraryOptions::default()
    }
}

fn run_options() -> RunOptions {
    RunOptions {
        repeats: 1,
        // Generous: the success table must not depend on the machine's load.
        time_limit: std::time::Duration::from_secs(60),
        multistart: 2,
        ..RunOptions::default()
    }
}

fn backends() -> Vec<Box<dyn NlpSolver>> {
    solvers::available()
        .iter()
        .filter_map(|n| solvers::backend(n).ok())
        .collect()
}

/// The small library's files with best known objectives, built once.
fn files() -> &'static (Vec<ProblemFile>, TrussCache) {
    static FILES: OnceLock<(Vec<ProblemFile>, TrussCache)> = OnceLock::new();
    FILES.get_or_init(|| {
        let lib = small_library();
        let mut files: Vec<ProblemFile> = ["paper", "hs"]
            .iter()
            .map(|s| build_subset(s, &lib).expect("subset builds"))
            .collect();
        let mut trusses = TrussCache::default();
        let mut b = backends();
        for f in &mut files {
            trusses.load_for(&f.problems, 100).expect("trusses");
            fill_best_known(
                &mut f.problems,
                &trusses,
                &mut b,
                &run_options(),
                &no_progress,
            )
            .expect("best");
        }
        (files, trusses)
    })
}

/// Basis of the null space of `a` (n columns), by SVD.
fn null_space(a: &DMatrix<f64>, n: usize) -> Vec<DVector<f64>> {
    if a.nrows() == 0 {
        return (0..n)
            .map(|i| DVector::from_fn(n, |j, _| f64::from(u8::from(i == j))))
            .collect();
    }
    let mut padded = DMatrix::zeros(a.nrows().max(n), n);
    padded.view_mut((0, 0), (a.nrows(), n)).copy_from(a);
    let svd = padded.svd(false, true);
    let Some(vt) = svd.v_t else { return Vec::new() };
    let top = svd.singular_values.max().max(1.0);
    (0..n)
        .filter(|&i| svd.singular_values[i] <= 1e-10 * top)
        .map(|i| vt.row(i).transpose())
        .collect()
}

/// A backend that solves with `inner`, then moves to a feasible point whose objective is 1 %
/// (of max(|f|, floor)) above what `inner` found, along a null-space direction of the
/// linear equalities; it claims `Solved`.
struct Suboptimal {
    inner: Box<dyn NlpSolver>,
    floor: f64,
}

impl NlpSolver for Suboptimal {
    fn name(&self) -> &str {
        "suboptimal"
    }
    fn settings(&self) -> &SolverSettings {
        self.inner.settings()
    }
    fn solve_raw(
        &mut self,
        p: &dyn NlpProblem,
        start: &DVector<f64>,
    ) -> Result<RawSolution, OptError> {
        let mut raw = self.inner.solve_raw(p, start)?;
        let f0 = p.total_objective(&raw.z)?;
        let target = f0 + 0.01 * f0.abs().max(self.floor);
        let n = p.num_vars();
        for d in null_space(p.a_eq(), n)
            .into_iter()
            .flat_map(|d| [d.clone(), -d])
        {
            let f = |t: f64| p.total_objective(&(&raw.z + &d * t));
            let mut hi = 1e-3;
            while f(hi)? < target && hi < 1e6 {
                hi *= 2.0;
            }
            if f(hi)? < target {
                continue;
            }
            let mut lo = 0.0;
            for _ in 0..200 {
                let mid = 0.5 * (lo + hi);
                if f(mid)? < target {
                    lo = mid;
                } else {
                    hi = mid;
                }
            }
            let z = &raw.z + &d * hi;
            if p.max_violation(&z)? <= 1e-10 {
                raw.z = z;
                raw.status = Status::Solved;
                return Ok(raw);
            }
        }
        Ok(raw)
    }
}

/// A backend that solves with `inner`, then steps 0.01 across a row (a linear equality's,
/// else the first linear inequality's, else, linearised, the first nonlinear inequality's)
/// and claims `Solved`.
struct Liar {
    inner: Box<dyn NlpSolver>,
}

impl NlpSolver for Liar {
    fn name(&self) -> &str {
        "liar"
    }
    fn settings(&self) -> &SolverSettings {
        self.inner.settings()
    }
    fn solve_raw(
        &mut self,
        p: &dyn NlpProblem,
        start: &DVector<f64>,
    ) -> Result<RawSolution, OptError> {
        let mut raw = self.inner.solve_raw(p, start)?;
        if p.a_eq().nrows() > 0 {
            let a = p.a_eq().row(0).transpose();
            raw.z += &a * (0.01 / a.norm_squared());
        } else if p.a_ineq().nrows() > 0 {
            let a = p.a_ineq().row(0).transpose();
            let gap = p.b_ineq()[0] - a.dot(&raw.z);
            raw.z += &a * ((gap + 0.01) / a.norm_squared());
        } else if p.num_nonlinear() > 0 {
            let (m, n) = (p.num_nonlinear(), p.num_vars());
            let (mut g, mut j) = (DVector::zeros(m), DMatrix::zeros(m, n));
            p.nonlinear(&raw.z, &mut g, &mut j)?;
            let a = j.row(0).transpose();
            raw.z -= &a * ((g[0] + 0.01) / a.norm_squared());
        }
        raw.status = Status::Solved;
        Ok(raw)
    }
}

fn records_of(solver: Box<dyn NlpSolver>) -> Result<Vec<Record>, SuiteError> {
    let (files, trusses) = files();
    evaluate(files, trusses, &mut [solver], &run_options(), &no_progress)
}

#[test]
fn a_one_percent_suboptimal_feasible_point_fails_at_every_accuracy() -> TestResult {
    let (files, _) = files();
    let mut checked = 0;
    let mut total = 0;
    for floor in [1e-6, 1.0] {
        let records = records_of(Box::new(Suboptimal {
            inner: solvers::backend(solvers::DEFAULT_BACKEND)?,
            floor,
        }))?;
        for r in records.iter().filter(|r| r.outcome == "ran") {
            let p = files
                .iter()
                .flat_map(|f| &f.problems)
                .find(|p| p.id == r.problem)
                .ok_or("problem")?;
            if p.objective_floor != floor {
                continue;
            }
            total += 1;
            let best = p.best_known.as_ref().ok_or("best known")?.objective;
            let (f, v) = (r.objective.ok_or("f")?, r.max_violation.ok_or("v")?);
            let scale = best.abs().max(floor);
            // Measured by the suite, not taken from the wrapper: feasible, and ≥ 0.9 %
            // above the best known (the inner backend's optimum is within 1e-6 of it).
            if v <= 1e-9 && f >= best + 0.009 * scale {
                checked += 1;
                assert!(
                    r.success.iter().all(|s| !s),
                    "{}: {:?}",
                    r.problem,
                    r.success
                );
                assert!(r.claimed_unverified.iter().all(|c| *c), "{}", r.problem);
            }
        }
    }
    // Most problems admit such a point (the rest have no feasible null-space move).
    assert!(
        checked * 10 >= total * 7,
        "only {checked} of {total} perturbed"
    );
    Ok(())
}

#[test]
fn a_claimed_success_with_a_violated_constraint_fails_and_is_counted() -> TestResult {
    let records = records_of(Box::new(Liar {
        inner: solvers::backend(solvers::DEFAULT_BACKEND)?,
    }))?;
    let ran: Vec<&Record> = records.iter().filter(|r| r.outcome == "ran").collect();
    assert!(ran.len() >= 30, "{} problems ran", ran.len());
    for r in &ran {
        assert_eq!(r.claimed_status.as_deref(), Some("solved"));
        // truss-opt's own verification refuses it.
        assert_eq!(
            r.status.as_deref(),
            Some("constraint_violation"),
            "{}",
            r.problem
        );
        assert!(r.max_violation.ok_or("v")? >= 0.005, "{}", r.problem);
        assert!(r.success.iter().all(|s| !s), "{}", r.problem);
    }
    let (files, _) = files();
    let report = report_of(files, records, &["liar".to_string()], &run_options());
    let b = &report.backends[0];
    for a in &b.accuracies {
        assert_eq!(a.solved, 0);
        assert_eq!(a.claimed_unverified, b.problems);
        assert_eq!(a.profile, vec![[1.0, 0.0]]);
    }
    Ok(())
}

#[test]
fn real_backends_agree_with_the_published_hs_optima() -> TestResult {
    let (files, _) = files();
    let hs = files.iter().find(|f| f.subset == "hs").ok_or("hs")?;
    for p in &hs.problems {
        let truss_ctl::bench::suite::ProblemSpec::Hs(spec) = &p.spec else {
            continue;
        };
        let best = p
            .best_known
            .as_ref()
            .ok_or("every HS problem is solved by some backend")?;
        // The published optima carry about 10 significant digits.
        let tol = 1e-8 * spec.published_optimum.abs().max(1.0);
        assert!(
            (best.objective - spec.published_optimum).abs() <= tol,
            "{}: best {} published {}",
            p.id,
            best.objective,
            spec.published_optimum
        );
    }
    Ok(())
}

/// Random timing tables: `cells[s][p]`.
fn synthetic(rng: &mut ChaCha8Rng, backends: usize, problems: usize) -> Vec<Vec<Cell>> {
    (0..backends)
        .map(|_| {
            (0..problems)
                .map(|_| match rng.gen_range(0..10) {
                    0 => Cell::Failed,
                    1 => Cell::Unsupported,
                    _ => Cell::Solved(10f64.powf(rng.gen_range(0.0..4.0))),
                })
                .collect()
        })
        .collect()
}

#[test]
fn profiles_are_non_decreasing_and_reach_the_success_rate() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    for _ in 0..200 {
        let (s, p) = (rng.gen_range(1..5), rng.gen_range(1..40));
        let cells = synthetic(&mut rng, s, p);
        for (row, prof) in cells.iter().zip(performance_profile(&cells)) {
            assert_eq!(prof.first().map(|q| q.0), Some(1.0));
            for w in prof.windows(2) {
                assert!(w[1].0 > w[0].0, "τ increasing: {prof:?}");
                assert!(w[1].1 >= w[0].1, "ρ non-decreasing: {prof:?}");
            }
            let supported = row.iter().filter(|c| **c != Cell::Unsupported).count();
            let solved = row.iter().filter(|c| matches!(c, Cell::Solved(_))).count();
            let rate = if supported == 0 {
                0.0
            } else {
                solved as f64 / supported as f64
            };
            assert!((profile_at(&prof, f64::INFINITY) - rate).abs() <= 1e-12);
            // ρ(1) is the share of supported problems this backend was fastest on.
            let fastest = (0..p)
                .filter(|&k| match row[k] {
                    Cell::Solved(t) => cells.iter().all(|o| match o[k] {
                        Cell::Solved(u) => t <= u,
                        _ => true,
                    }),
                    _ => false,
                })
                .count();
            if supported > 0 {
                assert!(
                    (profile_at(&prof, 1.0) - fastest as f64 / supported as f64).abs() <= 1e-12
                );
            }
        }
    }
}

#[test]
fn a_backend_fastest_everywhere_has_rho_one_at_tau_one() {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    for _ in 0..50 {
        let p = rng.gen_range(1..30);
        let fast: Vec<f64> = (0..p).map(|_| rng.gen_range(1.0..100.0)).collect();
        let slow: Vec<Cell> = fast
            .iter()
            .map(|t| {
                if rng.gen_bool(0.2) {
                    Cell::Failed
                } else {
                    Cell::Solved(t * rng.gen_range(1.01..50.0))
                }
            })
            .collect();
        let cells = vec![slow, fast.iter().map(|&t| Cell::Solved(t)).collect()];
        let prof = performance_profile(&cells);
        assert_eq!(profile_at(&prof[1], 1.0), 1.0);
        assert_eq!(prof[1], vec![(1.0, 1.0)]);
        assert_eq!(profile_at(&prof[0], 1.0), 0.0);
        assert_eq!(wins(&cells), vec![0, p]);
    }
}

#[test]
fn problem_files_round_trip() -> TestResult {
    let (files, _) = files();
    let dir = std::env::temp_dir().join(format!("isotruss-suite-{}", std::process::id()));
    for f in files {
        let path = dir.join(format!("{}.json", f.subset));
        f.write(&path)?;
        let back = ProblemFile::read(&path)?;
        assert_eq!(&back, f);
    }
    // Another version, an unknown truss and an unknown HS name are typed errors.
    let text = std::fs::read_to_string(dir.join("hs.json"))?;
    let version = format!("\"suite_version\": {SUITE_VERSION}");
    let e = ProblemFile::parse(&text.replacen(&version, "\"suite_version\": 99", 1));
    assert!(matches!(e, Err(SuiteError::BadFile { .. })), "{e:?}");
    let e = ProblemFile::parse(&text.replacen("\"HS21\"", "\"HS999\"", 1));
    assert!(matches!(e, Err(SuiteError::BadProblem { .. })), "{e:?}");
    let paper = std::fs::read_to_string(dir.join("paper.json"))?;
    let e = ProblemFile::parse(&paper.replacen("\"testbed-2d\"", "\"no-such-truss\"", 1));
    assert!(matches!(e, Err(SuiteError::Model(_))), "{e:?}");
    std::fs::remove_dir_all(&dir)?;
    Ok(())
}

#[test]
fn two_runs_give_the_same_success_table() -> TestResult {
    let (files, trusses) = files();
    let table = |records: &[Record]| -> Vec<(String, String, String, Vec<bool>)> {
        records
            .iter()
            .map(|r| {
                (
                    r.problem.clone(),
                    r.solver.clone(),
                    r.outcome.clone(),
                    r.success.clone(),
                )
            })
            .collect()
    };
    let a = evaluate(
        files,
        trusses,
        &mut backends(),
        &run_options(),
        &no_progress,
    )?;
    let b = evaluate(
        files,
        trusses,
        &mut backends(),
        &run_options(),
        &no_progress,
    )?;
    assert_eq!(table(&a), table(&b));
    // And the real backends do solve this library: every counted problem is solved at the
    // low accuracy by at least one backend (its best known came from one).
    for r in a.iter().filter(|r| r.counted()) {
        assert!(
            a.iter().any(|o| o.problem == r.problem && o.success[0]),
            "{} solved by nobody",
            r.problem
        );
    }
    assert_eq!(a[0].success.len(), ACCURACIES.len());
    Ok(())
}

#[test]
fn rollouts_count_runs_and_keep_the_plant_rigid() -> TestResult {
    let options = RolloutOptions {
        trusses: vec!["testbed-2d".into()],
        square_failures: vec![Vec::new()],
        radial_directions: 1,
        radial_steps: 12,
        radial_failures: vec![(0, 2.5)],
        max_steps: 600,
    };
    let r = run_rollouts(&[solvers::DEFAULT_BACKEND.to_string()], &options)?;
    assert_eq!(r.len(), 1);
    assert_eq!((r[0].square_runs, r[0].radial_runs), (1, 1));
    // The failure-free square closes, and the barrier (kinematic prediction) keeps the
    // true σ_crit of the plant above σ_min throughout.
    assert_eq!(r[0].completed_runs, 1);
    assert!(r[0].rmse_mm.is_some_and(|e| e.is_finite() && e > 0.0));
    assert_eq!(
        r[0].square_barrier_violations + r[0].radial_barrier_violations,
        0
    );
    assert!(r[0].sigma_min_seen >= 0.05);
    Ok(())
}

#[test]
fn the_cli_json_has_every_summary_and_profile() -> TestResult {
    let args = [
        "truss",
        "bench",
        "--suite",
        "--subset",
        "hs",
        "--no-rollouts",
        "--json",
        "--suite-repeats",
        "1",
        "--multistart",
        "1",
        "--time-limit-ms",
        "60000",
    ];
    let mut out = Vec::new();
    execute(&parse_from(args)?, &mut out)?;
    let v: serde_json::Value = serde_json::from_slice(&out)?;
    let backends = v["backends"].as_array().ok_or("backends")?;
    assert_eq!(backends.len(), solvers::available().len());
    for b in backends {
        let acc = b["accuracies"].as_array().ok_or("accuracies")?;
        assert_eq!(acc.len(), 3);
        for a in acc {
            let rate = a["success_rate"].as_f64().ok_or("success_rate")?;
            assert!((0.0..=1.0).contains(&rate));
            assert!(a["claimed_unverified"].as_u64().is_some());
            assert!(a.get("shifted_geomean_us").is_some());
            let prof = a["profile"].as_array().ok_or("profile")?;
            let pts: Vec<(f64, f64)> = prof
                .iter()
                .map(|p| {
                    (
                        p[0].as_f64().unwrap_or(f64::NAN),
                        p[1].as_f64().unwrap_or(f64::NAN),
                    )
                })
                .collect();
            assert!(
                pts.windows(2).all(|w| w[1].0 > w[0].0 && w[1].1 >= w[0].1),
                "{pts:?}"
            );
            assert!((profile_at(&pts, f64::INFINITY) - rate).abs() <= 1e-12);
        }
    }
    // osqp-linearised cannot express a nonlinear objective: unsupported, not failed.
    if let Some(osqp) = backends.iter().find(|b| b["solver"] == "osqp-linearised") {
        assert!(osqp["unsupported"].as_u64().ok_or("unsupported")? >= 1);
    }
    // A bad subset is a one-line error.
    let e = execute(
        &parse_from(["truss", "bench", "--suite", "--subset", "nope"])?,
        &mut Vec::new(),
    )
    .map_err(|e| e.to_string());
    let msg = e.err().ok_or("accepted an unknown subset")?;
    assert!(msg.contains("nope") && !msg.contains('\n'), "{msg}");
    Ok(())
}

/// The testbed at the nominal pose (square-path pose 0) with every failure set of at most
/// two rollers, best known objectives and certificates filled.
fn nominal_double_failures() -> &'static (ProblemFile, TrussCache) {
    static FILE: OnceLock<(ProblemFile, TrussCache)> = OnceLock::new();
    FILE.get_or_init(|| {
        let lib = LibraryOptions {
            paper_trusses: vec!["testbed-2d".into()],
            square_poses: 1,
            radial_directions: 0,
            max_failures: 2,
            ..LibraryOptions::default()
        };
        let mut file = build_subset("paper", &lib).expect("subset builds");
        let mut trusses = TrussCache::default();
        trusses.load_for(&file.problems, 100).expect("trusses");
        fill_best_known(
            &mut file.problems,
            &trusses,
            &mut backends(),
            &run_options(),
            &no_progress,
        )
        .expect("best known");
        (file, trusses)
    })
}

/// Numerical rank of `m` (singular values above 1e-9 of the largest).
fn rank(m: &DMatrix<f64>) -> usize {
    let s = m.clone().svd(false, false).singular_values;
    let top = s.max();
    s.iter().filter(|&&v| v > 1e-9 * top).count()
}

#[test]
fn infeasible_failure_sets_carry_a_certificate_that_holds_independently() -> TestResult {
    let (file, trusses) = nominal_double_failures();
    let truss = trusses.built("testbed-2d").ok_or("testbed")?;
    let mut certified = 0;
    for p in &file.problems {
        let problem = truss_ctl::bench::suite::run::checked_step_problem(p, truss)?;
        let (a, b) = (problem.a_eq(), problem.b_eq());
        let mut ab = DMatrix::zeros(a.nrows(), a.ncols() + 1);
        ab.view_mut((0, 0), (a.nrows(), a.ncols())).copy_from(a);
        ab.set_column(a.ncols(), b);
        let inconsistent = rank(&ab) > rank(a);
        match (&p.best_known, &p.infeasible) {
            (None, Some(cert)) => {
                certified += 1;
                // The rank test (Rouché–Capelli), computed here: the equalities have no
                // solution.
                assert!(inconsistent, "{}: consistent equalities", p.id);
                assert_eq!(cert.kind, "inconsistent-equalities");
                // The certificate itself, by explicit sums: bᵀy = 1 and Aᵀy ≈ 0.
                let y = &cert.vector;
                let bty: f64 = (0..b.len()).map(|i| b[i] * y[i]).sum();
                assert!((bty - 1.0).abs() <= 1e-9, "{}: bᵀy = {bty}", p.id);
                let ynorm: f64 = y.iter().map(|v| v.abs()).sum();
                for j in 0..a.ncols() {
                    let aty: f64 = (0..a.nrows()).map(|i| a[(i, j)] * y[i]).sum();
                    assert!(aty.abs() <= 1e-12 * ynorm, "{}: (Aᵀy)_{j} = {aty}", p.id);
                }
                // The least-squares residual of the equalities is at least the margin.
                let z = a
                    .clone()
                    .svd(true, true)
                    .solve(b, 1e-12)
                    .map_err(|e| e.to_string())?;
                assert!((a * &z - b).amax() >= cert.margin, "{}", p.id);
                // Every backend reports it infeasible, which is its success there; a
                // backend claiming a solution fails at every accuracy.
                for mut s in backends() {
                    let r = truss_ctl::bench::suite::run_problem(
                        p,
                        truss_ctl::bench::suite::run::Instance::Step(&problem),
                        s.as_mut(),
                        &run_options(),
                    );
                    assert_eq!(r.claimed_status.as_deref(), Some("infeasible"), "{}", p.id);
                    assert!(r.success.iter().all(|s| *s), "{} {}", p.id, r.solver);
                }
                let r = truss_ctl::bench::suite::run_problem(
                    p,
                    truss_ctl::bench::suite::run::Instance::Step(&problem),
                    &mut Liar {
                        inner: solvers::backend(solvers::DEFAULT_BACKEND)?,
                    },
                    &run_options(),
                );
                assert!(r.success.iter().all(|s| !s), "{}", p.id);
                assert!(r.claimed_unverified.iter().all(|c| *c), "{}", p.id);
            }
            (Some(best), None) => {
                assert!(
                    !inconsistent,
                    "{}: a reference on inconsistent equalities",
                    p.id
                );
                assert!(best.max_violation <= 1e-6, "{}", p.id);
            }
            other => return Err(format!("{}: {other:?}", p.id).into()),
        }
    }
    // R1+R5 at the nominal pose: both rollers of the motion's only direction held.
    assert!(
        certified >= 1,
        "no infeasible failure set at the nominal pose"
    );
    let id = "paper/testbed-2d/square-0/R1+R5";
    assert!(
        file.problems
            .iter()
            .any(|p| p.id == id && p.infeasible.is_some()),
        "{id} not certified"
    );
    Ok(())
}

#[test]
fn a_false_certificate_is_refused_when_the_file_is_read() -> TestResult {
    let (file, trusses) = nominal_double_failures();
    let truss = trusses.built("testbed-2d").ok_or("testbed")?;
    let mut bad = file.clone();
    let mut any = false;
    // A feasible problem claimed infeasible with a made-up certificate of the right size.
    if let Some(p) = bad.problems.iter_mut().find(|p| p.best_known.is_some()) {
        let rows = truss_ctl::bench::suite::run::checked_step_problem(p, truss)?
            .a_eq()
            .nrows();
        p.best_known = None;
        p.infeasible = Some(truss_ctl::bench::suite::Infeasibility {
            kind: "inconsistent-equalities".into(),
            vector: vec![1.0; rows],
            margin: 1.0,
            pieces: vec!["motion".into()],
        });
        any = true;
    }
    assert!(any);
    let text = serde_json::to_string(&bad)?;
    let e = ProblemFile::parse(&text);
    assert!(matches!(e, Err(SuiteError::BadProblem { .. })), "{e:?}");
    // A real certificate with its multipliers scaled down below the margin is refused too.
    let mut weak = file.clone();
    for p in weak.problems.iter_mut() {
        if let Some(c) = &mut p.infeasible {
            let k = c.vector.len() / 2;
            c.vector[k] += 0.5;
        }
    }
    let e = ProblemFile::parse(&serde_json::to_string(&weak)?);
    assert!(matches!(e, Err(SuiteError::BadProblem { .. })), "{e:?}");
    // And the genuine file reads back.
    assert_eq!(&ProblemFile::parse(&serde_json::to_string(file)?)?, file);
    Ok(())
}

#[test]
fn the_time_limit_stops_a_solve_and_carries_to_the_larger_trusses_of_a_family() -> TestResult {
    let lib = LibraryOptions {
        scale_trusses: vec!["strip-3".into(), "strip-5".into(), "lattice-2".into()],
        ..LibraryOptions::default()
    };
    let mut file = build_subset("scale", &lib)?;
    let mut trusses = TrussCache::default();
    trusses.load_for(&file.problems, 100)?;
    fill_best_known(
        &mut file.problems,
        &trusses,
        &mut backends(),
        &run_options(),
        &no_progress,
    )?;
    assert!(file.problems.iter().all(|p| p.best_known.is_some()));
    // A zero limit: every solve is over it (the deadline fails the first callback).
    let zero = RunOptions {
        time_limit: std::time::Duration::ZERO,
        ..run_options()
    };
    // strip-5 again in another subset: the carry stays within a subset.
    let mut other = file.clone();
    other.subset = "other".into();
    other.problems.retain(|p| p.id == "scale/strip-5/nominal");
    for p in &mut other.problems {
        p.subset = "other".into();
        p.id = "other/strip-5".into();
    }
    let files = [file, other];
    let records = evaluate(&files, &trusses, &mut backends(), &zero, &no_progress)?;
    assert_eq!(records.len(), 4 * backends().len());
    for r in &records {
        assert!(r.over_time_limit && r.success.iter().all(|s| !s), "{r:?}");
        let not_run = r
            .reason
            .as_deref()
            .is_some_and(|s| s.starts_with("not run"));
        // strip-5 of the scale subset is the only larger truss of a family already over
        // the limit in its subset.
        assert_eq!(not_run, r.problem == "scale/strip-5/nominal", "{r:?}");
        assert!(r.counted(), "{r:?}");
    }
    // Charged the limit: the report's shifted geometric mean is the limit itself (0).
    let files = [files[0].clone()];
    let records: Vec<Record> = records
        .into_iter()
        .filter(|r| r.subset == "scale")
        .collect();
    let report = report_of(&files, records, &solvers_names(), &zero);
    for b in &report.backends {
        assert_eq!(b.over_time_limit, 3);
        for a in &b.accuracies {
            let g = a.shifted_geomean_us.ok_or("mean")?;
            assert!(g.abs() <= 1e-9, "{g}");
        }
    }
    Ok(())
}

fn solvers_names() -> Vec<String> {
    backends().iter().map(|b| b.name().to_string()).collect()
}

#[test]
fn boundary_poses_sit_at_their_margin_and_the_barrier_binds() -> TestResult {
    let lib = LibraryOptions {
        boundary_trusses: vec!["testbed-2d".into()],
        boundary_margins: vec![1.05, 1.45],
        boundary_failures: vec![Vec::new()],
        ..LibraryOptions::default()
    };
    let file = build_subset("boundary", &lib)?;
    assert_eq!(file.problems.len(), 2, "both margins found");
    let truss = truss_model::named("testbed-2d")?;
    for (p, margin) in file.problems.iter().zip([1.05, 1.45]) {
        let truss_ctl::bench::suite::ProblemSpec::Step(s) = &p.spec else {
            return Err("step".into());
        };
        let x = DVector::from_column_slice(&s.x);
        // σ_crit recomputed here, just above the margin (the search's 1e-6 relative).
        let sigma = truss.sigma_crit(&x)? / s.controller.sigma_min;
        assert!(
            sigma > margin && sigma <= margin * (1.0 + 1e-5),
            "{}: σ/σ_min = {sigma}",
            p.id
        );
        // The barrier binds: the optimum with it is dearer than the exact optimum
        // without it, and the barrier row is at zero there.
        let with = truss_ctl::bench::suite::run::checked_step_problem(p, &truss)?;
        let sol = solvers::backend(solvers::DEFAULT_BACKEND)?.solve(&with, None)?;
        assert!(sol.status.is_solved());
        let mut free_spec = s.clone();
        free_spec.controller.barrier = false;
        let free = truss_ctl::bench::suite::problem::step_problem(&truss, &free_spec)?;
        let relaxed = solvers::truss_opt::KktOracle::new().solve(&free, None)?;
        assert!(relaxed.status.is_solved());
        assert!(
            sol.objective > relaxed.objective + 1e-9 * relaxed.objective.abs().max(1e-6),
            "{}: {} vs {}",
            p.id,
            sol.objective,
            relaxed.objective
        );
        let (m, n) = (with.num_nonlinear(), with.num_vars());
        let (mut g, mut j) = (DVector::zeros(m), DMatrix::zeros(m, n));
        with.nonlinear(&sol.xdot, &mut g, &mut j)?;
        assert!(g[0].abs() <= 1e-5, "{}: barrier row {}", p.id, g[0]);
    }
    Ok(())
}

#[test]
fn one_ray_finds_the_margins_the_per_margin_search_finds() -> TestResult {
    let truss = truss_model::named("testbed-2d")?;
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let sigma_min = solvers::truss_opt::defaults::SIGMA_MIN;
    let targets = [1.45 * sigma_min, 1.25 * sigma_min, 1.05 * sigma_min];
    let mut compared = 0;
    for _ in 0..4 {
        let dir = DVector::from_fn(truss.num_rollers(), |_, _| rng.gen_range(-1.0..1.0));
        let dir = &dir / dir.norm();
        let ray = truss_ctl::bench::suite::library::ray_poses(&truss, &dir, &targets, 0.02);
        for (t, got) in targets.iter().zip(ray) {
            let old = truss.pose_at_margin(&dir, *t, 0.02);
            match (got, old) {
                (Some((x, s)), Some((_, s_old))) => {
                    compared += 1;
                    let sigma = truss.sigma_crit(&x)?;
                    assert!(sigma > *t && sigma <= t * (1.0 + 1e-5), "σ {sigma} for {t}");
                    assert!((s - s_old).abs() <= 1e-4 * s_old, "s {s} vs {s_old}");
                }
                (None, None) => {}
                (a, b) => {
                    return Err(format!(
                        "ray {:?} vs per-margin {:?}",
                        a.map(|p| p.1),
                        b.map(|p| p.1)
                    )
                    .into())
                }
            }
        }
    }
    assert!(compared >= 4, "only {compared} margins reached");
    Ok(())
}

#[test]
fn the_shipped_problem_files_read_back_with_their_certificates() -> TestResult {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../docs/benchmarks/problems");
    for subset in ["paper", "boundary", "scale", "hs"] {
        // Reading checks the version, rebuilds every problem within its recorded pieces and
        // re-verifies every infeasibility certificate from the problem's data.
        let file = ProblemFile::read(&dir.join(format!("{subset}.json")))?;
        assert_eq!(file.subset, subset);
        for p in &file.problems {
            assert!(
                !(p.best_known.is_some() && p.infeasible.is_some()),
                "{}: both a reference and a certificate",
                p.id
            );
            if let Some(b) = &p.best_known {
                assert!(b.max_violation <= 1e-6, "{}", p.id);
            }
        }
    }
    Ok(())
}
