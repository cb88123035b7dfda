//! Reference paths and tracking error (docs/conventions.md §3): the square path and the distance from a
//! traced path to a closed polyline.

use nalgebra::DVector;

/// A closed polyline of goals visited in turn; a corner counts as reached within `tolerance`.
#[derive(Debug, Clone, PartialEq)]
pub struct SquarePath {
    /// Corners in visiting order (D entries each, m).
    pub corners: Vec<DVector<f64>>,
    /// Distance at which a corner is reached (m). Default: 5 mm.
    pub tolerance: f64,
}

impl SquarePath {
    /// The standard square (docs/conventions.md §3): side `side` (m) centred on `centre`, in the x–y plane (for 3D trusses
    /// the horizontal plane at the centre's height), visited counter-clockwise from the
    /// lower-left corner and closed by returning to it.
    pub fn centred(centre: &DVector<f64>, side: f64) -> Self {
        let h = side / 2.0;
        let offsets = [(-h, -h), (h, -h), (h, h), (-h, h), (-h, -h)];
        let corners = offsets
            .iter()
            .map(|&(dx, dy)| {
                let mut c = centre.clone();
                c[0] += dx;
                c[1] += dy;
                c
            })
            .collect();
        Self {
            corners,
            tolerance: 0.005,
        }
    }

    /// Distance (m) from `p` to the closed polyline through the corners.
    pub fn distance(&self, p: &DVector<f64>) -> f64 {
        self.corners
            .windows(2)
            .map(|w| point_segment_distance(p, &w[0], &w[1]))
            .fold(f64::INFINITY, f64::min)
    }

    /// Root-mean-square distance (m) from the traced points to the polyline.
    pub fn rmse(&self, traced: &[DVector<f64>]) -> f64 {
        if traced.is_empty() {
            return 0.0;
        }
        let sum: f64 = traced.iter().map(|p| self.distance(p).powi(2)).sum();
        (sum / traced.len() as f64).sqrt()
    }
}

/// Distance from `p` to the segment [a, b].
pub fn point_segment_distance(p: &DVector<f64>, a: &DVector<f64>, b: &DVector<f64>) -> f64 {
    let ab = b - a;
    let len2 = ab.norm_squared();
    let t = if len2 > 0.0 {
        ((p - a).dot(&ab) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (p - (a + ab * t)).norm()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn distance_to_the_square() {
        let sq = SquarePath::centred(&DVector::from_vec(vec![0.0, 0.0]), 2.0);
        // Centre: 1 m from every side.
        assert!((sq.distance(&DVector::from_vec(vec![0.0, 0.0])) - 1.0).abs() < 1e-15);
        // Outside a corner: Euclidean distance to the corner.
        assert!((sq.distance(&DVector::from_vec(vec![2.0, 2.0])) - 2f64.sqrt()).abs() < 1e-15);
        // On a side: zero.
        assert!(sq.distance(&DVector::from_vec(vec![1.0, 0.3])) < 1e-15);
        let traced = vec![
            DVector::from_vec(vec![1.1, 0.0]),
            DVector::from_vec(vec![0.0, 0.9]),
        ];
        assert!((sq.rmse(&traced) - 0.1).abs() < 1e-12);
    }

    #[test]
    fn three_d_square_keeps_height() {
        let sq = SquarePath::centred(&DVector::from_vec(vec![1.0, 0.5, 0.9]), 0.45);
        assert!(sq.corners.iter().all(|c| c[2] == 0.9));
        assert_eq!(sq.corners.first(), sq.corners.last());
    }
}
