//! A Rust-side check of the Python package, so that `cargo test --workspace` builds (and
//! links) the extension crate without a Python interpreter: every class and exception the
//! module registers is declared in the type stubs, and maturin enables the features the
//! build relies on. It does not call into the crate (that would need libpython); the pytest
//! suite in this folder tests its behaviour.

use std::fs;
use std::path::Path;

fn read(rel: &str) -> String {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join(rel);
    fs::read_to_string(&path).unwrap_or_else(|e| panic!("cannot read {}: {e}", path.display()))
}

/// Python names of the classes and exceptions defined in the binding sources.
fn registered_names() -> Vec<String> {
    let mut names = Vec::new();
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let mut files: Vec<_> = fs::read_dir(&dir)
        .map(|d| d.flatten().map(|e| e.path()).collect())
        .unwrap_or_default();
    files.sort();
    for f in files {
        // Whitespace collapsed, so the search does not depend on how rustfmt wraps a macro.
        let text = fs::read_to_string(&f)
            .unwrap_or_default()
            .split_whitespace()
            .collect::<Vec<_>>()
            .join(" ");
        for part in text.split("#[pyclass(name = \"").skip(1) {
            names.extend(part.split('"').next().map(str::to_string));
        }
        for part in text.split("create_exception!(").skip(1) {
            let mut args = part.split(',').map(str::trim);
            if args.next() == Some("isotruss") {
                names.extend(args.next().map(str::to_string));
            }
        }
    }
    names
}

#[test]
fn every_registered_class_is_in_the_stubs() {
    let stubs = read("isotruss/_isotruss.pyi");
    let names = registered_names();
    assert!(names.len() > 20, "{names:?}");
    for name in names {
        assert!(
            stubs.contains(&format!("class {name}")),
            "class {name} is missing from _isotruss.pyi"
        );
    }
}

#[test]
fn maturin_builds_an_abi3_extension_module() {
    let pyproject = read("pyproject.toml");
    assert!(pyproject.contains("features = [\"extension-module\"]"));
    assert!(pyproject.contains("module-name = \"isotruss._isotruss\""));
    let manifest = read("Cargo.toml");
    assert!(manifest.contains("abi3-py39"));
}
