//! Figures for reports and papers: data in, files out.
//!
//! Every function takes plain `f64` data (so it does not depend on the rest of the crate) and
//! writes three files into a directory, creating it if missing:
//!
//! - `<stem>.svg`: the vector figure (text as `<text>` elements, searchable);
//! - `<stem>.png`: the same figure rasterised, for quick viewing;
//! - `<stem>.csv`: the data behind it, with a header row.
//!
//! Text is drawn with DejaVu Sans, embedded in the binary (`assets/DejaVuSans.ttf`) and
//! registered on first use: no system font library is needed at build or run time.
//!
//! | function | shows |
//! |---|---|
//! | [`paths_with_band`] | traced paths, mean ± 1σ band, against a dashed reference polyline |
//! | [`regions`] | workspace polygons over the truss, with markers |
//! | [`time_series`] | y(t) curves with horizontal threshold lines, optionally log y |
//! | [`loglog_fit`] | scaling data on log–log axes with a fitted power law per series |
//! | [`ellipses`] | manipulability ellipses, one panel per instant |
//!
//! Units are the caller's: axis labels are passed in, with their units, e.g. `"x (m)"`.
//! Every failure (unwritable directory, invalid input, drawing error) is a [`FigureError`]
//! whose message is one line.
//!
//! # Example
//!
//! ```no_run
//! use std::path::Path;
//! use truss_ctl::figures::{time_series, Axes, Series};
//!
//! let sigma = Series::new("σ_crit", vec![(0.0, 0.31), (1.0, 0.27), (2.0, 0.22)]);
//! let files = time_series(
//!     Path::new("out/figures"),
//!     "sigma_crit",
//!     "Critical singular value along the square path",
//!     &[sigma],
//!     &[("σ_min", 0.05)],
//!     &Axes::new("t (s)", "σ_crit (1)"),
//!     false,
//! )?;
//! println!("wrote {}", files.svg.display());
//! # Ok::<(), truss_ctl::figures::FigureError>(())
//! ```

mod csv;
mod ellipses;
mod loglog;
mod paths;
mod regions;
mod render;
mod time_series;

use std::path::PathBuf;

pub use csv::write_csv;
pub use ellipses::{ellipses, Ellipse, EllipsePanel};
pub use loglog::{fit_power_law, loglog_fit, LogLogFigure, PowerLawFit};
pub use paths::{paths_with_band, PathSeries};
pub use regions::{regions, Region};
pub use time_series::time_series;

/// A line segment between two points (x, y), in axis units (m).
pub type Segment = ((f64, f64), (f64, f64));

/// Default figure size, width × height (px).
pub const DEFAULT_SIZE: (u32, u32) = (1000, 800);

/// The shared palette: 12 distinct colours (sRGB, 0–255), the Tableau 10 set with its grey
/// replaced by navy, plus teal and gold. Series `i` gets colour `i mod 12` (see [`palette`]).
pub const PALETTE: [(u8, u8, u8); 12] = [
    (31, 119, 180),  // blue
    (255, 127, 14),  // orange
    (44, 160, 44),   // green
    (214, 39, 40),   // red
    (148, 103, 189), // purple
    (140, 86, 75),   // brown
    (227, 119, 194), // pink
    (188, 189, 34),  // olive
    (23, 190, 207),  // cyan
    (31, 30, 110),   // navy
    (0, 110, 110),   // teal
    (230, 171, 2),   // gold
];

/// Colour number `index` of [`PALETTE`], wrapping around.
pub fn palette(index: usize) -> (u8, u8, u8) {
    PALETTE[index % PALETTE.len()]
}

/// A figure could not be written. `path` is the file (or directory) concerned; for invalid
/// input it is the figure's path without extension, `<dir>/<stem>`.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("figure {}: {message}", path.display())]
pub struct FigureError {
    /// File or directory that could not be written, or `<dir>/<stem>` for invalid input.
    pub path: PathBuf,
    /// What went wrong, on one line.
    pub message: String,
}

impl FigureError {
    /// An error about `path`; newlines in `message` are folded so it stays on one line.
    pub fn new(path: impl Into<PathBuf>, message: impl Into<String>) -> Self {
        let message: String = message.into();
        Self {
            path: path.into(),
            message: message.split_whitespace().collect::<Vec<_>>().join(" "),
        }
    }
}

/// The three files a figure function wrote.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FigureFiles {
    /// `<dir>/<stem>.svg`.
    pub svg: PathBuf,
    /// `<dir>/<stem>.png`.
    pub png: PathBuf,
    /// `<dir>/<stem>.csv`.
    pub csv: PathBuf,
}

/// A named data series of (x, y) points, in the caller's units.
#[derive(Debug, Clone, PartialEq)]
pub struct Series {
    /// Legend label.
    pub label: String,
    /// Points (x, y), drawn in order as a polyline.
    pub points: Vec<(f64, f64)>,
}

impl Series {
    /// A series labelled `label`.
    pub fn new(label: impl Into<String>, points: Vec<(f64, f64)>) -> Self {
        Self {
            label: label.into(),
            points,
        }
    }
}

/// Corner of the plot where the legend box goes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum LegendPosition {
    /// Top left.
    UpperLeft,
    /// Top right (default).
    #[default]
    UpperRight,
    /// Bottom left.
    LowerLeft,
    /// Bottom right.
    LowerRight,
}

/// Axis labels and layout shared by all figure kinds.
#[derive(Debug, Clone, PartialEq)]
pub struct Axes {
    /// Horizontal axis label with unit, e.g. `"x (m)"`.
    pub x_label: String,
    /// Vertical axis label with unit, e.g. `"y (m)"`.
    pub y_label: String,
    /// One data unit is as long on x as on y (geometry plots). Default `false`; the
    /// ranges are widened, never cropped. [`ellipses`] always uses equal aspect.
    pub equal_aspect: bool,
    /// Image size, width × height (px). Default [`DEFAULT_SIZE`] = 1000 × 800.
    pub size: (u32, u32),
    /// Legend corner. Default [`LegendPosition::UpperRight`].
    pub legend: LegendPosition,
}

impl Axes {
    /// Axes labelled `x_label`, `y_label` (with units), default size, free aspect ratio.
    pub fn new(x_label: impl Into<String>, y_label: impl Into<String>) -> Self {
        Self {
            x_label: x_label.into(),
            y_label: y_label.into(),
            equal_aspect: false,
            size: DEFAULT_SIZE,
            legend: LegendPosition::default(),
        }
    }

    /// The same axes with equal aspect ratio (one metre on x is as long as one on y).
    pub fn with_equal_aspect(mut self) -> Self {
        self.equal_aspect = true;
        self
    }

    /// The same axes with image size `width` × `height` (px).
    pub fn with_size(mut self, width: u32, height: u32) -> Self {
        self.size = (width, height);
        self
    }

    /// The same axes with the legend in corner `legend`.
    pub fn with_legend(mut self, legend: LegendPosition) -> Self {
        self.legend = legend;
        self
    }
}
