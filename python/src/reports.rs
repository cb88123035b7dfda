//! The `truss` subcommands' reports as Python dicts. The report is built by truss-ctl's own
//! command-line code (`truss_ctl::cli::execute`, the code behind `truss … --json`), so its
//! keys and every number are exactly the command's; this file only passes the arguments in
//! and the JSON text out.

use std::path::PathBuf;
use std::sync::atomic::{AtomicUsize, Ordering};

use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

use crate::errors::PyResultExt;
use crate::truss::{PyTruss, Source};

static TEMP_FILES: AtomicUsize = AtomicUsize::new(0);

/// A truss description written for the command, removed when dropped.
struct TempDescription(PathBuf);

impl Drop for TempDescription {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.0);
    }
}

/// The `--preset`/`--truss` arguments that select `truss` (a written description for a truss
/// built from arrays or text).
fn truss_args(truss: &PyTruss) -> PyResult<(Vec<String>, Option<TempDescription>)> {
    Ok(match &truss.source {
        Source::Named(n) => (vec!["--preset".into(), n.clone()], None),
        Source::File(p) => (vec!["--truss".into(), p.display().to_string()], None),
        Source::Built => {
            let k = TEMP_FILES.fetch_add(1, Ordering::Relaxed);
            let path =
                std::env::temp_dir().join(format!("isotruss-{}-{k}.toml", std::process::id()));
            std::fs::write(&path, truss.toml_text()?).map_err(|e| {
                PyValueError::new_err(format!("cannot write {}: {e}", path.display()))
            })?;
            (
                vec!["--truss".into(), path.display().to_string()],
                Some(TempDescription(path)),
            )
        }
    })
}

/// Run `truss <subcommand> --json <args>` in-process on `truss` and return its JSON report
/// text. `args` are command-line options (the Python wrappers build them from keywords).
/// The GIL is released while the command runs.
#[pyfunction]
#[pyo3(signature = (subcommand, truss, args))]
pub fn cli_json(
    py: Python<'_>,
    subcommand: &str,
    truss: &PyTruss,
    args: Vec<String>,
) -> PyResult<String> {
    if args
        .iter()
        .any(|a| matches!(a.as_str(), "-h" | "--help" | "-V" | "--version" | "--out"))
    {
        return Err(PyValueError::new_err(
            "help, version and --out are not available from Python",
        ));
    }
    let (selection, _temp) = truss_args(truss)?;
    let argv: Vec<String> = ["truss".to_string(), subcommand.to_string()]
        .into_iter()
        .chain(selection)
        .chain(std::iter::once("--json".to_string()))
        .chain(args)
        .collect();
    let cli = truss_ctl::cli::parse_from(argv).py()?;
    let mut out: Vec<u8> = Vec::new();
    py.allow_threads(|| truss_ctl::cli::execute(&cli, &mut out))
        .py()?;
    String::from_utf8(out).map_err(|e| PyValueError::new_err(format!("report is not UTF-8: {e}")))
}
