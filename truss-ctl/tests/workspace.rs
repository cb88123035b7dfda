//! The workspace analysis (docs/conventions.md §4): the area routine, the sweep on a toy region,
//! monotonicity of the reachability program under failures, the DTCBF against the fixed
//! threshold on both presets, determinism across thread counts, and `truss workspace`
//! (one named failure set with `--broken`, one-line errors).

use std::f64::consts::TAU;

use truss_ctl::analysis::{
    analyse, area, impact_ranking, signed_area, sweep_direction, BarrierChoice, FailureScope,
    Method, ReachConfig, RegionLike, StopReason, SweepConfig, WorkspaceAnalysis, WorkspaceConfig,
};
use truss_model::{named, Truss};

fn truss(name: &str) -> Truss {
    match named(name) {
        Ok(t) => t,
        Err(e) => panic!("preset {name}: {e}"),
    }
}

fn run(truss: &Truss, config: &WorkspaceConfig) -> WorkspaceAnalysis {
    match analyse(truss, config, &|| {}) {
        Ok(a) => a,
        Err(e) => panic!("analysis of {} failed: {e}", truss.name()),
    }
}

/// N points at radius r around (cx, cy), at angles 2πk/N + phase.
fn ngon(n: usize, r: f64, (cx, cy): (f64, f64), phase: f64) -> Vec<(f64, f64)> {
    (0..n)
        .map(|k| {
            let a = TAU * k as f64 / n as f64 + phase;
            (cx + r * a.cos(), cy + r * a.sin())
        })
        .collect()
}

#[test]
fn an_inscribed_ngon_has_area_n_r2_sin_over_two() {
    for &n in &[3usize, 4, 7, 72, 1000] {
        for &r in &[0.05, 1.0, 2.5] {
            let exact = 0.5 * n as f64 * r * r * (TAU / n as f64).sin();
            let points = ngon(n, r, (1.0, 3f64.sqrt()), 0.3);
            // Shoelace: N products of size ~r², each rounded once, plus the sum.
            let tol = 8.0 * n as f64 * f64::EPSILON * r * r;
            let a = signed_area(&points);
            assert!((a - exact).abs() <= tol, "N={n} r={r}: {a} vs {exact}");
            let reversed: Vec<(f64, f64)> = points.iter().rev().copied().collect();
            assert!((signed_area(&reversed) + exact).abs() <= tol);
        }
    }
}

#[test]
fn hand_computable_regions() {
    // A kite from four rays with reaches a, b, c, d: area (a + c)(b + d)/2.
    let (a, b, c, d) = (1.0, 0.5, 2.0, 1.5);
    let kite = [(a, 0.0), (0.0, b), (-c, 0.0), (0.0, -d)];
    assert!((area(&kite) - (a + c) * (b + d) / 2.0).abs() < 1e-15);
    // An L: the 2 × 2 square less its 1 × 1 top-right quarter, 3 m².
    let l = [
        (0.0, 0.0),
        (2.0, 0.0),
        (2.0, 1.0),
        (1.0, 1.0),
        (1.0, 2.0),
        (0.0, 2.0),
    ];
    assert_eq!(area(&l), 3.0);
    // A region that stayed at its start in every direction has no area.
    assert_eq!(area(&[(1.0, 1.7); 12]), 0.0);
}

#[test]
fn a_short_sweep_traces_the_circle_of_its_maximum_distance() {
    // Stopped at 0.1 m from the nominal pose (4 periods of 0.025 m), every direction ends on
    // the circle, the region is the inscribed polygon of its reaches: for vertices on the
    // rays at r_k, area = ½ sin(2π/N) Σ r_k r_{k+1}.
    let t = truss("testbed-2d");
    let config = SweepConfig {
        directions: 12,
        max_distance: Some(0.1),
        ..SweepConfig::default()
    };
    let ends: Vec<_> = (0..config.directions)
        .map(|k| match sweep_direction(&t, &config, &[], k) {
            Ok(d) => d,
            Err(e) => panic!("direction {k}: {e}"),
        })
        .collect();
    for d in &ends {
        assert_eq!(d.stop, StopReason::MaxDistance, "{}°", d.angle_deg);
        // The last period is shortened to end at 0.1 m, but the exact kinematics differ from
        // the commanded first-order motion by a second-order term (here ~0.1 mm, 0.4 % of a
        // 0.025 m period), so the sweep ends within that of the circle.
        assert!(
            (d.reach - 0.1).abs() < 5e-4,
            "{}°: {}",
            d.angle_deg,
            d.reach
        );
    }
    let n = ends.len();
    let star: f64 = (0..n)
        .map(|k| ends[k].reach * ends[(k + 1) % n].reach)
        .sum::<f64>()
        * 0.5
        * (TAU / n as f64).sin();
    let boundary: Vec<(f64, f64)> = ends.iter().map(|d| d.end).collect();
    // The end points sit off their rays by the drift of one period at most (< 0.1 mm).
    assert!(
        (area(&boundary) - star).abs() < 1e-3 * star,
        "{} vs {star}",
        area(&boundary)
    );
    let circle = 0.5 * n as f64 * 0.01 * (TAU / n as f64).sin();
    assert!((area(&boundary) - circle).abs() < 3e-3 * circle);
}

#[test]
fn the_ranking_goes_from_least_to_most_severe() {
    // Areas left by failing R1 … R5: R3 least severe, then R1 and R4 tied (label order),
    // R5, R2.
    let order = impact_ranking(&[8.0, 2.0, 11.0, 8.0, 5.0]);
    assert_eq!(order, vec![2, 0, 3, 4, 1]);
}

#[test]
fn the_dtcbf_region_exceeds_the_threshold_region_on_both_presets() {
    for name in ["testbed-2d", "octahedron-3d"] {
        let t = truss(name);
        let config = WorkspaceConfig {
            sweep: SweepConfig {
                directions: 24,
                ..SweepConfig::default()
            },
            method: Method::Sweep,
            failures: FailureScope::None,
            barriers: BarrierChoice::Both,
            ..WorkspaceConfig::default()
        };
        let a = run(&t, &config);
        let Some(c) = &a.comparison else {
            panic!("{name}: no comparison")
        };
        println!(
            "{name}: DTCBF {:.3} m², threshold {:.3} m², ratio {:.3}; the DTCBF stops sooner \
             in {} of 24 directions",
            c.dtcbf.area_m2,
            c.threshold.area_m2,
            c.ratio,
            c.dtcbf_sooner.len()
        );
        for s in &c.dtcbf_sooner {
            println!(
                "  {:>5.1}°: DTCBF {:.3} m ({}), threshold {:.3} m ({})",
                s.angle_deg, s.dtcbf_reach, s.dtcbf_stop, s.threshold_reach, s.threshold_stop
            );
        }
        assert!(
            c.dtcbf.area_m2 > c.threshold.area_m2,
            "{name}: DTCBF {} m² ≤ threshold {} m²",
            c.dtcbf.area_m2,
            c.threshold.area_m2
        );
        // With the kinematic prediction the barrier holds on the exact kinematics
        // (docs/conventions.md §6: to 1e-9), at every pose of every direction.
        assert!(
            c.dtcbf_sigma_min_seen >= config.sweep.sigma_min - 1e-9,
            "{name}: σ_crit fell to {}",
            c.dtcbf_sigma_min_seen
        );
        // The threshold sweep stops before any pose with σ_crit < σ_min.
        for d in &c.threshold.directions {
            assert!(
                d.sigma_min_seen >= config.sweep.sigma_min,
                "{}°",
                d.angle_deg
            );
        }
    }
}

#[test]
fn a_failed_roller_never_enlarges_the_reach_region() {
    let t = truss("testbed-2d");
    let config = WorkspaceConfig {
        sweep: SweepConfig {
            directions: 12,
            ..SweepConfig::default()
        },
        reach: ReachConfig {
            laps: 2,
            rounds: 1,
            random_starts: 2,
            ..ReachConfig::default()
        },
        method: Method::Both,
        failures: FailureScope::Single,
        barriers: BarrierChoice::Dtcbf,
        ..WorkspaceConfig::default()
    };
    let a = run(&t, &config);
    let (Some(reach), Some(sweep)) = (&a.reach, &a.sweep) else {
        panic!("both methods were asked for")
    };
    let sigma_min = config.sweep.sigma_min;
    let p0 = t.target_position(t.nominal_pose());
    // Every reported configuration is checked here, independently of the program: it is a
    // configuration of the tubes with the failed rollers at exactly 0, rigid with margin
    // σ_min, within the length bounds, and its target lies on the ray at the reported reach.
    // That makes the monotone maximum over larger failure sets legitimate.
    for region in std::iter::once(&reach.nominal).chain(&reach.single) {
        for d in &region.directions {
            let Some(best) = &d.best else {
                assert_eq!(d.reach, 0.0);
                continue;
            };
            let lengths = t.edge_lengths(&best.pose).unwrap_or_else(|e| panic!("{e}"));
            let rollers = t.roller_matrix_pinv() * (&lengths - t.nominal_lengths());
            let tubes = t.nominal_lengths() + t.roller_matrix() * &rollers;
            assert!(
                (&tubes - &lengths).amax() < 1e-9,
                "not a tube configuration"
            );
            for &label in region.rollers() {
                assert!(rollers[label - 1].abs() < 1e-9, "R{label} moved");
            }
            let sigma = t.sigma_crit(&best.pose).unwrap_or_else(|e| panic!("{e}"));
            assert!(sigma >= sigma_min - 1e-6, "σ_crit {sigma}");
            assert!(lengths.min() >= t.limits().length_min - 1e-6);
            let p = t.target_position(&best.pose);
            let u = (
                (TAU * d.angle_deg / 360.0).cos(),
                (TAU * d.angle_deg / 360.0).sin(),
            );
            let (ex, ey) = (p[0] - p0[0], p[1] - p0[1]);
            assert!((ex * u.0 + ey * u.1 - d.reach).abs() < 1e-9);
            assert!((-ex * u.1 + ey * u.0).abs() < 1e-5, "off the ray");
        }
    }
    for (i, single) in reach.single.iter().enumerate() {
        for (f, n) in single.directions.iter().zip(&reach.nominal.directions) {
            assert!(
                f.reach <= n.reach,
                "R{} failed reaches {} m at {}°, the nominal robot {} m",
                i + 1,
                f.reach,
                f.angle_deg,
                n.reach
            );
        }
        assert!(single.area_m2 <= reach.nominal.area_m2, "R{}", i + 1);
    }
    // How often the nominal robot's own search was beaten by a failed robot's configuration
    // (the local solver's gap, reported, not asserted).
    let borrowed = reach
        .nominal
        .directions
        .iter()
        .filter(|d| d.source.name().starts_with('R'))
        .count();
    println!(
        "reach: nominal {:.3} m² ({borrowed} of 12 directions from a failed robot's \
         configuration), singles {:?}",
        reach.nominal.area_m2,
        reach.single.iter().map(|r| r.area_m2).collect::<Vec<_>>()
    );
    // The sweep's own results, reported as they are (a failure can enlarge them: docs/conventions.md §6).
    println!(
        "sweep: nominal {:.3} m², singles {:?}",
        sweep.nominal.area_m2,
        sweep.single.iter().map(|r| r.area_m2).collect::<Vec<_>>()
    );
    // The program starts from the sweep's end pose, so it reaches at least as far (to the
    // polish margin) in every direction.
    for (r, s) in reach
        .nominal
        .directions
        .iter()
        .zip(&sweep.nominal.directions)
    {
        assert!(
            r.reach >= s.reach - 1e-3,
            "{}°: reach {} < sweep {}",
            r.angle_deg,
            r.reach,
            s.reach
        );
    }
}

fn fingerprint(a: &WorkspaceAnalysis) -> String {
    // The JSON text of every serialised field (floats printed exactly, shortest round trip)
    // plus the bits of the traces that are not serialised.
    let mut s = serde_json::to_string(a).unwrap_or_else(|e| panic!("{e}"));
    if let Some(sweep) = &a.sweep {
        for r in std::iter::once(&sweep.nominal).chain(&sweep.single) {
            for d in &r.directions {
                for v in d.sigma_trace.iter().chain(d.end_pose.iter()) {
                    s += &format!("{:x},", v.to_bits());
                }
            }
        }
    }
    s
}

#[test]
fn results_are_identical_with_one_and_two_threads() {
    let t = truss("testbed-2d");
    let config = WorkspaceConfig {
        sweep: SweepConfig {
            directions: 6,
            ..SweepConfig::default()
        },
        reach: ReachConfig {
            laps: 2,
            rounds: 1,
            random_starts: 1,
            ..ReachConfig::default()
        },
        method: Method::Both,
        failures: FailureScope::Single,
        barriers: BarrierChoice::Both,
        ..WorkspaceConfig::default()
    };
    let with = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap_or_else(|e| panic!("{e}"));
        pool.install(|| fingerprint(&run(&t, &config)))
    };
    let one = with(1);
    let two = with(2);
    assert!(one == two, "results differ between 1 and 2 threads");
}

#[test]
fn the_command_reports_area_and_boundary() {
    let cli = truss_ctl::cli::parse_from([
        "truss",
        "workspace",
        "--preset",
        "testbed-2d",
        "--directions",
        "8",
        "--failures",
        "none",
        "--method",
        "sweep",
        "--json",
        "--quiet",
    ])
    .unwrap_or_else(|e| panic!("{e}"));
    let mut out = Vec::new();
    truss_ctl::cli::execute(&cli, &mut out).unwrap_or_else(|e| panic!("{e}"));
    let json: serde_json::Value =
        serde_json::from_slice(&out).unwrap_or_else(|e| panic!("not JSON: {e}"));
    let area_m2 = json["area_m2"].as_f64().unwrap_or(f64::NAN);
    assert!(area_m2 > 0.0, "{json}");
    let boundary = json["boundary"].as_array().map_or(0, Vec::len);
    assert_eq!(boundary, 8);
    let ratio = json["barrier_comparison"]["ratio"]
        .as_f64()
        .unwrap_or(f64::NAN);
    assert!(ratio > 1.0, "{json}");

    let bad = truss_ctl::cli::parse_from(["truss", "workspace", "--directions", "2", "--quiet"])
        .and_then(|cli| truss_ctl::cli::execute(&cli, &mut Vec::new()));
    match bad {
        Ok(()) => panic!("2 directions accepted"),
        Err(e) => assert!(!e.to_string().contains('\n') && e.to_string().contains("directions")),
    }
    for (flag, value, named) in [
        ("--deviation", "0", "deviation"),
        ("--fallback", "simplex", "simplex"),
    ] {
        let bad = truss_ctl::cli::parse_from(["truss", "workspace", flag, value, "--quiet"])
            .and_then(|cli| truss_ctl::cli::execute(&cli, &mut Vec::new()));
        match bad {
            Ok(()) => panic!("{flag} {value} accepted"),
            Err(e) => assert!(
                !e.to_string().contains('\n') && e.to_string().contains(named),
                "{flag} {value}: {e}"
            ),
        }
    }
}

#[test]
fn a_sweep_stops_on_a_failed_step_only_when_every_fallback_fails_too() {
    // The sweep's DTCBF stop is "no backend solves the step": re-solve the step at each
    // direction's end pose, independently of the sweep, with every fallback; none may
    // solve it, nor return a step truss-opt verifies as feasible.
    let t = truss("testbed-2d");
    let with = SweepConfig {
        directions: 24,
        ..SweepConfig::default()
    };
    assert!(!with.fallbacks.is_empty() && !with.fallbacks.contains(&with.solver));
    let without = SweepConfig {
        fallbacks: Vec::new(),
        ..with.clone()
    };
    // The fallbacks are cold-started fresh instances in the sweep, so this is the same
    // computation (the main backend's warm-started attempt is not reproducible here).
    let names = with.fallbacks.clone();
    let solved_by_some = |config: &SweepConfig, d: &truss_ctl::analysis::DirectionSweep, k| {
        let mut problem = config.problem(&t, &[]).unwrap_or_else(|e| panic!("{e}"));
        problem
            .set_state(&config.step_input(&t, &d.end_pose, k))
            .unwrap_or_else(|e| panic!("{e}"));
        names.iter().find(|name| {
            let mut b = solvers::backend(name).unwrap_or_else(|e| panic!("{e}"));
            b.solve(&problem, None)
                .map(|s| {
                    s.status.is_solved()
                        || (config.accept_feasible
                            && s.max_violation <= solvers::truss_opt::defaults::VERIFY_TOL)
                })
                .unwrap_or(false)
        })
    };
    let (mut failed_with, mut rescuable_without, mut rescued) = (0, 0, 0);
    for k in 0..with.directions {
        let d = sweep_direction(&t, &with, &[], k).unwrap_or_else(|e| panic!("{e}"));
        rescued += d.rescued;
        if let StopReason::StepFailed { status } = &d.stop {
            failed_with += 1;
            assert_eq!(
                solved_by_some(&with, &d, k),
                None,
                "{}°: stopped ({status}) on a step a backend solves",
                d.angle_deg
            );
        }
        let d = sweep_direction(&t, &without, &[], k).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(d.rescued, 0);
        if matches!(d.stop, StopReason::StepFailed { .. })
            && solved_by_some(&without, &d, k).is_some()
        {
            rescuable_without += 1;
        }
    }
    // Non-vacuous: at least one direction stopped on a failed step (so the assertion in the
    // loop was exercised) and the fallbacks rescued steps the main backend failed. Stops that
    // a fallback would have rescued in the sweep without fallbacks are reported, not required:
    // since sqp-clarabel retries from the given start (issue 13) there are none on these 24
    // directions (measured: 1 failed stop, 7 rescued steps, 0 rescuable stops).
    eprintln!(
        "{failed_with} failed stops with fallbacks, {rescued} rescued steps, \
         {rescuable_without} rescuable stops without fallbacks"
    );
    assert!(
        failed_with > 0 && rescued > 0,
        "fallbacks never exercised: {failed_with} failed stops with fallbacks, \
         {rescued} rescued steps"
    );
}

#[test]
fn the_programs_cumulative_sets_follow_its_final_ranking() {
    // The exchange rounds can reorder the single failures after the cumulative sets were
    // chosen; the analysis then recomputes them in the new order. On this light
    // configuration the first-pass order (3, 4, 2, 1, 5, 6) differs from the final one.
    let t = truss("testbed-2d");
    let config = WorkspaceConfig {
        sweep: SweepConfig {
            directions: 12,
            ..SweepConfig::default()
        },
        reach: ReachConfig {
            laps: 1,
            random_starts: 1,
            ..ReachConfig::default()
        },
        method: Method::Reach,
        failures: FailureScope::Cumulative,
        barriers: BarrierChoice::Dtcbf,
        ..WorkspaceConfig::default()
    };
    let a = run(&t, &config);
    let Some(reach) = &a.reach else {
        panic!("the program was asked for")
    };
    assert_eq!(reach.cumulative_order, reach.ranking);
    let max_size = t.num_rollers() - t.dim();
    assert_eq!(reach.cumulative.len(), max_size - 1);
    for (k, region) in reach.cumulative.iter().enumerate() {
        let mut expected = reach.ranking[..k + 2].to_vec();
        expected.sort_unstable();
        assert_eq!(region.rollers(), expected.as_slice());
    }
    // Each set's region lies within its subsets' in every direction (monotone maximum).
    let chain: Vec<_> = std::iter::once(&reach.single[reach.ranking[0] - 1])
        .chain(&reach.cumulative)
        .collect();
    for pair in chain.windows(2) {
        for (big, small) in pair[0].directions.iter().zip(&pair[1].directions) {
            assert!(small.reach <= big.reach + 1e-12, "{}°", big.angle_deg);
        }
    }
}

/// Parse and run `truss workspace ARGS… --json --quiet`: the report, or the error's text.
fn workspace_command(args: &[&str]) -> Result<serde_json::Value, String> {
    let mut argv = vec!["truss", "workspace"];
    argv.extend_from_slice(args);
    argv.extend(["--json", "--quiet"]);
    let mut out = Vec::new();
    truss_ctl::cli::parse_from(argv)
        .and_then(|cli| truss_ctl::cli::execute(&cli, &mut out))
        .map_err(|e| e.to_string())?;
    serde_json::from_slice(&out).map_err(|e| format!("not JSON: {e}"))
}

#[test]
fn broken_analyses_exactly_the_named_failure_set() {
    let args = [
        "--preset",
        "testbed-2d",
        "--directions",
        "8",
        "--method",
        "sweep",
        "--barrier",
        "dtcbf",
        "--broken",
        "4,1",
    ];
    let json = workspace_command(&args).unwrap_or_else(|e| panic!("{e}"));
    let sweep = &json["sweep"];
    let broken = &sweep["broken"];
    assert_eq!(broken["label"], "R1+R4", "{broken}");
    assert_eq!(broken["rollers"], serde_json::json!([1, 4]));
    assert_eq!(sweep["single"], serde_json::json!([]));
    assert_eq!(sweep["cumulative"], serde_json::json!([]));
    assert_eq!(sweep["ranking"], serde_json::json!([]));

    // Independently: the same settings (the command's own), every direction swept by the
    // library with R1 and R4 failed.
    let mut argv = vec!["truss", "workspace"];
    argv.extend_from_slice(&args);
    let cli = truss_ctl::cli::parse_from(argv).unwrap_or_else(|e| panic!("{e}"));
    let truss_ctl::cli::Command::Workspace(ws) = &cli.command else {
        panic!("not the workspace command")
    };
    let config = ws.config().sweep;
    let t = truss("testbed-2d");
    let ends: Vec<(f64, f64)> = (0..config.directions)
        .map(|k| {
            sweep_direction(&t, &config, &[0, 3], k)
                .unwrap_or_else(|e| panic!("{e}"))
                .end
        })
        .collect();
    let boundary = broken["boundary"]
        .as_array()
        .unwrap_or_else(|| panic!("no boundary: {broken}"));
    assert_eq!(boundary.len(), ends.len());
    for (b, e) in boundary.iter().zip(&ends) {
        let (x, y) = (
            b[0].as_f64().unwrap_or(f64::NAN),
            b[1].as_f64().unwrap_or(f64::NAN),
        );
        assert!(
            (x - e.0).abs() <= 1e-12 && (y - e.1).abs() <= 1e-12,
            "{b} vs {e:?}"
        );
    }
    let a = broken["area_m2"].as_f64().unwrap_or(f64::NAN);
    assert!((a - area(&ends)).abs() <= 1e-12, "{a} vs {}", area(&ends));
    assert!(a < sweep["nominal"]["area_m2"].as_f64().unwrap_or(f64::NAN));
}

#[test]
fn bad_broken_labels_and_negative_numbers_are_one_line_errors() {
    for (value, named) in [("0", "roller 0"), ("7", "roller 7"), ("1,4,1", "roller 1")] {
        match workspace_command(&["--directions", "8", "--broken", value]) {
            Ok(_) => panic!("--broken {value} accepted"),
            Err(e) => assert!(
                !e.contains('\n') && e.contains("broken") && e.contains(named),
                "--broken {value}: {e}"
            ),
        }
    }
    match workspace_command(&["--broken", "1,4", "--failures", "all"]) {
        Ok(_) => panic!("--broken with --failures accepted"),
        Err(e) => assert!(e.contains("--failures"), "{e}"),
    }
    // A leading minus reaches the validation of the setting, not the parser.
    for (flag, named) in [
        ("--sigma-min", "sigma_min"),
        ("--alpha", "alpha"),
        ("--deviation", "deviation"),
        ("--max-distance", "max_distance"),
    ] {
        match workspace_command(&[flag, "-1", "--directions", "8"]) {
            Ok(_) => panic!("{flag} -1 accepted"),
            Err(e) => assert!(
                !e.contains('\n') && e.contains(named) && !e.contains("unexpected argument"),
                "{flag} -1: {e}"
            ),
        }
    }
}
