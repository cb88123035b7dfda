//! Planar polygons: the shoelace area of a workspace boundary.

/// Signed area of the polygon with vertices `boundary` (x, y) in order, closed implicitly
/// (m² for vertices in m): ½ Σ_k (x_k y_{k+1} − x_{k+1} y_k), the shoelace formula.
/// Positive for counter-clockwise order. Fewer than three vertices give 0.
pub fn signed_area(boundary: &[(f64, f64)]) -> f64 {
    let n = boundary.len();
    if n < 3 {
        return 0.0;
    }
    // Shift to the first vertex: the same area with less cancellation far from the origin.
    let (ox, oy) = boundary[0];
    let mut twice = 0.0;
    for k in 0..n {
        let (x0, y0) = boundary[k];
        let (x1, y1) = boundary[(k + 1) % n];
        twice += (x0 - ox) * (y1 - oy) - (x1 - ox) * (y0 - oy);
    }
    0.5 * twice
}

/// Area of the polygon `boundary` (m²): the absolute value of [`signed_area`].
pub fn area(boundary: &[(f64, f64)]) -> f64 {
    signed_area(boundary).abs()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unit_square_in_either_orientation() {
        let ccw = [(0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0)];
        assert_eq!(signed_area(&ccw), 1.0);
        let cw: Vec<(f64, f64)> = ccw.iter().rev().copied().collect();
        assert_eq!(signed_area(&cw), -1.0);
        assert_eq!(area(&cw), 1.0);
    }

    #[test]
    fn degenerate_inputs_have_no_area() {
        assert_eq!(area(&[]), 0.0);
        assert_eq!(area(&[(1.0, 2.0), (3.0, 4.0)]), 0.0);
        assert_eq!(area(&[(0.0, 0.0), (1.0, 1.0), (2.0, 2.0)]), 0.0);
    }
}
