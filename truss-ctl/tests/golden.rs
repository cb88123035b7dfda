//! Golden outputs: every case of `tests/golden/manifest.txt` (`name | arguments`, `#`
//! comments) is run through the `truss` binary and its JSON compared with `<name>.json` in the
//! same directory, number by number within 1e-9 (relative above 1), skipping fields that are
//! times. The files were recorded before the truss-ctl reorganisation: a difference means a
//! changed result.
//!
//! Cases run in worker threads, at most two processes at a time in this test binary, so the
//! slow workspace cases overlap the fast ones when both tests run at once.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Condvar, Mutex};

use serde_json::Value;

/// Processes allowed at once in this test binary (the two tests share the limit).
const MAX_PROCESSES: usize = 2;

/// A counting semaphore over [`MAX_PROCESSES`].
static RUNNING: Mutex<usize> = Mutex::new(0);
static FREED: Condvar = Condvar::new();

struct Slot;

impl Slot {
    fn acquire() -> Slot {
        let mut n = RUNNING.lock().unwrap_or_else(|e| e.into_inner());
        while *n >= MAX_PROCESSES {
            n = FREED.wait(n).unwrap_or_else(|e| e.into_inner());
        }
        *n += 1;
        Slot
    }
}

impl Drop for Slot {
    fn drop(&mut self) {
        *RUNNING.lock().unwrap_or_else(|e| e.into_inner()) -= 1;
        FREED.notify_one();
    }
}

/// One line of the manifest.
struct Case {
    name: String,
    args: Vec<String>,
}

fn golden_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/golden")
}

/// The manifest's cases, failing on a malformed line, a duplicate name or an empty manifest.
fn manifest() -> Vec<Case> {
    let path = golden_dir().join("manifest.txt");
    let text = std::fs::read_to_string(&path)
        .unwrap_or_else(|e| panic!("cannot read {}: {e}", path.display()));
    let mut cases: Vec<Case> = Vec::new();
    for (k, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let (name, args) = line
            .split_once('|')
            .unwrap_or_else(|| panic!("manifest line {}: expected `name | args`", k + 1));
        let name = name.trim().to_string();
        let args: Vec<String> = args.split_whitespace().map(str::to_string).collect();
        assert!(
            !name.is_empty() && !args.is_empty(),
            "manifest line {}: empty name or arguments",
            k + 1
        );
        assert!(
            cases.iter().all(|c| c.name != name),
            "manifest line {}: duplicate case {name}",
            k + 1
        );
        cases.push(Case { name, args });
    }
    assert!(!cases.is_empty(), "{} lists no cases", path.display());
    cases
}

/// Whether a key holds a time (not compared): `…_us`, anything with `time` in it except
/// `failure_time` (an input), and the wall-clock totals.
fn is_time(key: &str) -> bool {
    key.ends_with("_us")
        || (key.contains("time") && !key.contains("failure_time"))
        || key == "elapsed_s"
        || key == "wall_s"
}

/// Record every difference between `expected` and `actual` below `path`.
fn compare(expected: &Value, actual: &Value, path: &str, diffs: &mut Vec<String>) {
    match (expected, actual) {
        (Value::Object(a), Value::Object(b)) => {
            let mut keys: Vec<&String> = a.keys().chain(b.keys()).collect();
            keys.sort();
            keys.dedup();
            for k in keys.into_iter().filter(|k| !is_time(k)) {
                let sub = format!("{path}.{k}");
                match (a.get(k), b.get(k)) {
                    (Some(x), Some(y)) => compare(x, y, &sub, diffs),
                    (Some(_), None) => diffs.push(format!("{sub}: missing from the output")),
                    _ => diffs.push(format!("{sub}: not in the golden file")),
                }
            }
        }
        (Value::Array(a), Value::Array(b)) => {
            if a.len() != b.len() {
                diffs.push(format!("{path}: length {} vs {}", a.len(), b.len()));
                return;
            }
            for (i, (x, y)) in a.iter().zip(b).enumerate() {
                compare(x, y, &format!("{path}[{i}]"), diffs);
            }
        }
        (Value::Number(a), Value::Number(b)) => {
            let (x, y) = (
                a.as_f64().unwrap_or(f64::NAN),
                b.as_f64().unwrap_or(f64::NAN),
            );
            if !((x - y).abs() <= 1e-9 * 1f64.max(x.abs()).max(y.abs())) {
                diffs.push(format!("{path}: {a} vs {b}"));
            }
        }
        (a, b) if a == b => {}
        (a, b) => diffs.push(format!("{path}: {a} vs {b}")),
    }
}

/// Run one case; `Err` describes every way its output differs from the golden file.
fn check(case: &Case) -> Result<(), String> {
    let file = golden_dir().join(format!("{}.json", case.name));
    let golden = std::fs::read_to_string(&file)
        .map_err(|e| format!("no golden file {}: {e}", file.display()))?;
    let golden: Value =
        serde_json::from_str(&golden).map_err(|e| format!("{}: {e}", file.display()))?;
    let output = {
        let _slot = Slot::acquire();
        Command::new(env!("CARGO_BIN_EXE_truss"))
            .args(&case.args)
            .output()
            .map_err(|e| format!("cannot run truss: {e}"))?
    };
    if !output.status.success() {
        return Err(format!(
            "exit {}: {}",
            output.status,
            String::from_utf8_lossy(&output.stderr).trim()
        ));
    }
    let actual: Value =
        serde_json::from_slice(&output.stdout).map_err(|e| format!("output is not JSON: {e}"))?;
    let mut diffs = Vec::new();
    compare(&golden, &actual, "", &mut diffs);
    if diffs.is_empty() {
        Ok(())
    } else {
        Err(format!(
            "{} differences:\n    {}",
            diffs.len(),
            diffs.join("\n    ")
        ))
    }
}

/// Run `cases` on up to [`MAX_PROCESSES`] threads and fail listing every case that differs.
fn run_cases(cases: &[Case]) {
    assert!(!cases.is_empty(), "no cases selected");
    let next = AtomicUsize::new(0);
    let failures = Mutex::new(Vec::new());
    std::thread::scope(|s| {
        for _ in 0..MAX_PROCESSES.min(cases.len()) {
            s.spawn(|| {
                while let Some(case) = cases.get(next.fetch_add(1, Ordering::Relaxed)) {
                    if let Err(e) = check(case) {
                        let line = format!("{} (truss {}): {e}", case.name, case.args.join(" "));
                        failures
                            .lock()
                            .unwrap_or_else(|e| e.into_inner())
                            .push(line);
                    }
                }
            });
        }
    });
    let mut failures = failures.into_inner().unwrap_or_else(|e| e.into_inner());
    failures.sort();
    assert!(
        failures.is_empty(),
        "{} of {} golden cases differ:\n{}",
        failures.len(),
        cases.len(),
        failures.join("\n")
    );
}

fn is_workspace(case: &Case) -> bool {
    case.args[0] == "workspace"
}

#[test]
fn fast_cases_match_golden() {
    let cases: Vec<Case> = manifest()
        .into_iter()
        .filter(|c| !is_workspace(c))
        .collect();
    run_cases(&cases);
}

#[test]
fn workspace_cases_match_golden() {
    let cases: Vec<Case> = manifest().into_iter().filter(is_workspace).collect();
    run_cases(&cases);
}

#[test]
fn comparison_skips_times_and_reports_paths() {
    let a = serde_json::json!({"x": [1.0, 2.0], "solve_time_us": 5, "failure_time": 10.0});
    let b = serde_json::json!({"x": [1.0, 2.0 + 1e-12], "solve_time_us": 9, "failure_time": 11.0});
    let mut diffs = Vec::new();
    compare(&a, &b, "", &mut diffs);
    assert_eq!(diffs, vec![".failure_time: 10.0 vs 11.0".to_string()]);
}
