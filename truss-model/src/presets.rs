//! The two presets of docs/conventions.md §1, numbered exactly as the paper numbers them.

use crate::{ModelError, Result, Truss, TrussBuilder};

/// Names accepted by [`preset`].
pub const PRESET_NAMES: [&str; 2] = ["testbed-2d", "octahedron-3d"];

/// Look a preset up by name (`testbed-2d`, `octahedron-3d`).
pub fn preset(name: &str) -> Result<Truss> {
    match name {
        "testbed-2d" => Ok(testbed_2d()),
        "octahedron-3d" => Ok(octahedron_3d()),
        _ => Err(ModelError::UnknownPreset {
            name: name.to_string(),
            valid: PRESET_NAMES.join(", "),
        }),
    }
}

/// The paper's 2D hardware testbed: three unit triangles (tube perimeter 3 m) forming a
/// side-2 triangle; six active rollers R1–R6; V1 pinned in x, y and V3 in y; target V6.
pub fn testbed_2d() -> Truss {
    let h = 3f64.sqrt() / 2.0;
    let built = TrussBuilder::new("testbed-2d", 2)
        .vertex("V1", &[0.0, 0.0])
        .vertex("V2", &[1.0, 0.0])
        .vertex("V3", &[2.0, 0.0])
        .vertex("V4", &[1.5, h])
        .vertex("V5", &[0.5, h])
        .vertex("V6", &[1.0, 2.0 * h])
        .triangle(["V1", "V2", "V5"], &["V5"])
        .triangle(["V2", "V3", "V4"], &["V4"])
        .triangle(["V5", "V4", "V6"], &["V6"])
        .fix("V1", 0)
        .fix("V1", 1)
        .fix("V3", 1)
        .target("V6")
        .build();
    expect_valid(built)
}

/// The 3D octahedral module: unit edges, four tubes on alternate faces, eight active rollers;
/// n1 pinned in x, y, z, n2 in y, z, n3 in z; target n6.
pub fn octahedron_3d() -> Truss {
    let s3 = 3f64.sqrt();
    let top = 0.1 + (2.0f64 / 3.0).sqrt();
    let built = TrussBuilder::new("octahedron-3d", 3)
        .vertex("n1", &[0.0, 0.0, 0.1])
        .vertex("n2", &[1.0, 0.0, 0.1])
        .vertex("n3", &[0.5, s3 / 2.0, 0.1])
        .vertex("n4", &[0.5, -s3 / 6.0, top])
        .vertex("n5", &[0.0, s3 / 3.0, top])
        .vertex("n6", &[1.0, s3 / 3.0, top])
        .triangle(["n1", "n2", "n4"], &["n1"])
        .triangle(["n1", "n5", "n3"], &["n1"])
        .triangle(["n3", "n6", "n2"], &["n6"])
        .triangle(["n4", "n6", "n5"], &["n6"])
        .fix("n1", 0)
        .fix("n1", 1)
        .fix("n1", 2)
        .fix("n2", 1)
        .fix("n2", 2)
        .fix("n3", 2)
        .target("n6")
        .build();
    expect_valid(built)
}

/// The presets are constants of the code; their validity is asserted by the unit tests below,
/// so a failure here is a programming error, not a user error.
#[allow(clippy::expect_used)]
fn expect_valid(t: Result<Truss>) -> Truss {
    t.expect("built-in preset is valid (checked by tests)")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn presets_have_the_documented_counts() {
        let t = testbed_2d();
        assert_eq!(
            (t.num_vertices(), t.num_edges(), t.num_rollers()),
            (6, 9, 6)
        );
        for k in 0..3 {
            assert!((t.perimeter(k) - 3.0).abs() < 1e-12);
        }
        let o = octahedron_3d();
        assert_eq!(
            (o.num_vertices(), o.num_edges(), o.num_rollers()),
            (6, 12, 8)
        );
        assert!(o.nominal_lengths().iter().all(|l| (l - 1.0).abs() < 1e-12));
    }

    #[test]
    fn unknown_preset_lists_valid_names() {
        let e = preset("nope").unwrap_err().to_string();
        assert!(
            e.contains("testbed-2d") && e.contains("octahedron-3d"),
            "{e}"
        );
    }

    #[test]
    fn testbed_roller_one_is_t1_at_v1() {
        let t = testbed_2d();
        let r1 = t.rollers()[0];
        assert_eq!((r1.triangle, r1.vertex), (0, 0));
        // Positive ḋ of R1 lengthens V1→V2 (edge 0) and shortens V5→V1 (edge 2).
        assert_eq!(t.roller_matrix()[(0, 0)], 1.0);
        assert_eq!(t.roller_matrix()[(2, 0)], -1.0);
        let r6 = t.rollers()[5];
        assert_eq!((r6.triangle, t.labels()[r6.vertex].as_str()), (2, "V4"));
    }
}
