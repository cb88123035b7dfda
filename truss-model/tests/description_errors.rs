//! Every way a TOML truss description can be rejected: one test per `ModelError` variant a
//! description can trigger, each checking the variant and that its message is a single line
//! naming the offending item. Cases start from the testbed, are changed in one place, and go
//! through TOML text (serialise, parse, build), so the whole file path is exercised.

#![allow(clippy::unwrap_used)] // tests: a failed unwrap is a failed test

use truss_model::{
    testbed_2d, ModelError, TriangleDescription, TrussDescription, VertexDescription,
};

/// The testbed as a description (valid; each test breaks one thing).
fn testbed() -> TrussDescription {
    TrussDescription::from_truss(&testbed_2d())
}

/// Serialise to TOML, parse and build; the description must be rejected.
fn rejected(d: &TrussDescription) -> ModelError {
    let text = toml::to_string(d).unwrap();
    rejected_text(&text)
}

/// Parse and build TOML text; it must be rejected.
fn rejected_text(text: &str) -> ModelError {
    match TrussDescription::from_toml_str(text).and_then(TrussDescription::into_truss) {
        Ok(t) => panic!("description accepted as truss {:?}:\n{text}", t.name()),
        Err(e) => e,
    }
}

/// The message is one line and mentions every item; returns it for further checks.
fn one_line_naming(e: &ModelError, items: &[&str]) -> String {
    let msg = e.to_string();
    assert!(!msg.contains('\n'), "multi-line message: {msg:?}");
    assert!(!msg.trim().is_empty());
    for item in items {
        assert!(msg.contains(item), "{msg:?} does not name {item:?}");
    }
    msg
}

fn vertex(label: &str, position: &[f64]) -> VertexDescription {
    VertexDescription {
        label: label.into(),
        position: position.to_vec(),
    }
}

fn triangle(corners: [&str; 3], passive: &[&str]) -> TriangleDescription {
    TriangleDescription {
        corners: corners.iter().map(|s| s.to_string()).collect(),
        passive: passive.iter().map(|s| s.to_string()).collect(),
    }
}

#[test]
fn the_unmodified_testbed_is_accepted() {
    let text = toml::to_string(&testbed()).unwrap();
    let t = TrussDescription::from_toml_str(&text)
        .unwrap()
        .into_truss()
        .unwrap();
    assert_eq!(t, testbed_2d());
}

#[test]
fn unsupported_dimension() {
    let mut d = testbed();
    d.dim = 4;
    let e = rejected(&d);
    assert!(
        matches!(e, ModelError::UnsupportedDimension { dim: 4 }),
        "{e:?}"
    );
    one_line_naming(&e, &["dimension 4"]);
}

#[test]
fn wrong_coordinate_count() {
    let mut d = testbed();
    d.vertices[2].position.push(0.0);
    let e = rejected(&d);
    assert!(
        matches!(&e, ModelError::CoordinateCount { vertex, expected: 2, got: 3 } if vertex == "V3"),
        "{e:?}"
    );
    one_line_naming(&e, &["V3", "3 coordinates"]);
}

#[test]
fn nan_and_infinite_coordinates() {
    let mut d = testbed();
    d.vertices[3].position[1] = f64::NAN;
    let text = toml::to_string(&d).unwrap();
    assert!(text.contains("nan"), "TOML spells NaN as nan:\n{text}");
    let e = rejected_text(&text);
    assert!(matches!(e, ModelError::NonFinite { .. }), "{e:?}");
    one_line_naming(&e, &["V4", "coordinate y"]);

    let text = text.replace("nan", "-inf");
    let e = rejected_text(&text);
    assert!(matches!(e, ModelError::NonFinite { .. }), "{e:?}");
    one_line_naming(&e, &["V4"]);
}

#[test]
fn duplicate_vertex_label() {
    let mut d = testbed();
    d.vertices[4].label = "V1".into();
    let e = rejected(&d);
    assert!(
        matches!(&e, ModelError::DuplicateVertex { label } if label == "V1"),
        "{e:?}"
    );
    one_line_naming(&e, &["V1"]);
}

#[test]
fn unknown_vertex_in_a_triangle() {
    let mut d = testbed();
    d.triangles[1].corners[2] = "V9".into();
    let e = rejected(&d);
    assert!(
        matches!(&e, ModelError::UnknownVertex { vertex, .. } if vertex == "V9"),
        "{e:?}"
    );
    one_line_naming(&e, &["V9", "T2"]);
}

#[test]
fn unknown_vertex_in_fixed() {
    let mut d = testbed();
    d.fixed[2] = "V9.y".into();
    let e = rejected(&d);
    assert!(
        matches!(&e, ModelError::UnknownVertex { vertex, .. } if vertex == "V9"),
        "{e:?}"
    );
    one_line_naming(&e, &["V9", "fixed"]);
}

#[test]
fn unknown_target_vertex() {
    let mut d = testbed();
    d.target = Some("V7".into());
    let e = rejected(&d);
    assert!(
        matches!(&e, ModelError::UnknownVertex { vertex, .. } if vertex == "V7"),
        "{e:?}"
    );
    one_line_naming(&e, &["V7", "target"]);
}

#[test]
fn duplicate_edge_between_tubes() {
    let mut d = testbed();
    // T4 reuses V1-V2 of T1 (in the opposite direction, which is the same edge).
    d.triangles.push(triangle(["V2", "V1", "V6"], &["V6"]));
    let e = rejected(&d);
    assert!(
        matches!(
            e,
            ModelError::DuplicateEdge {
                first: 1,
                second: 4,
                ..
            }
        ),
        "{e:?}"
    );
    one_line_naming(&e, &["V2-V1", "T1", "T4"]);
}

#[test]
fn degenerate_triangle_with_a_repeated_vertex() {
    let mut d = testbed();
    d.triangles[2] = triangle(["V5", "V4", "V5"], &[]);
    let e = rejected(&d);
    assert!(
        matches!(e, ModelError::DegenerateTriangle { triangle: 3, .. }),
        "{e:?}"
    );
    one_line_naming(&e, &["T3", "repeated"]);
}

#[test]
fn degenerate_triangle_with_collinear_corners() {
    let mut d = testbed();
    // V6 moved onto the line V5-V4: T3 has zero area.
    d.vertices[5].position = vec![1.0, 3f64.sqrt() / 2.0];
    let e = rejected(&d);
    assert!(
        matches!(e, ModelError::DegenerateTriangle { triangle: 3, .. }),
        "{e:?}"
    );
    one_line_naming(&e, &["T3", "collinear"]);
}

#[test]
fn degenerate_triangle_with_two_corners() {
    let mut d = testbed();
    d.triangles[1].corners.pop();
    d.triangles[1].passive.clear();
    let e = rejected(&d);
    assert!(
        matches!(e, ModelError::DegenerateTriangle { triangle: 2, .. }),
        "{e:?}"
    );
    one_line_naming(&e, &["T2", "2 corners"]);
}

#[test]
fn passive_corner_not_in_its_triangle() {
    let mut d = testbed();
    d.triangles[0].passive = vec!["V6".into()];
    let e = rejected(&d);
    assert!(
        matches!(&e, ModelError::PassiveNotInTriangle { triangle: 1, vertex } if vertex == "V6"),
        "{e:?}"
    );
    one_line_naming(&e, &["T1", "V6"]);
}

#[test]
fn no_active_roller() {
    let mut d = testbed();
    for t in &mut d.triangles {
        t.passive = t.corners.clone();
    }
    let e = rejected(&d);
    assert!(matches!(e, ModelError::NoActiveRoller), "{e:?}");
    one_line_naming(&e, &["no active roller"]);
}

#[test]
fn isolated_vertex() {
    let mut d = testbed();
    d.vertices.push(vertex("V7", &[3.0, 0.0]));
    let e = rejected(&d);
    assert!(
        matches!(&e, ModelError::IsolatedVertex { vertex } if vertex == "V7"),
        "{e:?}"
    );
    one_line_naming(&e, &["V7"]);
}

#[test]
fn wrong_number_of_fixed_coordinates() {
    let mut d = testbed();
    d.fixed.pop();
    let e = rejected(&d);
    assert!(
        matches!(
            e,
            ModelError::WrongFixedCount {
                dim: 2,
                expected: 3,
                got: 2
            }
        ),
        "{e:?}"
    );
    one_line_naming(&e, &["2 fixed", "exactly 3"]);
}

#[test]
fn fixed_coordinate_with_a_bad_axis() {
    let mut d = testbed();
    d.fixed[0] = "V1.q".into();
    let e = rejected(&d);
    assert!(
        matches!(&e, ModelError::BadFixedCoordinate { vertex, axis, .. } if vertex == "V1" && axis == "q"),
        "{e:?}"
    );
    one_line_naming(&e, &["V1.q"]);

    d.fixed[0] = "V1.z".into();
    let e = rejected(&d);
    assert!(matches!(e, ModelError::BadFixedCoordinate { .. }), "{e:?}");
    one_line_naming(&e, &["V1.z", "2D"]);

    d.fixed[0] = "V1".into();
    let e = rejected(&d);
    assert!(matches!(e, ModelError::BadFixedCoordinate { .. }), "{e:?}");
    one_line_naming(&e, &["V1", "LABEL.AXIS"]);
}

#[test]
fn fixed_coordinate_listed_twice() {
    let mut d = testbed();
    d.fixed = vec!["V1.x".into(), "V1.x".into(), "V3.y".into()];
    let e = rejected(&d);
    assert!(
        matches!(&e, ModelError::BadFixedCoordinate { vertex, .. } if vertex == "V1"),
        "{e:?}"
    );
    one_line_naming(&e, &["V1.x", "twice"]);
}

#[test]
fn fixed_coordinates_that_do_not_pin_rotation() {
    let mut d = testbed();
    // V1 pinned; V2.x does not stop a rotation about V1, which moves V2 vertically.
    d.fixed = vec!["V1.x".into(), "V1.y".into(), "V2.x".into()];
    let e = rejected(&d);
    assert!(
        matches!(
            e,
            ModelError::FixedDoNotPin {
                rank: 11,
                needed: 12
            }
        ),
        "{e:?}"
    );
    one_line_naming(&e, &["rigid-body", "rank 11"]);
}

#[test]
fn not_rigid_two_tubes_sharing_one_joint() {
    let d = TrussDescription {
        name: Some("hinge".into()),
        dim: 2,
        target: Some("D".into()),
        fixed: vec!["A.x".into(), "A.y".into(), "B.y".into()],
        limits: None,
        vertices: vec![
            vertex("A", &[0.0, 0.0]),
            vertex("B", &[1.0, 0.0]),
            vertex("C", &[0.5, 0.8]),
            vertex("D", &[1.5, 0.8]),
            vertex("E", &[2.0, 0.0]),
        ],
        triangles: vec![
            triangle(["A", "B", "C"], &["C"]),
            triangle(["B", "E", "D"], &["D"]),
        ],
    };
    let e = rejected(&d);
    assert!(
        matches!(e, ModelError::NotRigid { rank: 6, needed: 7 }),
        "{e:?}"
    );
    one_line_naming(&e, &["not infinitesimally rigid", "rank 6"]);
}

#[test]
fn edge_outside_the_length_limits() {
    let mut d = testbed();
    d.limits = Some(truss_model::LimitsDescription {
        length_min: Some(1.5),
        ..Default::default()
    });
    let e = rejected(&d);
    assert!(
        matches!(&e, ModelError::EdgeOutsideLimits { a, b, .. } if a == "V1" && b == "V2"),
        "{e:?}"
    );
    one_line_naming(&e, &["V1-V2", "1.5"]);
}

#[test]
fn bad_limits() {
    let cases = [
        ("roller_speed_max = -0.1", "roller_speed_max"),
        ("roller_speed_max = 0.0", "roller_speed_max"),
        ("length_min = nan", "length_min"),
        ("length_max = 0.1", "length_max"),
    ];
    let base = toml::to_string(&TrussDescription {
        limits: None,
        ..testbed()
    })
    .unwrap();
    for (line, name) in cases {
        let text = format!("{base}\n[limits]\n{line}\n");
        let e = rejected_text(&text);
        assert!(
            matches!(&e, ModelError::BadLimit { name: n, .. } if n == name),
            "{line}: {e:?}"
        );
        one_line_naming(&e, &[name]);
    }
}

#[test]
fn empty_descriptions() {
    let e = rejected_text("dim = 2\n");
    assert!(matches!(e, ModelError::Empty { .. }), "{e:?}");
    one_line_naming(&e, &["no vertices"]);

    let mut d = testbed();
    d.triangles.clear();
    let e = rejected(&d);
    assert!(matches!(e, ModelError::Empty { .. }), "{e:?}");
    one_line_naming(&e, &["no triangles"]);

    let mut d = testbed();
    d.target = None;
    let e = rejected(&d);
    assert!(matches!(e, ModelError::Empty { .. }), "{e:?}");
    one_line_naming(&e, &["target"]);
}

#[test]
fn parse_errors_are_one_line_with_a_location() {
    let good = toml::to_string(&testbed()).unwrap();
    let cases = [
        // Syntax error: an unterminated array on line 2.
        ("dim = 2\nfixed = [\"V1.x\", \n".to_string(), "line"),
        // Misspelt key.
        (format!("{good}\ntargte = \"V6\"\n"), "targte"),
        // Wrong type.
        (good.replacen("dim = 2", "dim = \"two\"", 1), "dim"),
        // Misspelt key in a vertex.
        (good.replacen("position", "postion", 1), "postion"),
        // Missing dimension.
        (
            "[[vertex]]\nlabel = \"V1\"\nposition = [0.0, 0.0]\n".to_string(),
            "dim",
        ),
        // Not even TOML.
        ("{ this is json }".to_string(), "line 1"),
    ];
    for (text, item) in cases {
        let e = TrussDescription::from_toml_str(&text).unwrap_err();
        assert!(matches!(e, ModelError::Parse { .. }), "{e:?}");
        one_line_naming(&e, &[item]);
    }
}

#[test]
fn unreadable_file_names_its_path() {
    let path = "/nonexistent/dir/truss.toml";
    let e = TrussDescription::from_file(path).unwrap_err();
    assert!(
        matches!(&e, ModelError::Io { path: p, .. } if p == path),
        "{e:?}"
    );
    one_line_naming(&e, &[path]);
}

#[test]
fn parse_error_in_a_file_names_the_file() {
    let dir = std::env::temp_dir().join(format!("truss-description-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("broken.toml");
    std::fs::write(&path, "dim = 2\nvertex = 3\n").unwrap();
    let e = TrussDescription::from_file(&path).unwrap_err();
    std::fs::remove_dir_all(&dir).unwrap();
    assert!(matches!(e, ModelError::Parse { .. }), "{e:?}");
    one_line_naming(&e, &["broken.toml", "line 2"]);
}
