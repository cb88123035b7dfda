//! Manipulability along the square path (docs/conventions.md §4): the properties every result must have,
//! checked on both presets against quantities recomputed here from truss-model, and
//! `truss manipulability` run as a user would.

#![allow(clippy::unwrap_used)] // tests: a failed unwrap is a failed test

use std::path::PathBuf;
use std::process::{Command, Output};

use nalgebra::{DMatrix, DVector};
use serde_json::Value;
use truss_ctl::analysis::manipulability::{
    ellipse_matrix, run_manipulability, ManipulabilityConfig, ManipulabilityResult,
};
use truss_ctl::figures::Ellipse;
use truss_model::{manipulability, named, Truss};

const PRESETS: [&str; 2] = ["testbed-2d", "octahedron-3d"];

fn analyse(preset: &str) -> (Truss, ManipulabilityResult) {
    let truss = named(preset).unwrap();
    let result = run_manipulability(
        &truss,
        &ManipulabilityConfig::default(),
        solvers::DEFAULT_BACKEND,
    )
    .unwrap();
    (truss, result)
}

/// All D-element subsets of 0..m, in lexicographic order.
fn subsets(m: usize, d: usize) -> Vec<Vec<usize>> {
    if d == 0 {
        return vec![Vec::new()];
    }
    (0..m)
        .flat_map(|last| {
            subsets(last, d - 1).into_iter().map(move |mut s| {
                s.push(last);
                s
            })
        })
        .collect()
}

/// Cauchy–Binet: det(J_t J_tᵀ) = Σ_S det(J_t[:, S])², returned per subset.
fn squared_minors(jt: &DMatrix<f64>) -> Vec<(Vec<usize>, f64)> {
    subsets(jt.ncols(), jt.nrows())
        .into_iter()
        .map(|s| {
            let minor = jt.select_columns(&s).determinant();
            (s, minor * minor)
        })
        .collect()
}

#[test]
fn the_square_is_completed_without_halts_on_both_presets() {
    for preset in PRESETS {
        let (truss, r) = analyse(preset);
        assert!(r.completed, "{preset}: {} corners", r.corners_reached);
        assert_eq!(r.halted_steps, 0, "{preset}: {:?}", r.halts);
        assert_eq!(
            r.time.len(),
            r.steps + 1,
            "{preset}: start pose plus one per period"
        );
        assert_eq!(r.failures.len(), truss.num_rollers());
        assert_eq!(r.instants.len(), 4);
        assert!(r.instants.iter().all(|i| i.label.starts_with("corner")));
    }
}

#[test]
fn a_failed_roller_never_raises_manipulability_at_the_same_pose() {
    for preset in PRESETS {
        let (truss, r) = analyse(preset);
        let d = truss.dim();
        for (k, pose) in r.poses.iter().enumerate() {
            let j = truss
                .jacobian(&DVector::from_vec(pose.clone()))
                .unwrap()
                .matrix;
            let jt = truss.task_jacobian(&j);
            let det = (&jt * jt.transpose()).determinant();
            let minors = squared_minors(&jt);
            let sum: f64 = minors.iter().map(|(_, m)| m).sum();
            assert!(
                (det - sum).abs() <= 1e-10 * det.abs().max(1.0),
                "{preset} #{k}"
            );
            let full = manipulability(&jt);
            assert!((r.full.manipulability[k] - full).abs() <= 1e-12 * full);
            for i in 0..truss.num_rollers() {
                let mut degraded = jt.clone();
                degraded.column_mut(i).fill(0.0);
                let m_i = manipulability(&degraded);
                // Removing column i deletes exactly the minors that contain it.
                let kept: f64 = minors
                    .iter()
                    .filter(|(s, _)| !s.contains(&i))
                    .map(|(_, m)| m)
                    .sum();
                assert!(
                    (m_i * m_i - kept).abs() <= 1e-10 * sum.max(1.0),
                    "{preset} #{k} R{}: {} vs {kept}",
                    i + 1,
                    m_i * m_i
                );
                assert!(m_i <= full * (1.0 + 1e-12), "{preset} #{k} R{}", i + 1);
                let reported = r.failures[i].manipulability[k];
                assert!((reported - m_i).abs() <= 1e-12 * full, "{preset} #{k}");
                assert!(r.failures[i].normalised[k] <= r.full.normalised[k] * (1.0 + 1e-12));
            }
            assert_eq!(jt.nrows(), d);
        }
    }
}

#[test]
fn the_full_series_peaks_at_exactly_one() {
    for preset in PRESETS {
        let (_, r) = analyse(preset);
        let max = r.full.normalised.iter().copied().fold(f64::MIN, f64::max);
        assert_eq!(max, 1.0, "{preset}");
        assert_eq!(r.full.normalised[r.m_max_sample], 1.0, "{preset}");
        assert_eq!(r.full.manipulability[r.m_max_sample], r.m_max, "{preset}");
        for s in std::iter::once(&r.full).chain(&r.failures) {
            for (m, n) in s.manipulability.iter().zip(&s.normalised) {
                assert_eq!(*n, m / r.m_max);
                assert!((0.0..=1.0).contains(n), "{preset} {}: {n}", s.label);
            }
            assert!(s.retention.min <= s.retention.mean && s.retention.mean <= 1.0);
        }
        assert!((r.full.retention.mean_ratio_to_full - 1.0).abs() < 1e-15);
    }
}

#[test]
fn ellipse_matrices_have_the_singular_values_of_the_task_jacobian() {
    for preset in PRESETS {
        let (truss, r) = analyse(preset);
        for inst in &r.instants {
            let pose = DVector::from_vec(r.poses[inst.sample].clone());
            let j = truss.jacobian(&pose).unwrap().matrix;
            let reported: Vec<f64> = inst.task_jacobian.iter().flatten().copied().collect();
            let jt = truss.task_jacobian(&j);
            assert_eq!(
                DMatrix::from_row_slice(jt.nrows(), jt.ncols(), &reported),
                jt
            );
            for (k, e) in inst.ellipses.iter().enumerate() {
                let mut a = jt.clone();
                if k > 0 {
                    a.column_mut(k - 1).fill(0.0);
                }
                // 3D: the horizontal shadow, the image of the unit ball under the x–y rows.
                let planar = a.rows(0, 2).into_owned();
                let mut want: Vec<f64> = planar.singular_values().iter().copied().collect();
                want.sort_by(|x, y| y.total_cmp(x));
                let m = DMatrix::from_row_slice(2, 2, &e.matrix.concat());
                assert_eq!(m, m.transpose(), "{preset} {}", e.label);
                let mut got: Vec<f64> = m.singular_values().iter().copied().collect();
                got.sort_by(|x, y| y.total_cmp(x));
                for (g, w) in got.iter().zip(&want) {
                    assert!((g - w).abs() < 1e-12 * want[0], "{preset} {}", e.label);
                }
                // E Eᵀ = P J_t J_tᵀ Pᵀ: the same ellipse as the image under P J_t.
                assert!((&m * &m - &planar * planar.transpose()).norm() < 1e-12);
                // The figure's closed-form semi-axes agree.
                let (s_max, s_min, _) = Ellipse::new("e", (0.0, 0.0), e.matrix).axes();
                assert!((s_max - want[0]).abs() < 1e-12 * want[0]);
                assert!((s_min - want[1]).abs() < 1e-9 * want[0]);
            }
            if truss.dim() == 2 {
                assert_eq!(ellipse_matrix(&jt), inst.ellipses[0].matrix);
            }
        }
    }
}

#[test]
fn condition_numbers_are_at_least_one() {
    for preset in PRESETS {
        let (_, r) = analyse(preset);
        for s in std::iter::once(&r.full).chain(&r.failures) {
            for c in &s.condition_number {
                assert!(*c >= 1.0, "{preset} {}: {c}", s.label);
            }
        }
        assert!(r.full.condition_number.iter().all(|c| c.is_finite()));
    }
}

/// With R6 (T3 at n2) failed, edge n2–n6 keeps its length (n6's roller is passive) and n2
/// moves only along x: at the nominal pose, where n6 − n2 ⟂ x, the target cannot move along
/// n6 − n2 and J_t loses rank (M = 0, κ = ∞). The horizontal ellipse shadow does not show it.
#[test]
fn octahedron_r6_failure_loses_a_direction_at_the_nominal_pose() {
    let (truss, r) = analyse("octahedron-3d");
    let x = truss.nominal_pose();
    let j = truss.jacobian(x).unwrap().matrix;
    let mut jt = truss.task_jacobian(&j);
    jt.column_mut(5).fill(0.0);
    let n2 = DVector::from_column_slice(truss.position(x, 1));
    let n6 = truss.target_position(x);
    let axis = (n6 - n2).normalize();
    assert!((axis.transpose() * &jt).norm() < 1e-9);
    assert!(r.failures[5].normalised[0] < 1e-6);
    assert!(r.failures[5].condition_number[0] > 1e6);
    assert!(r.full.normalised[0] > 0.5);
}

fn truss_cmd(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_truss"))
        .args(args)
        .output()
        .unwrap()
}

fn scratch(name: &str) -> PathBuf {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(format!("manipulability-{name}"));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

#[test]
fn the_command_writes_its_report_and_files_on_both_presets() {
    for preset in PRESETS {
        let dir = scratch(preset);
        let out = truss_cmd(&[
            "manipulability",
            "--preset",
            preset,
            "--json",
            "--out",
            dir.to_str().unwrap(),
        ]);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(out.status.success(), "{preset}: {stderr}");
        let v: Value = serde_json::from_slice(&out.stdout).unwrap();
        let truss = named(preset).unwrap();
        let m = truss.num_rollers();
        assert_eq!(v["truss"], preset);
        assert_eq!(v["completed"], true);
        assert_eq!(v["ranking"].as_array().unwrap().len(), m);
        assert_eq!(v["failures"].as_array().unwrap().len(), m);
        assert_eq!(v["instants"].as_array().unwrap().len(), 4);
        let samples = v["time"].as_array().unwrap().len();
        assert_eq!(
            v["full"]["normalised"].as_array().unwrap().len(),
            samples,
            "{preset}"
        );
        for key in ["m_max", "trends", "extension", "length_deviation"] {
            assert!(!v[key].is_null(), "{preset}: {key}");
        }
        for stem in [
            "manipulability",
            "condition-number",
            "manipulability-ellipses",
        ] {
            for ext in ["svg", "png", "csv"] {
                let path = dir.join(format!("{stem}.{ext}"));
                let len = std::fs::metadata(&path).map(|m| m.len()).unwrap_or(0);
                assert!(len > 0, "{}", path.display());
            }
        }
        let series = std::fs::read_to_string(dir.join("manipulability-series.csv")).unwrap();
        assert_eq!(series.lines().count(), samples + 1, "{preset}");
        assert!(series.starts_with("sample,t_s,target_x_m"));
        let retention = std::fs::read_to_string(dir.join("manipulability-retention.csv")).unwrap();
        assert_eq!(
            retention.lines().count(),
            m + 2,
            "{preset}: header, full, each roller"
        );
        assert_eq!(v["files"].as_array().unwrap().len(), 11);
    }
}

#[test]
fn the_text_report_is_a_table_and_broken_is_refused() {
    let out = truss_cmd(&["manipulability"]);
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(
        text.contains("mean M/M_max") && text.contains("R6"),
        "{text}"
    );
    let out = truss_cmd(&["manipulability", "--broken", "1"]);
    assert_eq!(out.status.code(), Some(2));
    let stderr = String::from_utf8(out.stderr).unwrap();
    assert_eq!(stderr.lines().count(), 1, "{stderr}");
    assert!(stderr.contains("--broken"), "{stderr}");
}

#[test]
fn a_negative_side_reaches_the_validation() {
    let out = truss_cmd(&["manipulability", "--side", "-1"]);
    assert!(!out.status.success());
    let stderr = String::from_utf8(out.stderr).unwrap();
    assert_eq!(stderr.lines().count(), 1, "{stderr}");
    assert!(
        stderr.contains("side") && !stderr.contains("unexpected argument"),
        "{stderr}"
    );
}
