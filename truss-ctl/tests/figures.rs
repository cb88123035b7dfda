//! The figure module writes readable SVG + PNG + CSV triples, and reports failures as
//! `FigureError` instead of panicking.

use std::f64::consts::TAU;
use std::path::{Path, PathBuf};

use truss_ctl::figures::{
    ellipses, loglog_fit, paths_with_band, regions, time_series, write_csv, Axes, Ellipse,
    EllipsePanel, FigureError, FigureFiles, PathSeries, Region, Series, DEFAULT_SIZE,
};

/// A fresh, empty output directory for one test.
fn out_dir(test: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR"))
        .join("figures")
        .join(test);
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

/// (width, height) from a PNG's IHDR chunk.
fn png_size(bytes: &[u8]) -> (u32, u32) {
    assert!(bytes.len() > 33, "PNG too short: {} bytes", bytes.len());
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "not a PNG signature");
    assert_eq!(&bytes[12..16], b"IHDR", "first chunk is not IHDR");
    let be = |b: &[u8]| u32::from_be_bytes([b[0], b[1], b[2], b[3]]);
    (be(&bytes[16..20]), be(&bytes[20..24]))
}

/// Checks the three files: present and non-empty, PNG of `size`, SVG holding every text of
/// `texts`, CSV starting with `header` and holding `rows` data rows.
fn check(files: &FigureFiles, size: (u32, u32), texts: &[&str], header: &str, rows: usize) {
    for path in [&files.svg, &files.png, &files.csv] {
        let len = std::fs::metadata(path).map(|m| m.len()).unwrap_or(0);
        assert!(len > 0, "{} missing or empty", path.display());
    }
    let png = std::fs::read(&files.png).unwrap_or_default();
    assert_eq!(png_size(&png), size);
    let svg = std::fs::read_to_string(&files.svg).unwrap_or_default();
    assert!(svg.starts_with("<svg"), "not an SVG");
    for text in texts {
        assert!(svg.contains(text), "SVG lacks text {text:?}");
    }
    let csv = std::fs::read_to_string(&files.csv).unwrap_or_default();
    let mut lines = csv.lines();
    assert_eq!(lines.next(), Some(header));
    assert_eq!(lines.count(), rows, "CSV data rows");
}

/// Unit square traced `n` times around with a small wobble, and a per-point std.
fn wobbly_square(n: usize, wobble: f64) -> (Vec<(f64, f64)>, Vec<f64>) {
    let pts = (0..n)
        .map(|k| {
            let t = TAU * k as f64 / n as f64;
            let r = 1.0 / t.cos().abs().max(t.sin().abs());
            let w = 1.0 + wobble * (7.0 * t).sin();
            (0.5 * r * w * t.cos(), 0.5 * r * w * t.sin())
        })
        .collect();
    let std = (0..n).map(|k| 0.01 + 0.01 * (k % 5) as f64).collect();
    (pts, std)
}

#[test]
fn paths_with_band_writes_svg_png_csv() {
    let dir = out_dir("paths");
    let reference = [(-0.5, -0.5), (0.5, -0.5), (0.5, 0.5), (-0.5, 0.5)];
    let (mean_a, std_a) = wobbly_square(80, 0.02);
    let (mean_b, std_b) = wobbly_square(60, -0.03);
    let series = [
        PathSeries::new("closed loop", mean_a, std_a),
        PathSeries::new("open loop", mean_b, std_b),
    ];
    let axes = Axes::new("x (m)", "y (m)").with_equal_aspect();
    let files = paths_with_band(
        &dir,
        "square",
        "Square path tracking",
        &reference,
        &series,
        &axes,
    )
    .expect("paths figure");
    assert_eq!(files.svg, dir.join("square.svg"));
    check(
        &files,
        DEFAULT_SIZE,
        &[
            "Square path tracking",
            "closed loop",
            "open loop",
            "reference",
            "x (m)",
            "y (m)",
        ],
        "kind,label,point,x,y,std",
        4 + 80 + 60,
    );
}

#[test]
fn paths_with_band_rejects_mismatched_std() {
    let dir = out_dir("paths_mismatch");
    let series = [PathSeries::new(
        "bad",
        vec![(0.0, 0.0), (1.0, 0.0)],
        vec![0.1],
    )];
    let err = paths_with_band(&dir, "bad", "t", &[], &series, &Axes::new("x (m)", "y (m)"))
        .expect_err("length mismatch must be an error");
    assert_eq!(err.path, dir.join("bad"));
    assert!(err.message.contains("2 mean points but 1 std"), "{err}");
}

#[test]
fn regions_writes_svg_png_csv() {
    let dir = out_dir("regions");
    let h = 3f64.sqrt() / 2.0;
    let v = [
        (0.0, 0.0),
        (1.0, 0.0),
        (2.0, 0.0),
        (1.5, h),
        (0.5, h),
        (1.0, 2.0 * h),
    ];
    let segments: Vec<_> = [
        (0, 1),
        (1, 4),
        (4, 0),
        (1, 2),
        (2, 3),
        (3, 1),
        (4, 3),
        (3, 5),
        (5, 4),
    ]
    .iter()
    .map(|&(a, b)| (v[a], v[b]))
    .collect();
    let nominal = Region::new(
        "all rollers",
        (0..40)
            .map(|k| {
                let t = TAU * k as f64 / 40.0;
                (1.0 + 0.4 * t.cos(), 2.0 * h + 0.3 * t.sin())
            })
            .collect(),
    );
    let failed = Region::new(
        "R3 failed",
        vec![(0.8, 1.6), (1.2, 1.6), (1.25, 1.9), (0.75, 1.9)],
    );
    let axes = Axes::new("x (m)", "y (m)").with_equal_aspect();
    let files = regions(
        &dir,
        "workspace",
        "Workspace of V6",
        &[nominal, failed],
        &segments,
        &[("V6 nominal", v[5])],
        &axes,
    )
    .expect("regions figure");
    check(
        &files,
        DEFAULT_SIZE,
        &[
            "Workspace of V6",
            "all rollers",
            "R3 failed",
            "truss",
            "V6 nominal",
        ],
        "kind,label,point,x,y",
        40 + 4 + 2 * 9 + 1,
    );
}

#[test]
fn time_series_writes_linear_and_log_figures() {
    let dir = out_dir("time_series");
    let sigma = Series::new(
        "σ_crit",
        (0..=100)
            .map(|k| {
                let t = 0.1 * f64::from(k);
                (t, 0.3 * (-0.1 * t).exp() + 0.05)
            })
            .collect(),
    );
    let manip = Series::new(
        "R2 failed",
        (0..=100)
            .map(|k| {
                let t = 0.1 * f64::from(k);
                (t, 0.2 + 0.1 * t.sin())
            })
            .collect(),
    );
    let axes = Axes::new("t (s)", "σ (1)");
    let series = [sigma, manip];
    let files = time_series(
        &dir,
        "sigma",
        "Critical singular value",
        &series,
        &[("σ_min", 0.05)],
        &axes,
        false,
    )
    .expect("linear time series");
    check(
        &files,
        DEFAULT_SIZE,
        &[
            "Critical singular value",
            "σ_crit",
            "R2 failed",
            "σ_min",
            "t (s)",
        ],
        "kind,label,x,y",
        202 + 1,
    );

    // Log y: a zero and a negative value are left out of the drawing, not of the CSV.
    let with_zero = Series::new("M", vec![(0.0, 0.0), (1.0, 1e-3), (2.0, -1.0), (3.0, 0.5)]);
    let files = time_series(
        &dir,
        "sigma_log",
        "Manipulability (log)",
        &[with_zero],
        &[("threshold", 1e-2), ("never shown", -1.0)],
        &axes,
        true,
    )
    .expect("log time series");
    check(
        &files,
        DEFAULT_SIZE,
        &["Manipulability (log)", "M", "threshold"],
        "kind,label,x,y",
        4 + 2,
    );
}

#[test]
fn loglog_fit_recovers_a_known_exponent() {
    let dir = out_dir("loglog");
    let exact = Series::new(
        "y = 3 x^1.5",
        (1..=12)
            .map(|k| {
                let x = 2f64.powi(k);
                (x, 3.0 * x.powf(1.5))
            })
            .collect(),
    );
    let noisy = Series::new(
        "quadratic, with a zero",
        vec![
            (0.0, 1.0),
            (1.0, 2.1),
            (2.0, 7.9),
            (4.0, 32.5),
            (8.0, 127.0),
        ],
    );
    let axes = Axes::new("N vertices (1)", "solve time (s)");
    let out = loglog_fit(
        &dir,
        "scaling",
        "Solve time scaling",
        &[exact, noisy],
        &axes,
    )
    .expect("loglog figure");
    assert_eq!(out.fits.len(), 2);
    let fit = &out.fits[0];
    assert_eq!(fit.label, "y = 3 x^1.5");
    assert!((fit.slope - 1.5).abs() < 1e-9, "slope {}", fit.slope);
    assert!(
        (fit.intercept - 3f64.log10()).abs() < 1e-9,
        "intercept {}",
        fit.intercept
    );
    assert!((out.fits[1].slope - 2.0).abs() < 0.05);
    check(
        &out.files,
        DEFAULT_SIZE,
        &[
            "Solve time scaling",
            "y = 3 x^1.5",
            "slope 1.500",
            "solve time (s)",
        ],
        "label,x,y,y_fit,slope,intercept",
        12 + 5,
    );
}

#[test]
fn loglog_fit_rejects_a_series_it_cannot_fit() {
    let dir = out_dir("loglog_bad");
    let single = Series::new("one point", vec![(1.0, 1.0), (0.0, 5.0)]);
    let err = loglog_fit(&dir, "bad", "t", &[single], &Axes::new("x (1)", "y (1)"))
        .expect_err("one usable point cannot be fitted");
    assert!(err.message.contains("one point"), "{err}");
}

#[test]
fn ellipses_writes_one_panel_per_instant() {
    let dir = out_dir("ellipses");
    let panels: Vec<EllipsePanel> = [0.0, 1.0, 2.0]
        .iter()
        .map(|&t: &f64| {
            let c = (1.0 + 0.1 * t, 1.7);
            EllipsePanel::new(
                format!("t = {t:.1} s"),
                vec![
                    Ellipse::new("nominal", c, [[0.3, 0.05 * t], [0.0, 0.2]]),
                    Ellipse::new("R1 failed", c, [[0.1, 0.0], [0.02 * t, 0.25]]),
                ],
            )
        })
        .collect();
    let axes = Axes::new("x (m)", "y (m)").with_size(1500, 600);
    let files = ellipses(&dir, "manip", "Manipulability ellipses", &panels, &axes)
        .expect("ellipses figure");
    check(
        &files,
        (1500, 600),
        &[
            "Manipulability ellipses",
            "t = 0.0 s",
            "t = 2.0 s",
            "nominal",
            "R1 failed",
        ],
        "panel,label,centre_x,centre_y,m11,m12,m21,m22,sigma_max,sigma_min,major_angle_rad",
        6,
    );
}

#[test]
fn unwritable_directory_is_a_figure_error() {
    let base = out_dir("unwritable");
    std::fs::create_dir_all(&base).expect("create test dir");
    let file = base.join("regular_file");
    std::fs::write(&file, "not a directory").expect("create regular file");
    let dir = file.join("figures");
    let series = [Series::new("s", vec![(0.0, 1.0), (1.0, 2.0)])];
    let axes = Axes::new("t (s)", "y (m)");
    let err: FigureError = time_series(&dir, "x", "t", &series, &[], &axes, false)
        .expect_err("a directory under a regular file cannot be created");
    assert_eq!(err.path, dir);
    let shown = err.to_string();
    assert!(!shown.contains('\n'), "message must be one line: {shown:?}");
    assert!(shown.contains("cannot create directory"), "{shown}");
}

#[test]
fn invalid_stem_and_size_are_figure_errors() {
    let dir = out_dir("invalid");
    let axes = Axes::new("x (m)", "y (m)");
    let err = regions(&dir, "a/b", "t", &[], &[], &[], &axes).expect_err("stem with separator");
    assert!(err.message.contains("stem"), "{err}");
    let tiny = axes.clone().with_size(10, 10);
    let err = regions(&dir, "ok", "t", &[], &[], &[], &tiny).expect_err("too small");
    assert!(err.message.contains("minimum"), "{err}");
}

#[test]
fn write_csv_writes_header_and_rows() {
    let dir = out_dir("csv");
    std::fs::create_dir_all(&dir).expect("create test dir");
    let path = dir.join("t.csv");
    let rows = vec![
        vec!["a".to_string(), "1".to_string()],
        vec!["b, c".to_string(), "2".to_string()],
    ];
    write_csv(&path, &["label", "value"], &rows).expect("csv");
    let text = std::fs::read_to_string(&path).expect("read csv");
    assert_eq!(text, "label,value\na,1\n\"b, c\",2\n");
    let err = write_csv(&path, &["label"], &rows).expect_err("row width mismatch");
    assert!(err.message.contains("row 0"), "{err}");
}
