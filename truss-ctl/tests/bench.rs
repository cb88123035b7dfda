//! The measurement library behind `truss bench` and the criterion benches: statistics on
//! known inputs, the near-boundary case really has the barrier active, and the reports carry
//! every backend and every key. No wall-clock time is asserted (shared, noisy machine).

use std::time::Duration;

use truss_ctl::bench::{
    fill_ratios, near_boundary_case, nominal_case, percentile_sorted, run_bench, run_scaling,
    time_case, time_case_within, time_square_path_within, write_scaling_figures, BackendBench,
    BenchOptions, Family, IterationSummary, PathTiming, PoseKind, ScalingOptions, TimeSummary,
    ACTIVE_SLACK, MIN_TIMED_SOLVES, MIN_TIMED_STEPS,
};
use truss_ctl::cli::{execute, parse_from};
use truss_ctl::control::controller::ControllerConfig;

type TestResult = Result<(), Box<dyn std::error::Error>>;

#[test]
fn summary_of_one_to_hundred() -> TestResult {
    let samples: Vec<f64> = (1..=100).rev().map(f64::from).collect();
    let s = TimeSummary::of(&samples).ok_or("no summary")?;
    assert_eq!(s.count, 100);
    assert_eq!(s.median_us, 50.5);
    assert_eq!(s.mean_us, 50.5);
    assert_eq!(s.p99_us, 99.0);
    assert_eq!(s.max_us, 100.0);
    assert_eq!(s.min_us, 1.0);
    Ok(())
}

#[test]
fn summary_of_an_odd_count_with_an_outlier() -> TestResult {
    let s = TimeSummary::of(&[30.0, 10.0, 20.0, 1000.0, 40.0]).ok_or("no summary")?;
    assert_eq!(s.median_us, 30.0);
    assert_eq!(s.mean_us, 220.0);
    // Fewer than 100 samples: the nearest-rank p99 is the maximum.
    assert_eq!(s.p99_us, 1000.0);
    Ok(())
}

#[test]
fn non_finite_samples_are_left_out_and_empty_is_none() -> TestResult {
    let s = TimeSummary::of(&[f64::NAN, 2.0, f64::INFINITY, 4.0]).ok_or("no summary")?;
    assert_eq!((s.count, s.median_us, s.max_us), (2, 3.0, 4.0));
    assert_eq!(TimeSummary::of(&[]), None);
    assert_eq!(TimeSummary::of(&[f64::NAN]), None);
    Ok(())
}

#[test]
fn p99_of_a_thousand_samples_is_the_990th() {
    let sorted: Vec<f64> = (1..=1000).map(f64::from).collect();
    assert_eq!(percentile_sorted(&sorted, 99.0), 990.0);
    assert_eq!(percentile_sorted(&sorted, 100.0), 1000.0);
}

#[test]
fn iteration_summary() -> TestResult {
    let s = IterationSummary::of(&[3, 1, 2, 9]).ok_or("no summary")?;
    assert_eq!((s.median, s.max), (2.5, 9));
    assert_eq!(IterationSummary::of(&[]), None);
    Ok(())
}

fn fake_backend(name: &str, median: Option<f64>) -> BackendBench {
    let solve = median.and_then(|m| TimeSummary::of(&[m, m, m]));
    BackendBench {
        solver: name.into(),
        sparse_factorisation: false,
        square_path: PathTiming {
            runs: 1,
            steps: 3,
            steps_cap: None,
            completed_runs: 1,
            budget_reached: false,
            solved: 3,
            halted: 0,
            barrier_active_steps: 0,
            solve,
            step: solve,
            iterations: IterationSummary::of(&[1, 1, 1]),
        },
        fixed: Vec::new(),
        ratio_to_fastest: None,
        paper_speedup: None,
    }
}

#[test]
fn ratios_are_to_the_fastest_backend() {
    let mut b = vec![
        fake_backend("a", Some(30.0)),
        fake_backend("b", Some(10.0)),
        fake_backend("c", None),
    ];
    assert_eq!(fill_ratios(&mut b).as_deref(), Some("b"));
    assert_eq!(b[0].ratio_to_fastest, Some(3.0));
    assert_eq!(b[1].ratio_to_fastest, Some(1.0));
    assert_eq!(b[2].ratio_to_fastest, None);
}

#[test]
fn near_boundary_case_has_the_barrier_active_and_nominal_does_not() -> TestResult {
    let truss = truss_model::named("testbed-2d")?;
    let config = ControllerConfig::default();
    for failures in [vec![], vec![0]] {
        let mut reference = truss_ctl::bench::reference_backend()?;
        let near = near_boundary_case(&truss, &failures, &config, reference.as_mut())?;
        assert_eq!(near.pose, PoseKind::NearBoundary);
        assert!(
            near.sigma_crit < 1.25 * config.sigma_min,
            "{}",
            near.sigma_crit
        );
        let t = time_case(&truss, &near, &config, reference.as_mut(), 0, 2)?;
        let slack = t.barrier_slack.ok_or("no slack")?;
        assert!(
            slack.abs() <= ACTIVE_SLACK && t.barrier_active,
            "slack {slack:e}"
        );
        let nominal = nominal_case(&truss, &failures)?;
        let t = time_case(&truss, &nominal, &config, reference.as_mut(), 0, 2)?;
        assert!(!t.barrier_active, "{:?}", t.barrier_slack);
        assert_eq!(t.count, 2);
        assert_eq!(t.solve.map(|s| s.count), Some(2));
    }
    Ok(())
}

/// A budget that every measurement exceeds at once (1 ns) stops it after the minimum number of
/// timed samples and says so; without a budget, and with one that is never reached, the
/// requested counts are taken.
#[test]
fn time_budget_bounds_the_samples_and_is_reported() -> TestResult {
    let truss = truss_model::named("testbed-2d")?;
    let config = ControllerConfig::default();
    let mut solver = solvers::backend("sqp-clarabel")?;
    let nominal = nominal_case(&truss, &[])?;
    let tiny = Some(Duration::from_nanos(1));
    let cut = time_case_within(&truss, &nominal, &config, solver.as_mut(), 5, 40, tiny)?;
    assert_eq!(cut.count, MIN_TIMED_SOLVES);
    assert_eq!(cut.solve.map(|s| s.count), Some(MIN_TIMED_SOLVES));
    assert!(cut.budget_reached);
    assert_eq!(cut.solved, MIN_TIMED_SOLVES);
    let long = Some(Duration::from_secs(3600));
    for budget in [None, long] {
        let full = time_case_within(&truss, &nominal, &config, solver.as_mut(), 0, 7, budget)?;
        assert_eq!((full.count, full.budget_reached), (7, false));
    }
    let track = truss_ctl::bench::default_track(&truss);
    let path = time_square_path_within(&truss, &track, "sqp-clarabel", 3, Some(10), tiny)?;
    assert_eq!((path.runs, path.steps), (1, MIN_TIMED_STEPS));
    assert!(path.budget_reached);
    let path = time_square_path_within(&truss, &track, "sqp-clarabel", 2, Some(4), long)?;
    assert_eq!((path.runs, path.steps, path.budget_reached), (2, 8, false));
    // The report and the CLI carry the budget.
    let mut options = small_options(&truss);
    options.solvers = vec!["sqp-clarabel".into()];
    options.repeats = 10;
    options.time_budget = tiny;
    let report = run_bench(&truss, &options)?;
    assert_eq!(report.time_budget_s, Some(1e-9));
    let b = &report.backends[0];
    assert!(b
        .fixed
        .iter()
        .all(|c| c.budget_reached && c.count == MIN_TIMED_SOLVES));
    let mut out = Vec::new();
    let text_args = [
        "truss",
        "bench",
        "--solver",
        "sqp-clarabel",
        "--steps",
        "4",
        "--runs",
        "1",
        "--repeats",
        "5",
        "--warmup",
        "0",
        "--no-failures",
        "--time-budget",
        "1e-9",
    ];
    execute(&parse_from(text_args)?, &mut out)?;
    let text = String::from_utf8(out)?;
    assert!(
        text.contains("time budget") && text.contains("3/3*"),
        "{text}"
    );
    let mut out = Vec::new();
    let args = [
        "truss",
        "bench",
        "--solver",
        "sqp-clarabel",
        "--steps",
        "2",
        "--runs",
        "1",
        "--repeats",
        "2",
        "--warmup",
        "0",
        "--no-failures",
        "--time-budget",
        "0",
        "--json",
    ];
    execute(&parse_from(args)?, &mut out)?;
    let v: serde_json::Value = serde_json::from_slice(&out)?;
    assert!(v["time_budget_s"].is_null());
    assert_eq!(v["backends"][0]["fixed"][0]["budget_reached"], false);
    Ok(())
}

fn small_options(truss: &truss_model::Truss) -> BenchOptions {
    let mut o = BenchOptions::new(truss);
    o.steps = Some(3);
    o.runs = 1;
    o.repeats = 2;
    o.warmup = 0;
    o
}

#[test]
fn report_has_every_backend_case_and_key() -> TestResult {
    let truss = truss_model::named("testbed-2d")?;
    let report = run_bench(&truss, &small_options(&truss))?;
    let json = serde_json::to_value(&report)?;
    for key in [
        "truss",
        "dim",
        "num_coords",
        "triangles",
        "cpus",
        "paper",
        "fastest",
    ] {
        assert!(json.get(key).is_some(), "missing {key}");
    }
    assert_eq!(json["paper"]["median_us"], 27_000.0);
    let names: Vec<&str> = report.backends.iter().map(|b| b.solver.as_str()).collect();
    assert_eq!(names, solvers::available());
    for b in json["backends"].as_array().ok_or("backends")? {
        let path = &b["square_path"];
        assert_eq!(path["steps"], 3);
        for key in ["median_us", "mean_us", "p99_us", "max_us"] {
            assert!(path["solve"][key].is_number(), "{key}");
            assert!(path["step"][key].is_number(), "{key}");
        }
        assert!(path["iterations"]["median"].is_number());
        assert!(path["iterations"]["max"].is_number());
        assert!(b["ratio_to_fastest"].as_f64().is_some_and(|r| r >= 1.0));
        assert!(b["paper_speedup"]["median"].is_number());
        let cases: Vec<&str> = b["fixed"]
            .as_array()
            .ok_or("fixed")?
            .iter()
            .filter_map(|c| c["case"].as_str())
            .collect();
        assert_eq!(
            cases,
            [
                "nominal",
                "nominal R1 broken",
                "near-boundary",
                "near-boundary R1 broken"
            ]
        );
    }
    Ok(())
}

#[test]
fn cli_bench_json_and_text() -> TestResult {
    let args = [
        "truss",
        "bench",
        "--solver",
        "nlopt-slsqp",
        "--steps",
        "2",
        "--runs",
        "1",
        "--repeats",
        "2",
        "--warmup",
        "0",
        "--no-failures",
    ];
    let mut json_args = args.to_vec();
    json_args.push("--json");
    let mut out = Vec::new();
    execute(&parse_from(json_args)?, &mut out)?;
    let v: serde_json::Value = serde_json::from_slice(&out)?;
    assert_eq!(v["backends"][0]["solver"], "nlopt-slsqp");
    assert_eq!(v["backends"][0]["fixed"].as_array().map(Vec::len), Some(2));
    let mut out = Vec::new();
    execute(&parse_from(args)?, &mut out)?;
    let text = String::from_utf8(out)?;
    assert!(
        text.contains("square path") && text.contains("paper (SciPy SLSQP)"),
        "{text}"
    );
    Ok(())
}

#[test]
fn cli_bench_rejects_bad_input_in_one_line() -> TestResult {
    for args in [
        vec!["truss", "bench", "--solver", "ipopt"],
        vec!["truss", "bench", "--steps", "0"],
        vec!["truss", "bench", "--broken", "9"],
        vec!["truss", "bench", "--time-budget", "-1"],
        vec!["truss", "bench", "--time-budget", "nan"],
        vec!["truss", "bench", "--time-budget", "1e300"],
    ] {
        let mut out = Vec::new();
        let e = execute(&parse_from(args.clone())?, &mut out)
            .err()
            .ok_or("accepted")?;
        assert!(!e.to_string().contains('\n'), "{args:?}: {e}");
    }
    Ok(())
}

#[test]
fn scaling_study_fits_and_skips_over_budget() -> TestResult {
    let options = ScalingOptions {
        solvers: vec!["nlopt-slsqp".into()],
        sizes: vec![(Family::Strip, vec![3, 11, 13, 15])],
        repeats: 3,
        point_time: Duration::from_millis(200),
        // Every step is over a 1 ns budget: only the smallest size is measured.
        budget: Duration::from_nanos(1),
        controller: ControllerConfig::default(),
    };
    let report = run_scaling(&options, |_| {})?;
    assert_eq!(report.points.len(), 4);
    assert!(report.points[0].solve.is_some() && report.points[0].skipped.is_none());
    for p in &report.points[1..] {
        assert_eq!(p.status, "skipped");
        assert!(p
            .skipped
            .as_deref()
            .is_some_and(|s| s.contains("over budget")));
    }
    let generous = ScalingOptions {
        budget: Duration::from_secs(60),
        ..options
    };
    let report = run_scaling(&generous, |_| {})?;
    let fit = report
        .fits
        .iter()
        .find(|f| f.time == "solve")
        .ok_or("no fit")?;
    // strip-3 is measured but below the strips' fit range (Family::fit_min_triangles).
    assert!(report.points[0].step.is_some());
    assert_eq!(Family::Strip.fit_min_triangles(), 11);
    assert_eq!((fit.points, fit.triangles), (3, (11, 15)));
    assert!(fit.exponent.is_finite());
    let dir = std::env::temp_dir().join(format!("truss-bench-test-{}", std::process::id()));
    let files = write_scaling_figures(&report, &dir)?;
    assert!(files.iter().all(|f| f.exists()), "{files:?}");
    assert!(files.iter().any(|f| f.ends_with("scaling.csv")));
    std::fs::remove_dir_all(&dir)?;
    Ok(())
}

/// strip-101 at the defaults' σ_min (½ σ_crit(nominal), the nominal pose violating 0.05): the
/// benchmark ends without error, and each near-boundary case is either timed with the barrier
/// active at the reference solution — at its own σ_min when the fixed 1.2·σ_min margin gives no
/// binding pose, which the notes say — or listed as not applicable with a reason.
#[test]
fn cli_bench_on_strip_101_has_a_near_boundary_case_or_says_why() -> TestResult {
    let args = [
        "truss",
        "bench",
        "--preset",
        "strip-101",
        "--solver",
        "sqp-clarabel",
        "--steps",
        "1",
        "--runs",
        "1",
        "--repeats",
        "1",
        "--warmup",
        "0",
        "--json",
    ];
    let mut out = Vec::new();
    execute(&parse_from(args)?, &mut out)?;
    let v: serde_json::Value = serde_json::from_slice(&out)?;
    let fixed = v["backends"][0]["fixed"]
        .as_array()
        .ok_or("no fixed cases")?;
    let notes = v["notes"].as_array().ok_or("no notes")?;
    for label in ["near-boundary", "near-boundary R1 broken"] {
        let timed = fixed.iter().find(|c| c["case"] == label);
        let note = notes.iter().find(|n| n["case"] == label);
        match (timed, note) {
            (Some(c), n) => {
                assert_eq!(c["barrier_active"], true, "{label}: {c}");
                assert_eq!(c["status"], "solved", "{label}: {c}");
                if let Some(n) = n {
                    // A relative-margin case: its σ_min lies below σ_crit at its pose.
                    let s = n["sigma_min"].as_f64().ok_or("note without σ_min")?;
                    let sc = c["sigma_crit"].as_f64().ok_or("no σ_crit")?;
                    assert!(n["applicable"] == true && s > 0.0 && s < sc, "{n} {c}");
                }
            }
            (None, Some(n)) => {
                assert_eq!(n["applicable"], false, "{n}");
                assert!(
                    n["note"]
                        .as_str()
                        .is_some_and(|s| s.starts_with("not applicable: ")),
                    "{n}"
                );
            }
            (None, None) => return Err(format!("{label}: neither timed nor noted").into()),
        }
    }
    Ok(())
}
