//! Summary statistics over problems: the shifted geometric mean of times, Dolan–Moré
//! performance profiles and the wins table.
//!
//! **Performance profile** (Dolan and Moré, 2002). For problem p and backend s with time
//! t_ps on a success, the ratio is r_ps = t_ps / min_s' t_ps' over the backends that
//! succeeded on p (∞ on a failure). ρ_s(τ) is the fraction of the problems s supports with
//! r_ps ≤ τ: a non-decreasing step function, ρ_s(1) the fraction on which s was fastest and
//! ρ_s(∞) its success rate. It is given by its breakpoints: τ = 1 and every distinct finite
//! ratio of s, increasing, each with ρ_s there.

/// One backend on one problem, for the statistics.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Cell {
    /// Succeeded in this time (µs).
    Solved(f64),
    /// Failed (charged the time limit in the shifted geometric mean).
    Failed,
    /// The backend cannot express the problem: left out of its statistics.
    Unsupported,
}

/// exp(mean ln(tᵢ + shift)) − shift, None for no sample or a non-finite one.
pub fn shifted_geometric_mean(times_us: &[f64], shift: f64) -> Option<f64> {
    if times_us.is_empty() || times_us.iter().any(|t| !t.is_finite() || *t + shift <= 0.0) {
        return None;
    }
    let mean = times_us.iter().map(|t| (t + shift).ln()).sum::<f64>() / times_us.len() as f64;
    Some(mean.exp() - shift)
}

/// The performance profile of every backend: `cells[s][p]` is backend s on problem p (every
/// row the same length). Returns per backend the breakpoints (τ, ρ_s(τ)) (module
/// documentation); `[(1, 0)]` for a backend that supports no problem.
pub fn performance_profile(cells: &[Vec<Cell>]) -> Vec<Vec<(f64, f64)>> {
    let problems = cells.iter().map(Vec::len).max().unwrap_or(0);
    let best: Vec<Option<f64>> = (0..problems)
        .map(|p| {
            cells
                .iter()
                .filter_map(|row| match row.get(p) {
                    Some(Cell::Solved(t)) => Some(t.max(f64::MIN_POSITIVE)),
                    _ => None,
                })
                .min_by(f64::total_cmp)
        })
        .collect();
    cells
        .iter()
        .map(|row| {
            let supported = row.iter().filter(|c| **c != Cell::Unsupported).count();
            if supported == 0 {
                return vec![(1.0, 0.0)];
            }
            let mut ratios: Vec<f64> = row
                .iter()
                .enumerate()
                .filter_map(|(p, c)| match (c, best[p]) {
                    (Cell::Solved(t), Some(b)) => Some((t.max(f64::MIN_POSITIVE) / b).max(1.0)),
                    _ => None,
                })
                .collect();
            ratios.sort_by(f64::total_cmp);
            let mut points = vec![(1.0, 0.0)];
            for (i, r) in ratios.iter().enumerate() {
                let rho = (i + 1) as f64 / supported as f64;
                match points.last_mut() {
                    Some(last) if last.0 == *r => last.1 = rho,
                    _ => points.push((*r, rho)),
                }
            }
            points
        })
        .collect()
}

/// ρ_s(τ) from a profile's breakpoints.
pub fn profile_at(points: &[(f64, f64)], tau: f64) -> f64 {
    points
        .iter()
        .take_while(|(t, _)| *t <= tau)
        .last()
        .map_or(0.0, |p| p.1)
}

/// Problems each backend won: it succeeded and was fastest (ties to the earlier backend).
pub fn wins(cells: &[Vec<Cell>]) -> Vec<usize> {
    let problems = cells.iter().map(Vec::len).max().unwrap_or(0);
    let mut wins = vec![0; cells.len()];
    for p in 0..problems {
        let winner = cells
            .iter()
            .enumerate()
            .filter_map(|(s, row)| match row.get(p) {
                Some(Cell::Solved(t)) => Some((s, *t)),
                _ => None,
            })
            .min_by(|a, b| a.1.total_cmp(&b.1).then(a.0.cmp(&b.0)));
        if let Some((s, _)) = winner {
            wins[s] += 1;
        }
    }
    wins
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_shifted_geometric_mean_of_equal_times_is_that_time() {
        let g = shifted_geometric_mean(&[5.0, 5.0, 5.0], 10.0).expect("mean");
        assert!((g - 5.0).abs() <= 1e-12);
        // exp(mean(ln 10, ln 1000)) − 10 = 100 − 10.
        let g = shifted_geometric_mean(&[0.0, 990.0], 10.0).expect("mean");
        assert!((g - 90.0).abs() <= 1e-9, "{g}");
        assert_eq!(shifted_geometric_mean(&[], 10.0), None);
    }

    #[test]
    fn profile_at_reads_the_step_function() {
        let p = [(1.0, 0.25), (2.0, 0.5), (4.0, 0.75)];
        assert_eq!(profile_at(&p, 0.5), 0.0);
        assert_eq!(profile_at(&p, 1.0), 0.25);
        assert_eq!(profile_at(&p, 3.9), 0.5);
        assert_eq!(profile_at(&p, 1e9), 0.75);
    }
}
