//! The MBICP metric (Minguez, Montesano, Lamiraux 2006): the distance between two points is the
//! norm of the smallest rigid motion, rotations about the sensor weighted by L, that maps one onto
//! the other. Far points can then be matched along arcs about the sensor, which is what a small
//! rotation error does to them.

use glam::DVec2;

/// Squared approximate metric distance from `p` (relative to the sensor) to `q`, with rotation
/// weight `l` (m): |δ|² − (δ × p)² / (|p|² + L²), δ = q − p.
#[inline]
pub fn distance_squared(p: DVec2, q: DVec2, l: f64) -> f64 {
    let d = q - p;
    let k = p.length_squared() + l * l;
    let cross = d.x * p.y - d.y * p.x;
    d.length_squared() - cross * cross / k
}

/// The point of segment a–b nearest to `p` under the metric.
#[inline]
pub fn nearest_on_segment(p: DVec2, a: DVec2, b: DVec2, l: f64) -> DVec2 {
    let u = a - b;
    if u.length_squared() < 1e-18 {
        return a;
    }
    // Minimise (a − λu − p)ᵀ M (a − λu − p) with M = I − w wᵀ / K, w = (p.y, −p.x).
    let k = p.length_squared() + l * l;
    let w = DVec2::new(p.y, -p.x);
    let dq = a - p;
    let m = |x: DVec2, y: DVec2| x.dot(y) - x.dot(w) * y.dot(w) / k;
    let lambda = (m(u, dq) / m(u, u)).clamp(0.0, 1.0);
    a - u * lambda
}

/// One association for the least-squares step: a new point and its reference point, both
/// relative to the sensor origin, and a weight.
#[derive(Clone, Copy, Debug)]
pub struct Pair {
    /// The new point (moved by the current estimate).
    pub new: DVec2,
    /// The reference point it is matched to.
    pub reference: DVec2,
    /// Weight of the pair.
    pub weight: f64,
    /// Rotation weight L for this pair (m).
    pub l: f64,
}

/// The closed-form least-squares motion (x, y, θ) that best moves the new points onto their
/// references under the metric (linearised about the current estimate), or None if singular.
pub fn least_squares_step(pairs: &[Pair]) -> Option<(f64, f64, f64)> {
    let mut a = [[0.0f64; 3]; 3];
    let mut b = [0.0f64; 3];
    for pair in pairs {
        let (n, r, w) = (pair.new, pair.reference, pair.weight);
        let k = r.length_squared() + pair.l * pair.l;
        let ds = n.dot(r);
        let bs = n.x * r.y - n.y * r.x;
        a[0][0] += w * (1.0 - r.y * r.y / k);
        a[0][1] += w * (r.x * r.y / k);
        a[1][1] += w * (1.0 - r.x * r.x / k);
        a[0][2] += w * (-n.y + r.y * ds / k);
        a[1][2] += w * (n.x - r.x * ds / k);
        a[2][2] += w * (n.length_squared() - ds * ds / k);
        b[0] += w * (n.x - r.x - r.y * bs / k);
        b[1] += w * (n.y - r.y + r.x * bs / k);
        b[2] += w * (bs * (ds / k - 1.0));
    }
    a[1][0] = a[0][1];
    a[2][0] = a[0][2];
    a[2][1] = a[1][2];
    let m = glam::DMat3::from_cols(
        glam::DVec3::new(a[0][0], a[1][0], a[2][0]),
        glam::DVec3::new(a[0][1], a[1][1], a[2][1]),
        glam::DVec3::new(a[0][2], a[1][2], a[2][2]),
    );
    let det = m.determinant();
    let scale = a[0][0]
        .abs()
        .max(a[1][1].abs())
        .max(a[2][2].abs())
        .max(1e-12);
    if !det.is_finite() || det.abs() < 1e-12 * scale * scale * scale {
        return None;
    }
    let q = -(m.inverse() * glam::DVec3::from_array(b));
    Some((q.x, q.y, q.z))
}

/// How well the associations pin down translation: the ratio of the smaller to the larger
/// eigenvalue of the system's translational block (near 0 in a featureless corridor).
pub fn translation_conditioning(pairs: &[Pair]) -> f64 {
    let (mut a11, mut a12, mut a22) = (0.0, 0.0, 0.0);
    for pair in pairs {
        let r = pair.reference;
        let k = r.length_squared() + pair.l * pair.l;
        a11 += pair.weight * (1.0 - r.y * r.y / k);
        a12 += pair.weight * (r.x * r.y / k);
        a22 += pair.weight * (1.0 - r.x * r.x / k);
    }
    let (small, large) = crate::geom::symmetric_eigenvalues(a11, a12, a22);
    if large <= 0.0 {
        0.0
    } else {
        (small / large).max(0.0)
    }
}

/// Accelerates a slowly converging iteration (Besl and McKay's accelerated ICP): when a step
/// points the way the previous one did and is shorter, the remaining steps form a geometric
/// series, so jump to its sum. Plain ICP creeps along walls at a steady ratio; stopping it when
/// one step is small would leave it short of the optimum every scan, a bias that adds up.
pub fn accelerate(
    step: (f64, f64, f64),
    previous: Option<(f64, f64, f64)>,
    l: f64,
) -> (f64, f64, f64) {
    let Some(prev) = previous else { return step };
    let v = glam::DVec3::new(step.0, step.1, step.2 * l.max(0.1));
    let u = glam::DVec3::new(prev.0, prev.1, prev.2 * l.max(0.1));
    let (nv, nu) = (v.length(), u.length());
    if nv < 1e-12 || nu < 1e-12 || v.dot(u) < 0.95 * nv * nu {
        return step;
    }
    let ratio = nv / nu;
    if ratio >= 0.95 {
        return step;
    }
    let gain = (1.0 / (1.0 - ratio)).min(8.0);
    (step.0 * gain, step.1 * gain, step.2 * gain)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_metric_is_euclidean_for_large_l_and_cheap_along_arcs_for_small_l() {
        let p = DVec2::new(4.0, 0.0);
        let q = DVec2::new(4.0, 0.4);
        assert!((distance_squared(p, q, 1e6) - 0.16).abs() < 1e-6);
        // Hand computation with L = 2: δ = (0, 0.4), δ×p = −1.6, K = 16 + 4 = 20.
        assert!((distance_squared(p, q, 2.0) - (0.16 - 2.56 / 20.0)).abs() < 1e-12);
        // A radial displacement costs its full Euclidean length.
        let radial = DVec2::new(4.4, 0.0);
        assert!((distance_squared(p, radial, 2.0) - 0.16).abs() < 1e-12);
    }

    #[test]
    fn nearest_point_on_a_segment_under_the_metric() {
        let p = DVec2::new(2.0, 0.0);
        let (a, b) = (DVec2::new(2.5, -0.2), DVec2::new(2.5, 0.2));
        let c = nearest_on_segment(p, a, b, 1e6);
        assert!((c - DVec2::new(2.5, 0.0)).length() < 1e-9, "{c:?}");
        // Past its end, a segment's nearest point is that end.
        let beyond = nearest_on_segment(p, DVec2::new(2.5, 0.1), DVec2::new(2.5, 5.0), 1e6);
        assert!(
            (beyond - DVec2::new(2.5, 0.1)).length() < 1e-9,
            "{beyond:?}"
        );
    }

    #[test]
    fn the_step_recovers_a_small_known_motion() {
        // Reference points on three walls; the new points are the same points seen after the
        // sensor moved by (0.03, −0.02, 0.01): the step must move them back.
        let truth = (0.03f64, -0.02f64, 0.01f64);
        let (s, c) = truth.2.sin_cos();
        let mut pairs = Vec::new();
        for i in 0..60 {
            let t = i as f64 / 59.0;
            for r in [
                DVec2::new(3.0, -2.0 + 4.0 * t),
                DVec2::new(-1.0 + 4.0 * t, 2.0),
                DVec2::new(-1.0 + 4.0 * t, -2.0),
            ] {
                // new = R⁻¹(r − t): the reference point in the moved sensor's frame.
                let d = r - DVec2::new(truth.0, truth.1);
                let new = DVec2::new(c * d.x + s * d.y, -s * d.x + c * d.y);
                pairs.push(Pair {
                    new,
                    reference: r,
                    weight: 1.0,
                    l: 2.0,
                });
            }
        }
        let (x, y, th) = least_squares_step(&pairs).unwrap();
        assert!((th - truth.2).abs() < 1e-4, "{th}");
        assert!(
            (x - truth.0).abs() < 1e-3 && (y - truth.1).abs() < 1e-3,
            "{x} {y}"
        );
        // One point seen many times cannot fix a rotation: the system is singular.
        let line: Vec<Pair> = (0..20)
            .map(|_| Pair {
                new: DVec2::new(2.0, 0.5),
                reference: DVec2::new(2.0, 0.5),
                weight: 1.0,
                l: 1e6,
            })
            .collect();
        assert!(least_squares_step(&line).is_none());
    }
}
