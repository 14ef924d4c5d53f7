//! Convex hulls of planar point sets (Andrew's monotone chain) and polygon areas (shoelace),
//! for the outline of each plane (ALGORITHMS.md §7.3).

use glam::{DVec2, DVec3};

/// The convex hull of `points`, counter-clockwise, without collinear points; fewer than three
/// distinct points give what there is.
pub fn convex_hull(mut points: Vec<DVec2>) -> Vec<DVec2> {
    points.sort_unstable_by(|a, b| a.x.total_cmp(&b.x).then(a.y.total_cmp(&b.y)));
    points.dedup();
    if points.len() < 3 {
        return points;
    }
    let cross = |o: DVec2, a: DVec2, b: DVec2| (a - o).perp_dot(b - o);
    let mut hull: Vec<DVec2> = Vec::with_capacity(points.len() + 1);
    for pass in 0..2 {
        let start = hull.len();
        let ordered: Box<dyn Iterator<Item = &DVec2>> = if pass == 0 {
            Box::new(points.iter())
        } else {
            Box::new(points.iter().rev())
        };
        for &p in ordered {
            while hull.len() >= start + 2
                && cross(hull[hull.len() - 2], hull[hull.len() - 1], p) <= 0.0
            {
                hull.pop();
            }
            hull.push(p);
        }
        // The last point of each chain is the first of the other.
        hull.pop();
    }
    // Rounding bends straight edges by a hair: drop vertices where the outline does not turn.
    let mut i = 0;
    while hull.len() > 3 && i < hull.len() {
        let n = hull.len();
        let (o, a, b) = (hull[(i + n - 1) % n], hull[i], hull[(i + 1) % n]);
        if cross(o, a, b).abs() <= 1e-9 * (a - o).length() * (b - o).length() {
            hull.remove(i);
            i = i.saturating_sub(1);
        } else {
            i += 1;
        }
    }
    hull
}

/// The area of a simple polygon (m²), positive when counter-clockwise.
pub fn signed_area(polygon: &[DVec2]) -> f64 {
    let n = polygon.len();
    (0..n)
        .map(|i| polygon[i].perp_dot(polygon[(i + 1) % n]))
        .sum::<f64>()
        / 2.0
}

/// Two unit vectors spanning the plane with unit normal `normal`, so that (e1, e2, normal) is
/// right-handed.
pub fn plane_basis(normal: DVec3) -> (DVec3, DVec3) {
    let e1 = normal.any_orthonormal_vector();
    (e1, normal.cross(e1))
}

/// The convex hull of 3D points on (or near) the plane through `origin` with unit `normal`,
/// as 3D points on the plane, in order round it.
pub fn plane_hull(points: &[DVec3], origin: DVec3, normal: DVec3) -> Vec<DVec3> {
    let (e1, e2) = plane_basis(normal);
    let flat = points
        .iter()
        .map(|p| {
            let d = *p - origin;
            DVec2::new(d.dot(e1), d.dot(e2))
        })
        .collect();
    convex_hull(flat)
        .into_iter()
        .map(|q| origin + e1 * q.x + e2 * q.y)
        .collect()
}

/// The area of a planar 3D polygon (m²).
pub fn polygon_area_3d(polygon: &[DVec3]) -> f64 {
    let n = polygon.len();
    if n < 3 {
        return 0.0;
    }
    let mut sum = DVec3::ZERO;
    for i in 0..n {
        sum += polygon[i].cross(polygon[(i + 1) % n]);
    }
    sum.length() / 2.0
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_hull_of_a_square_with_inner_points_is_its_corners_anticlockwise() {
        let mut points = vec![
            DVec2::new(0.0, 0.0),
            DVec2::new(1.0, 0.0),
            DVec2::new(1.0, 1.0),
            DVec2::new(0.0, 1.0),
            DVec2::new(0.5, 0.5),
            DVec2::new(0.5, 0.0),
            DVec2::new(0.2, 0.7),
        ];
        points.push(points[2]);
        let hull = convex_hull(points);
        assert_eq!(hull.len(), 4, "{hull:?}");
        assert!((signed_area(&hull) - 1.0).abs() < 1e-12);
    }

    #[test]
    fn a_tilted_square_keeps_its_area_in_3d() {
        let normal = DVec3::new(1.0, 1.0, 1.0).normalize();
        let (e1, e2) = plane_basis(normal);
        let points: Vec<DVec3> = (0..=10)
            .flat_map(|i| (0..=10).map(move |j| (i, j)))
            .map(|(i, j)| e1 * (i as f64 * 0.2) + e2 * (j as f64 * 0.1))
            .collect();
        let hull = plane_hull(&points, DVec3::ZERO, normal);
        assert_eq!(hull.len(), 4, "{hull:?}");
        assert!((polygon_area_3d(&hull) - 2.0).abs() < 1e-9);
    }
}
