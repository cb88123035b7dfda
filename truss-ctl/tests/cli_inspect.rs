//! `truss inspect` run as a user would: the built binary, its JSON and text output checked
//! against the library, and every kind of bad input answered by one line on stderr.

#![allow(clippy::unwrap_used)] // tests: a failed unwrap is a failed test

use std::path::PathBuf;
use std::process::{Command, Output};

use serde_json::Value;
use truss_model::{condition_number, manipulability, named, TrussDescription};

fn truss(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_truss"))
        .args(args)
        .output()
        .unwrap()
}

/// Run and require success; returns stdout.
fn ok(args: &[&str]) -> String {
    let out = truss(args);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "truss {args:?} failed: {stderr}");
    String::from_utf8(out.stdout).unwrap()
}

/// Run and require failure with exactly one `error: …` line on stderr; returns that line.
fn fails(args: &[&str]) -> String {
    let out = truss(args);
    let stderr = String::from_utf8(out.stderr).unwrap();
    assert!(!out.status.success(), "truss {args:?} succeeded");
    assert_eq!(out.status.code(), Some(2), "truss {args:?}: {stderr}");
    assert!(out.stdout.is_empty(), "truss {args:?} printed to stdout");
    assert!(
        !stderr.contains("panicked"),
        "truss {args:?} panicked: {stderr}"
    );
    let lines: Vec<&str> = stderr.lines().collect();
    assert_eq!(lines.len(), 1, "truss {args:?}: not one line: {stderr:?}");
    assert!(lines[0].starts_with("error: "), "{stderr:?}");
    lines[0].to_string()
}

fn json(args: &[&str]) -> Value {
    let mut full = args.to_vec();
    full.push("--json");
    serde_json::from_str(&ok(&full)).unwrap()
}

/// A scratch directory for this test binary, emptied first.
fn scratch(name: &str) -> PathBuf {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(format!("cli_inspect-{name}"));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn docs(file: &str) -> String {
    format!("{}/../docs/trusses/{file}", env!("CARGO_MANIFEST_DIR"))
}

fn f(v: &Value) -> f64 {
    v.as_f64().unwrap()
}

#[test]
fn json_has_the_documented_keys_and_matches_the_library() {
    let v = json(&["inspect", "--preset", "testbed-2d"]);
    for key in [
        "vertices",
        "edges",
        "rollers",
        "sigma_crit",
        "manipulability",
        "condition_number",
        "jacobian",
    ] {
        assert!(v.get(key).is_some(), "missing key {key}");
    }
    let t = named("testbed-2d").unwrap();
    let x = t.nominal_pose();

    let jac = v["jacobian"].as_array().unwrap();
    assert_eq!(jac.len(), 12);
    let j = t.jacobian(x).unwrap().matrix;
    for (r, row) in jac.iter().enumerate() {
        let row = row.as_array().unwrap();
        assert_eq!(row.len(), 6);
        for (c, value) in row.iter().enumerate() {
            assert!((f(value) - j[(r, c)]).abs() < 1e-9, "J[{r}][{c}]");
        }
    }

    let jt = t.task_jacobian(&j);
    assert!((f(&v["sigma_crit"]) - t.sigma_crit(x).unwrap()).abs() < 1e-9);
    assert!((f(&v["manipulability"]) - manipulability(&jt)).abs() < 1e-9);
    assert!((f(&v["condition_number"]) - condition_number(&jt)).abs() < 1e-9);

    let vertices = v["vertices"].as_array().unwrap();
    assert_eq!(vertices.len(), 6);
    assert_eq!(vertices[5]["label"], "V6");
    assert!((f(&vertices[5]["position"][1]) - 3f64.sqrt()).abs() < 1e-12);

    let edges = v["edges"].as_array().unwrap();
    assert_eq!(edges.len(), 9);
    assert_eq!(edges[0]["vertices"], serde_json::json!(["V1", "V2"]));
    assert!((f(&edges[0]["length"]) - 1.0).abs() < 1e-12);

    let rollers = v["rollers"].as_array().unwrap();
    assert_eq!(rollers.len(), 6);
    assert_eq!(rollers[0]["label"], "R1");
    assert_eq!(rollers[0]["triangle"], "T1");
    assert_eq!(rollers[0]["vertex"], "V1");
    assert_eq!(rollers[5]["label"], "R6");
    assert_eq!(rollers[5]["triangle"], "T3");
    assert_eq!(rollers[5]["vertex"], "V4");
}

#[test]
fn default_is_the_testbed_and_the_file_equals_the_preset() {
    let preset = json(&["inspect", "--preset", "testbed-2d"]);
    assert_eq!(json(&["inspect"]), preset);
    let file = json(&["inspect", "--truss", &docs("testbed-2d.toml")]);
    for key in ["vertices", "edges", "rollers", "jacobian"] {
        assert_eq!(file[key], preset[key], "{key}");
    }
}

#[test]
fn octahedron_and_generators_have_the_right_shapes() {
    for (name, rows, cols) in [
        ("octahedron-3d", 18, 8),
        ("strip-5", 18, 10),
        ("lattice-2", 12, 6),
        ("octahedron-chain-2", 27, 14),
    ] {
        let v = json(&["inspect", "--preset", name]);
        let jac = v["jacobian"].as_array().unwrap();
        assert_eq!(jac.len(), rows, "{name}");
        assert!(
            jac.iter().all(|r| r.as_array().unwrap().len() == cols),
            "{name}"
        );
        assert_eq!(v["rollers"].as_array().unwrap().len(), cols, "{name}");
    }
}

#[test]
fn every_shipped_example_inspects() {
    for file in ["testbed-2d.toml", "octahedron-3d.toml", "kite-2d.toml"] {
        let v = json(&["inspect", "--truss", &docs(file)]);
        let t = TrussDescription::from_file(docs(file)).unwrap();
        assert_eq!(v["name"], t.name());
        assert!(f(&v["sigma_crit"]) > 0.0, "{file}");
    }
}

#[test]
fn text_output_is_an_aligned_summary() {
    let text = ok(&["inspect", "--preset", "testbed-2d"]);
    for needle in [
        "testbed-2d",
        "V6",
        "R6",
        "sigma_crit",
        "manipulability",
        "condition number",
        "jacobian J (12 × 6",
    ] {
        assert!(text.contains(needle), "text lacks {needle:?}:\n{text}");
    }
    assert!(text.lines().all(|l| l == l.trim_end()), "trailing blanks");
}

#[test]
fn out_dir_receives_csv_data() {
    let dir = scratch("out");
    let out = dir.join("data");
    ok(&["inspect", "--out", out.to_str().unwrap()]);
    let jac = std::fs::read_to_string(out.join("inspect-jacobian.csv")).unwrap();
    assert_eq!(jac.lines().count(), 13);
    assert!(jac.starts_with("coord,R1,R2,R3,R4,R5,R6\n"));
    for name in ["vertices", "edges", "rollers", "summary"] {
        assert!(out.join(format!("inspect-{name}.csv")).is_file(), "{name}");
    }
}

#[test]
fn unknown_preset_lists_the_valid_names() {
    let line = fails(&["inspect", "--preset", "dodecahedron"]);
    for name in [
        "dodecahedron",
        "testbed-2d",
        "octahedron-3d",
        "strip-N",
        "lattice-K",
    ] {
        assert!(line.contains(name), "{line}");
    }
    let line = fails(&["inspect", "--preset", "strip-4"]);
    assert!(line.contains("strip"), "{line}");
}

#[test]
fn command_line_mistakes_are_one_line() {
    fails(&[
        "inspect",
        "--preset",
        "testbed-2d",
        "--truss",
        &docs("kite-2d.toml"),
    ]);
    fails(&["inspect", "--jsn"]);
    fails(&["inspect", "--preset"]);
    fails(&["inspekt"]);
    fails(&[]);
    let line = fails(&["inspect", "--truss", "/nonexistent/truss.toml"]);
    assert!(line.contains("/nonexistent/truss.toml"), "{line}");
}

/// The testbed description with `replace` substituted for `find` (which must occur).
fn testbed_with(find: &str, replace: &str) -> String {
    let good = std::fs::read_to_string(docs("testbed-2d.toml")).unwrap();
    assert!(good.contains(find), "{find:?} not in the testbed file");
    good.replacen(find, replace, 1)
}

#[test]
fn bad_description_files_fail_with_one_line_naming_the_problem() {
    let cases: Vec<(&str, String, &str)> = vec![
        (
            "dimension",
            testbed_with("dim = 2", "dim = 4"),
            "dimension 4",
        ),
        (
            "coordinates",
            testbed_with("[2.0, 0.0]", "[2.0, 0.0, 0.0]"),
            "V3",
        ),
        ("nan", testbed_with("[2.0, 0.0]", "[nan, 0.0]"), "V3"),
        (
            "duplicate-vertex",
            testbed_with("label = \"V2\"", "label = \"V1\""),
            "V1",
        ),
        (
            "unknown-corner",
            testbed_with("[\"V2\", \"V3\", \"V4\"]", "[\"V2\", \"V3\", \"V9\"]"),
            "V9",
        ),
        ("unknown-fixed", testbed_with("\"V3.y\"", "\"V8.y\""), "V8"),
        (
            "unknown-target",
            testbed_with("target = \"V6\"", "target = \"V7\""),
            "V7",
        ),
        (
            "duplicate-edge",
            format!(
                "{}\n[[triangle]]\ncorners = [\"V2\", \"V1\", \"V6\"]\n",
                testbed_with("", "")
            ),
            "T4",
        ),
        (
            "repeated-corner",
            testbed_with("[\"V5\", \"V4\", \"V6\"]", "[\"V5\", \"V4\", \"V5\"]"),
            "T3",
        ),
        (
            "collinear",
            testbed_with("[1.0, 1.7320508075688772]", "[1.0, 0.8660254037844386]"),
            "T3",
        ),
        (
            "passive",
            testbed_with("passive = [\"V5\"]", "passive = [\"V6\"]"),
            "V6",
        ),
        (
            "no-active",
            testbed_with("", "")
                .replace("passive = [\"V5\"]", "passive = [\"V1\", \"V2\", \"V5\"]")
                .replace("passive = [\"V4\"]", "passive = [\"V2\", \"V3\", \"V4\"]")
                .replace("passive = [\"V6\"]", "passive = [\"V5\", \"V4\", \"V6\"]"),
            "no active roller",
        ),
        (
            "isolated",
            format!(
                "{}\n[[vertex]]\nlabel = \"V7\"\nposition = [3.0, 0.0]\n",
                testbed_with("", "")
            ),
            "V7",
        ),
        ("fixed-count", testbed_with(", \"V3.y\"]", "]"), "2 fixed"),
        ("fixed-axis", testbed_with("\"V1.x\"", "\"V1.q\""), "V1.q"),
        ("fixed-twice", testbed_with("\"V1.y\"", "\"V1.x\""), "twice"),
        (
            "fixed-no-pin",
            testbed_with("\"V3.y\"", "\"V2.x\""),
            "rigid-body",
        ),
        (
            "limits",
            testbed_with("length_min = 0.15", "length_min = 1.5"),
            "V1-V2",
        ),
        (
            "bad-limit",
            testbed_with("roller_speed_max = 0.1", "roller_speed_max = -1.0"),
            "roller_speed_max",
        ),
        ("empty", String::new(), "dim"),
        ("no-vertices", "dim = 2\n".into(), "no vertices"),
        ("syntax", testbed_with("dim = 2", "dim = = 2"), "line"),
        ("unknown-key", testbed_with("dim = 2", "dims = 2"), "dims"),
        (
            "not-rigid",
            "dim = 2\ntarget = \"D\"\nfixed = [\"A.x\", \"A.y\", \"B.y\"]\n\
             [[vertex]]\nlabel = \"A\"\nposition = [0.0, 0.0]\n\
             [[vertex]]\nlabel = \"B\"\nposition = [1.0, 0.0]\n\
             [[vertex]]\nlabel = \"C\"\nposition = [0.5, 0.8]\n\
             [[vertex]]\nlabel = \"D\"\nposition = [1.5, 0.8]\n\
             [[vertex]]\nlabel = \"E\"\nposition = [2.0, 0.0]\n\
             [[triangle]]\ncorners = [\"A\", \"B\", \"C\"]\n\
             [[triangle]]\ncorners = [\"B\", \"E\", \"D\"]\n"
                .into(),
            "not infinitesimally rigid",
        ),
    ];
    let dir = scratch("bad");
    for (name, text, needle) in cases {
        let path = dir.join(format!("{name}.toml"));
        std::fs::write(&path, text).unwrap();
        let line = fails(&["inspect", "--truss", path.to_str().unwrap()]);
        assert!(line.contains(needle), "{name}: {line:?} lacks {needle:?}");
        let line = fails(&["inspect", "--json", "--truss", path.to_str().unwrap()]);
        assert!(line.contains(needle), "{name} (--json): {line:?}");
    }
}
