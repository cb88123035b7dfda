//! `truss inspect`: a truss at its nominal pose (docs/conventions.md §5) — vertices, tubes, edges, rollers,
//! the rigidity margin σ_crit, the target's manipulability and anisotropy, and the
//! forward-kinematics Jacobian J (docs/conventions.md §1).

use std::io::Write;

use clap::Args;
use serde::Serialize;
use truss_model::{condition_number, manipulability, RigiditySpectrum, Truss, CLUSTER_TOL};

use super::{CommonArgs, Table};
use crate::cli::CliError;

const AXES: [&str; 3] = ["x", "y", "z"];

/// Arguments of `truss inspect`.
#[derive(Debug, Clone, Default, Args)]
pub struct InspectArgs {
    /// Truss selection and output options.
    #[command(flatten)]
    pub common: CommonArgs,
}

/// Everything `truss inspect` reports, at the nominal pose; its JSON form is the command's
/// `--json` output. Lengths and positions in m; labels as in the truss (vertices), T1…
/// (tubes), R1… (active rollers), all 1-based.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct InspectReport {
    /// Truss name.
    pub name: String,
    /// Dimension D.
    pub dim: usize,
    /// Target vertex label.
    pub target: String,
    /// Fixed coordinates, `LABEL.AXIS`, in A_fixed row order.
    pub fixed: Vec<String>,
    /// Vertices in index order.
    pub vertices: Vec<VertexReport>,
    /// Tubes in order T1, T2, ….
    pub triangles: Vec<TriangleReport>,
    /// Edges in the documented order (docs/conventions.md §1) (the rows of R and Bᵀ).
    pub edges: Vec<EdgeReport>,
    /// Active rollers in triangle order, corner order (the columns of J).
    pub rollers: Vec<RollerReport>,
    /// σ_crit of R at the nominal pose (docs/conventions.md §1).
    pub sigma_crit: f64,
    /// How many singular values of R coincide with σ_crit (within the library's
    /// `CLUSTER_TOL`); 1 when σ_crit is simple.
    pub sigma_cluster: usize,
    /// Manipulability sqrt(det(J_t J_tᵀ)) of the target's task Jacobian.
    pub manipulability: f64,
    /// cond(J_t) = σ_max/σ_min; JSON `null` when J_t has lost rank (infinite).
    pub condition_number: f64,
    /// J: D·N rows (in `jacobian_rows` order) × active rollers, metres of joint motion per
    /// metre of roller travel.
    pub jacobian: Vec<Vec<f64>>,
    /// Row labels of `jacobian`: `LABEL.AXIS` for each coordinate of x.
    pub jacobian_rows: Vec<String>,
    /// True when J was obtained by least squares ([R; A_fixed] has more rows than columns,
    /// an over-braced truss).
    pub jacobian_least_squares: bool,
}

/// A vertex of [`InspectReport`].
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct VertexReport {
    /// Label.
    pub label: String,
    /// Nominal position, D coordinates, m.
    pub position: Vec<f64>,
    /// Axes of this vertex that are pinned (`x`, `y`, `z`).
    pub fixed: Vec<String>,
}

/// A tube of [`InspectReport`].
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TriangleReport {
    /// `T1`, `T2`, ….
    pub label: String,
    /// Corner vertex labels in tube order.
    pub corners: Vec<String>,
    /// Corners with a passive roller.
    pub passive: Vec<String>,
    /// Tube perimeter, m.
    pub perimeter: f64,
}

/// An edge of [`InspectReport`].
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EdgeReport {
    /// The two vertex labels (a, b): the row of R carries +n_e at a.
    pub vertices: [String; 2],
    /// The tube the edge belongs to (`T1`, …).
    pub triangle: String,
    /// Nominal length, m.
    pub length: f64,
}

/// An active roller of [`InspectReport`].
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RollerReport {
    /// `R1`, `R2`, ….
    pub label: String,
    /// The tube it drives (`T1`, …).
    pub triangle: String,
    /// The vertex it sits at.
    pub vertex: String,
    /// The edge that lengthens under positive ḋ: (vertex, next corner), leaving the vertex.
    pub lengthens: [String; 2],
    /// The edge that shortens under positive ḋ: (previous corner, vertex), arriving at it.
    pub shortens: [String; 2],
}

impl InspectReport {
    /// Compute the report at the truss's nominal pose.
    pub fn new(truss: &Truss) -> Result<Self, CliError> {
        let x = truss.nominal_pose();
        let labels = truss.labels();
        let dim = truss.dim();
        let axis = |v: usize, k: usize| format!("{}.{}", labels[v], AXES[k]);
        let edge_ends = |e: usize| {
            let edge = truss.edges()[e];
            [labels[edge.a].clone(), labels[edge.b].clone()]
        };
        let spectrum = RigiditySpectrum::new(truss, x)?;
        let jacobian = truss.jacobian(x)?;
        let task = truss.task_jacobian(&jacobian.matrix);
        let lengths = truss.nominal_lengths();
        Ok(Self {
            name: truss.name().to_string(),
            dim,
            target: labels[truss.target()].clone(),
            fixed: truss
                .fixed()
                .iter()
                .map(|f| axis(f.vertex, f.axis))
                .collect(),
            vertices: (0..truss.num_vertices())
                .map(|v| VertexReport {
                    label: labels[v].clone(),
                    position: truss.position(x, v).to_vec(),
                    fixed: truss
                        .fixed()
                        .iter()
                        .filter(|f| f.vertex == v)
                        .map(|f| AXES[f.axis].to_string())
                        .collect(),
                })
                .collect(),
            triangles: truss
                .triangles()
                .iter()
                .enumerate()
                .map(|(t, tri)| TriangleReport {
                    label: format!("T{}", t + 1),
                    corners: tri.vertices.iter().map(|&v| labels[v].clone()).collect(),
                    passive: (0..3)
                        .filter(|&k| !tri.active[k])
                        .map(|k| labels[tri.vertices[k]].clone())
                        .collect(),
                    perimeter: truss.perimeter(t),
                })
                .collect(),
            edges: truss
                .edges()
                .iter()
                .enumerate()
                .map(|(e, edge)| EdgeReport {
                    vertices: [labels[edge.a].clone(), labels[edge.b].clone()],
                    triangle: format!("T{}", edge.triangle + 1),
                    length: lengths[e],
                })
                .collect(),
            rollers: truss
                .rollers()
                .iter()
                .enumerate()
                .map(|(i, r)| RollerReport {
                    label: Truss::roller_label(i),
                    triangle: format!("T{}", r.triangle + 1),
                    vertex: labels[r.vertex].clone(),
                    lengthens: edge_ends(r.edge_out),
                    shortens: edge_ends(r.edge_in),
                })
                .collect(),
            sigma_crit: spectrum.sigma_crit(),
            sigma_cluster: spectrum.cluster(CLUSTER_TOL),
            manipulability: manipulability(&task),
            condition_number: condition_number(&task),
            jacobian: jacobian
                .matrix
                .row_iter()
                .map(|row| row.iter().copied().collect())
                .collect(),
            jacobian_rows: (0..truss.num_vertices())
                .flat_map(|v| (0..dim).map(move |k| (v, k)))
                .map(|(v, k)| axis(v, k))
                .collect(),
            jacobian_least_squares: jacobian.least_squares,
        })
    }

    /// The human-readable summary printed without `--json`.
    pub fn to_text(&self) -> String {
        let mut s = format!(
            "{}: {}D truss, {} vertices, {} tubes, {} edges, {} active rollers\n",
            self.name,
            self.dim,
            self.vertices.len(),
            self.triangles.len(),
            self.edges.len(),
            self.rollers.len()
        );
        s += &format!("target {}; fixed {}\n", self.target, self.fixed.join(", "));

        let axes = &AXES[..self.dim];
        let mut header = vec!["vertex".to_string()];
        header.extend(axes.iter().map(|a| format!("{a} (m)")));
        header.push("fixed".into());
        let header: Vec<&str> = header.iter().map(String::as_str).collect();
        let mut numeric = vec![false];
        numeric.extend(axes.iter().map(|_| true));
        numeric.push(false);
        let mut t = Table::new(&header, &numeric);
        for v in &self.vertices {
            let mut row = vec![v.label.clone()];
            row.extend(v.position.iter().map(|c| fixed(*c, 6)));
            row.push(v.fixed.join(" "));
            t.row(row);
        }
        s += &format!("\n{}", t.render(2));

        let mut t = Table::new(
            &["tube", "corners", "passive", "perimeter (m)"],
            &[false, false, false, true],
        );
        for tri in &self.triangles {
            t.row(vec![
                tri.label.clone(),
                tri.corners.join(" "),
                tri.passive.join(" "),
                fixed(tri.perimeter, 6),
            ]);
        }
        s += &format!("\n{}", t.render(2));

        let mut t = Table::new(
            &["edge", "vertices", "tube", "length (m)"],
            &[false, false, false, true],
        );
        for (e, edge) in self.edges.iter().enumerate() {
            t.row(vec![
                format!("E{}", e + 1),
                edge.vertices.join("→"),
                edge.triangle.clone(),
                fixed(edge.length, 6),
            ]);
        }
        s += &format!("\n{}", t.render(2));

        let mut t = Table::new(
            &["roller", "tube", "at", "+ḋ lengthens", "+ḋ shortens"],
            &[false; 5],
        );
        for r in &self.rollers {
            t.row(vec![
                r.label.clone(),
                r.triangle.clone(),
                r.vertex.clone(),
                r.lengthens.join("→"),
                r.shortens.join("→"),
            ]);
        }
        s += &format!("\n{}", t.render(2));

        let repeated = if self.sigma_cluster > 1 {
            format!("  (repeated {}×)", self.sigma_cluster)
        } else {
            String::new()
        };
        let cond = if self.condition_number.is_finite() {
            format!("{:.6}", self.condition_number)
        } else {
            "inf (task Jacobian has lost rank)".to_string()
        };
        let mut t = Table::headless(&[false, false]);
        t.row(vec![
            "sigma_crit".into(),
            format!("{:.6}{repeated}", self.sigma_crit),
        ]);
        t.row(vec![
            format!("manipulability ({})", self.target),
            format!("{:.6}", self.manipulability),
        ]);
        t.row(vec!["condition number".into(), cond]);
        s += &format!("\n{}", t.render(0));

        let solve = if self.jacobian_least_squares {
            ", least squares"
        } else {
            ""
        };
        s += &format!(
            "\njacobian J ({} × {}{solve}; m of joint motion per m of roller travel)\n",
            self.jacobian.len(),
            self.rollers.len()
        );
        let mut header = vec!["coord"];
        header.extend(self.rollers.iter().map(|r| r.label.as_str()));
        let mut numeric = vec![true; header.len()];
        numeric[0] = false;
        let mut t = Table::new(&header, &numeric);
        for (label, row) in self.jacobian_rows.iter().zip(&self.jacobian) {
            let mut cells = vec![label.clone()];
            cells.extend(row.iter().map(|v| fixed(*v, 4)));
            t.row(cells);
        }
        s += &t.render(2);
        s
    }

    /// The CSV files written with `--out DIR`: (file name, contents).
    pub fn to_csv(&self) -> Vec<(&'static str, String)> {
        let axes = &AXES[..self.dim];
        let columns: Vec<String> = axes.iter().map(|a| format!("{a}_m")).collect();
        let mut vertices = format!("vertex,{},fixed\n", columns.join(","));
        for v in &self.vertices {
            let coords: Vec<String> = v.position.iter().map(|c| c.to_string()).collect();
            vertices += &format!("{},{},{}\n", v.label, coords.join(","), v.fixed.join(" "));
        }
        let mut edges = String::from("edge,a,b,tube,length_m\n");
        for (e, edge) in self.edges.iter().enumerate() {
            edges += &format!(
                "E{},{},{},{},{}\n",
                e + 1,
                edge.vertices[0],
                edge.vertices[1],
                edge.triangle,
                edge.length
            );
        }
        let mut rollers = String::from("roller,tube,vertex,lengthens,shortens\n");
        for r in &self.rollers {
            rollers += &format!(
                "{},{},{},{},{}\n",
                r.label,
                r.triangle,
                r.vertex,
                r.lengthens.join(" "),
                r.shortens.join(" ")
            );
        }
        let mut jacobian = format!(
            "coord,{}\n",
            self.rollers
                .iter()
                .map(|r| r.label.as_str())
                .collect::<Vec<_>>()
                .join(",")
        );
        for (label, row) in self.jacobian_rows.iter().zip(&self.jacobian) {
            let cells: Vec<String> = row.iter().map(|v| v.to_string()).collect();
            jacobian += &format!("{label},{}\n", cells.join(","));
        }
        let summary = format!(
            "quantity,value\nsigma_crit,{}\nsigma_cluster,{}\nmanipulability,{}\ncondition_number,{}\n",
            self.sigma_crit, self.sigma_cluster, self.manipulability, self.condition_number
        );
        vec![
            ("inspect-vertices.csv", vertices),
            ("inspect-edges.csv", edges),
            ("inspect-rollers.csv", rollers),
            ("inspect-jacobian.csv", jacobian),
            ("inspect-summary.csv", summary),
        ]
    }
}

/// `value` with `decimals` decimals, without the sign of a value that rounds to zero.
fn fixed(value: f64, decimals: usize) -> String {
    let s = format!("{value:.decimals$}");
    match s.strip_prefix('-') {
        Some(rest) if rest.chars().all(|c| c == '0' || c == '.') => rest.to_string(),
        _ => s,
    }
}

/// Run `truss inspect`.
pub fn run(args: &InspectArgs, out: &mut dyn Write) -> Result<(), CliError> {
    let truss = args.common.truss.load()?;
    let report = InspectReport::new(&truss)?;
    let mut written = Vec::new();
    if let Some(dir) = &args.common.out {
        for (name, contents) in report.to_csv() {
            written.push(super::write_output_file(dir, name, &contents)?);
        }
    }
    args.common.print(out, &report, || {
        let mut text = report.to_text();
        for path in &written {
            text += &format!("wrote {}\n", path.display());
        }
        text
    })
}
