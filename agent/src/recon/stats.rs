//! Sufficient statistics of a point set for plane fitting (PEAC, ALGORITHMS.md §7.1): the count,
//! Σp and Σppᵀ. Two sets merge by adding their statistics, and the best plane through a set is
//! the eigenvector of the smallest eigenvalue of its covariance, that eigenvalue being the mean
//! squared distance of the points to the plane.

use glam::DVec3;

/// N, Σp and the upper triangle of Σppᵀ (xx, xy, xz, yy, yz, zz).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PlaneStats {
    /// Points.
    pub count: f64,
    sum: DVec3,
    squares: [f64; 6],
}

/// The plane fitted to a point set.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlaneFit {
    /// Unit normal (its sign is arbitrary until oriented).
    pub normal: DVec3,
    /// Centroid (m).
    pub centroid: DVec3,
    /// Mean squared distance of the points to the plane (m²).
    pub mse: f64,
    /// Smallest over middle eigenvalue: near 0 for a plane, near 1 for a line or blob.
    pub flatness: f64,
}

impl PlaneStats {
    /// Adds one point.
    pub fn push(&mut self, p: DVec3) {
        self.count += 1.0;
        self.sum += p;
        self.squares[0] += p.x * p.x;
        self.squares[1] += p.x * p.y;
        self.squares[2] += p.x * p.z;
        self.squares[3] += p.y * p.y;
        self.squares[4] += p.y * p.z;
        self.squares[5] += p.z * p.z;
    }

    /// The statistics of the union of two disjoint sets.
    pub fn merged(&self, other: &Self) -> Self {
        let mut squares = self.squares;
        for (s, o) in squares.iter_mut().zip(other.squares) {
            *s += o;
        }
        Self {
            count: self.count + other.count,
            sum: self.sum + other.sum,
            squares,
        }
    }

    /// Centroid (m).
    pub fn centroid(&self) -> DVec3 {
        self.sum / self.count
    }

    /// The best plane, or None for fewer than three points.
    pub fn fit(&self) -> Option<PlaneFit> {
        if self.count < 3.0 {
            return None;
        }
        let c = self.centroid();
        let n = self.count;
        let q = &self.squares;
        let cov = [
            q[0] / n - c.x * c.x,
            q[1] / n - c.x * c.y,
            q[2] / n - c.x * c.z,
            q[3] / n - c.y * c.y,
            q[4] / n - c.y * c.z,
            q[5] / n - c.z * c.z,
        ];
        let (values, normal) = smallest_eigenvector(cov)?;
        Some(PlaneFit {
            normal,
            centroid: c,
            mse: values[0].max(0.0),
            flatness: if values[1] > 0.0 {
                values[0].max(0.0) / values[1]
            } else {
                1.0
            },
        })
    }
}

/// Eigenvalues (ascending) of the symmetric 3×3 matrix with upper triangle
/// (a00, a01, a02, a11, a12, a22), and the unit eigenvector of the smallest. Closed form
/// (trigonometric solution of the characteristic cubic): it runs thousands of times a frame.
pub fn smallest_eigenvector(m: [f64; 6]) -> Option<([f64; 3], DVec3)> {
    let [a00, a01, a02, a11, a12, a22] = m;
    let p1 = a01 * a01 + a02 * a02 + a12 * a12;
    let trace = a00 + a11 + a22;
    let q = trace / 3.0;
    let p2 = (a00 - q).powi(2) + (a11 - q).powi(2) + (a22 - q).powi(2) + 2.0 * p1;
    let p = (p2 / 6.0).sqrt();
    if !p.is_finite() {
        return None;
    }
    let values = if p < 1e-300 {
        [q, q, q]
    } else {
        let b = [
            (a00 - q) / p,
            a01 / p,
            a02 / p,
            (a11 - q) / p,
            a12 / p,
            (a22 - q) / p,
        ];
        let det = b[0] * (b[3] * b[5] - b[4] * b[4]) - b[1] * (b[1] * b[5] - b[4] * b[2])
            + b[2] * (b[1] * b[4] - b[3] * b[2]);
        let phi = (det / 2.0).clamp(-1.0, 1.0).acos() / 3.0;
        let largest = q + 2.0 * p * phi.cos();
        let smallest = q + 2.0 * p * (phi + 2.0 * std::f64::consts::FRAC_PI_3).cos();
        [smallest, trace - largest - smallest, largest]
    };
    // The eigenvector of the smallest is orthogonal to the rows of (A − λI): the longest cross
    // product of two rows is the best-conditioned estimate.
    let l = values[0];
    let r0 = DVec3::new(a00 - l, a01, a02);
    let r1 = DVec3::new(a01, a11 - l, a12);
    let r2 = DVec3::new(a02, a12, a22 - l);
    let candidates = [r0.cross(r1), r0.cross(r2), r1.cross(r2)];
    let best = candidates
        .into_iter()
        .max_by(|a, b| a.length_squared().total_cmp(&b.length_squared()))
        .expect("three candidates");
    let len = best.length();
    if len > 1e-30 && len.is_finite() {
        return Some((values, best / len));
    }
    // Two or three equal smallest eigenvalues: any vector orthogonal to the largest row works.
    let row = [r0, r1, r2]
        .into_iter()
        .max_by(|a, b| a.length_squared().total_cmp(&b.length_squared()))
        .expect("three rows");
    let normal = if row.length_squared() > 1e-60 {
        row.any_orthonormal_vector()
    } else {
        DVec3::Z
    };
    Some((values, normal))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn points_on_a_tilted_plane_give_its_normal_and_no_error() {
        let normal = DVec3::new(0.2, -0.3, 0.9).normalize();
        let e1 = normal.any_orthonormal_vector();
        let e2 = normal.cross(e1);
        let mut stats = PlaneStats::default();
        let mut other = PlaneStats::default();
        for i in 0..20 {
            for j in 0..20 {
                let p = DVec3::new(1.0, 2.0, 3.0) + e1 * (i as f64 * 0.05) + e2 * (j as f64 * 0.03);
                if i < 10 {
                    stats.push(p);
                } else {
                    other.push(p);
                }
            }
        }
        let fit = stats.merged(&other).fit().unwrap();
        assert!(fit.normal.dot(normal).abs() > 1.0 - 1e-9, "{}", fit.normal);
        assert!(fit.mse < 1e-12);
        // Off-plane noise of ±1 cm gives a mean squared distance of 1e-4 m².
        let mut noisy = PlaneStats::default();
        for i in 0..400 {
            let side = if i % 2 == 0 { 0.01 } else { -0.01 };
            let p = e1 * ((i % 20) as f64 * 0.05) + e2 * ((i / 20) as f64 * 0.05) + normal * side;
            noisy.push(p);
        }
        let fit = noisy.fit().unwrap();
        assert!((fit.mse - 1e-4).abs() < 1e-6, "{}", fit.mse);
    }

    #[test]
    fn the_eigenvalues_of_a_diagonal_matrix_are_its_diagonal() {
        let (values, v) = smallest_eigenvector([3.0, 0.0, 0.0, 1.0, 0.0, 2.0]).unwrap();
        assert!((values[0] - 1.0).abs() < 1e-12 && (values[1] - 2.0).abs() < 1e-12);
        assert!((values[2] - 3.0).abs() < 1e-12);
        assert!(v.dot(DVec3::Y).abs() > 1.0 - 1e-12);
    }
}
