//! Failure sets and the regions computed for them, shared by the radial sweep
//! ([`crate::analysis::sweep`]), the reachability program ([`crate::analysis::reach`]) and
//! the workspace analysis ([`crate::analysis::workspace`]): which sets to analyse, their
//! labels, the impact ranking and the cumulative sets, and what every region offers
//! ([`RegionLike`]) and how the regions of one method are grouped ([`MethodResult`]).
//!
//! Roller indices are 0-based in computations (`failed`), 1-based in results (`rollers`,
//! "R1" …), as everywhere in the crate.

use serde::{Deserialize, Serialize};

use super::error::AnalysisError;

/// Which failure sets to analyse besides the nominal robot.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
#[serde(rename_all = "lowercase")]
pub enum FailureScope {
    /// The nominal robot only.
    None,
    /// Every single roller failure (default).
    #[default]
    Single,
    /// Single failures (they give the ranking) and the cumulative sets in impact order.
    Cumulative,
    /// Every set the analysis defines: the same as cumulative.
    All,
}

impl FailureScope {
    /// Whether the single failures are analysed.
    pub(crate) fn singles(self) -> bool {
        self != FailureScope::None
    }
    /// Whether the cumulative sets are analysed.
    pub(crate) fn cumulative(self) -> bool {
        matches!(self, FailureScope::Cumulative | FailureScope::All)
    }
}

/// 1-based labels of 0-based roller indices.
pub(crate) fn labels(failed: &[usize]) -> Vec<usize> {
    failed.iter().map(|i| i + 1).collect()
}

/// The 0-based indices of the failure set with 1-based `labels`, sorted (as the cumulative
/// sets are), checked against a truss with `num_rollers` rollers: at least one label, each
/// in 1 … m, none twice. The error names the offending label.
pub fn failure_set(labels: &[usize], num_rollers: usize) -> Result<Vec<usize>, AnalysisError> {
    let bad = |reason: String| AnalysisError::config("broken", reason);
    if labels.is_empty() {
        return Err(bad("no roller given".into()));
    }
    let mut set = Vec::with_capacity(labels.len());
    for (k, &label) in labels.iter().enumerate() {
        if label == 0 || label > num_rollers {
            return Err(bad(format!(
                "roller {label} does not exist: the truss has {num_rollers} rollers, R1 … R{num_rollers}"
            )));
        }
        if labels[..k].contains(&label) {
            return Err(bad(format!("roller {label} is given twice")));
        }
        set.push(label - 1);
    }
    set.sort_unstable();
    Ok(set)
}

/// "R1+R4" for labels 1 and 4, "nominal" for none.
pub fn set_label(rollers: &[usize]) -> String {
    let indices: Vec<usize> = rollers.iter().map(|r| r.saturating_sub(1)).collect();
    truss_model::Truss::failure_set_label(&indices)
}

/// Roller indices (0-based) ordered least to most severe by the areas of their single
/// failure regions (`areas[i]` for roller i): largest area first, ties in index order.
pub fn impact_ranking(areas: &[f64]) -> Vec<usize> {
    let mut order: Vec<usize> = (0..areas.len()).collect();
    order.sort_by(|&a, &b| areas[b].total_cmp(&areas[a]).then(a.cmp(&b)));
    order
}

/// Cumulative sets from an impact order (0-based): the first two, three, … up to `max_size`.
pub(crate) fn cumulative_sets(order: &[usize], max_size: usize) -> Vec<Vec<usize>> {
    (2..=max_size.min(order.len()))
        .map(|k| {
            let mut s = order[..k].to_vec();
            s.sort_unstable();
            s
        })
        .collect()
}

/// Something with end points per direction.
pub trait RegionLike {
    /// Failed rollers, 1-based.
    fn rollers(&self) -> &[usize];
    /// Area (m²).
    fn area_m2(&self) -> f64;
    /// End points (x, y) in direction order (m).
    fn boundary(&self) -> Vec<(f64, f64)>;
    /// Distances along the rays (m), in direction order.
    fn reaches(&self) -> Vec<f64>;
}

/// [`RegionLike`] for region types that hold `rollers`, `area_m2` and `directions` with
/// `end` and `reach` (the sweep's and the program's).
macro_rules! region_like {
    ($($region:ty),*) => {$(
        impl $crate::analysis::regions::RegionLike for $region {
            fn rollers(&self) -> &[usize] {
                &self.rollers
            }
            fn area_m2(&self) -> f64 {
                self.area_m2
            }
            fn boundary(&self) -> Vec<(f64, f64)> {
                self.directions.iter().map(|d| d.end).collect()
            }
            fn reaches(&self) -> Vec<f64> {
                self.directions.iter().map(|d| d.reach).collect()
            }
        }
    )*};
}
pub(crate) use region_like;

/// The regions of one method: nominal, single failures, ranking, cumulative sets, and the
/// one failure set asked for by name (`broken`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MethodResult<R> {
    /// The nominal robot.
    pub nominal: R,
    /// One region per roller failing alone, R1 first (empty without single failures).
    pub single: Vec<R>,
    /// Roller labels (1-based), least to most severe single failure.
    pub ranking: Vec<usize>,
    /// Cumulative sets in the order of `cumulative_order`: sizes 2 … m − D.
    pub cumulative: Vec<R>,
    /// The impact order used to build the cumulative sets (1-based).
    pub cumulative_order: Vec<usize>,
    /// The failure set given by name (`WorkspaceConfig::broken`), when there is one.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub broken: Option<R>,
}

impl<R: RegionLike> MethodResult<R> {
    /// 100 · area / nominal area.
    pub fn preserved_pct(&self, region: &R) -> f64 {
        let a0 = self.nominal.area_m2();
        if a0 > 0.0 {
            100.0 * region.area_m2() / a0
        } else {
            f64::NAN
        }
    }

    /// Every region: nominal, single failures, cumulative sets, the named set.
    pub fn regions(&self) -> impl Iterator<Item = &R> {
        std::iter::once(&self.nominal)
            .chain(&self.single)
            .chain(&self.cumulative)
            .chain(&self.broken)
    }
}
