//! A pose graph in the plane: nodes are robot poses, edges measured relative poses with an
//! information matrix. Optimised by Gauss–Newton with a Huber loss (so a wrong loop closure pulls
//! with bounded force); the sparse normal equations are solved by conjugate gradients
//! preconditioned with their 3×3 diagonal blocks, which needs no factorisation and stays linear
//! in the size of the graph.

use crate::geom::{Pose2, normalize_angle};
use glam::{DMat3, DVec3};

/// A measured relative pose: `to` seen from `from`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Edge {
    /// The node the measurement is made from.
    pub from: usize,
    /// The node measured.
    pub to: usize,
    /// `from⁻¹ ∘ to` as measured.
    pub measurement: Pose2,
    /// Inverse covariance of the measurement in the `from` frame (x, y, θ).
    pub information: DMat3,
    /// Whether the edge gets the robust loss (loop closures, which may be wrong).
    pub robust: bool,
}

impl Edge {
    /// The error of this edge at the given poses, in the measurement's frame.
    pub fn error(&self, poses: &[Pose2]) -> DVec3 {
        let predicted = poses[self.from].inverse().compose(&poses[self.to]);
        let e = self.measurement.inverse().compose(&predicted);
        DVec3::new(e.x, e.y, normalize_angle(e.theta))
    }

    /// The Mahalanobis length of the error (in standard deviations).
    pub fn chi(&self, poses: &[Pose2]) -> f64 {
        let e = self.error(poses);
        e.dot(self.information * e).max(0.0).sqrt()
    }
}

/// The figures of one optimisation.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct OptimizeReport {
    /// Robust cost before.
    pub cost_before: f64,
    /// Robust cost after.
    pub cost_after: f64,
    /// Gauss–Newton iterations run.
    pub iterations: usize,
}

/// Nodes and edges; node 0 is held fixed (it defines the map frame).
#[derive(Clone, Debug, Default)]
pub struct PoseGraph {
    /// The current estimate of every node.
    pub poses: Vec<Pose2>,
    /// The measurements.
    pub edges: Vec<Edge>,
}

impl PoseGraph {
    /// Adds a node at `initial` and returns its index.
    pub fn add_node(&mut self, initial: Pose2) -> usize {
        self.poses.push(initial);
        self.poses.len() - 1
    }

    /// Adds a measurement.
    pub fn add_edge(&mut self, edge: Edge) {
        debug_assert!(edge.from < self.poses.len() && edge.to < self.poses.len());
        self.edges.push(edge);
    }

    /// The robust cost: ½ Σ ρ(χ²) with Huber's ρ at `huber` standard deviations.
    pub fn cost(&self, huber: f64) -> f64 {
        self.edges
            .iter()
            .map(|e| {
                let chi = e.chi(&self.poses);
                if e.robust && chi > huber {
                    huber * (2.0 * chi - huber)
                } else {
                    chi * chi
                }
            })
            .sum::<f64>()
            * 0.5
    }

    /// Runs up to `iterations` Gauss–Newton steps (stops early once a step changes nothing).
    pub fn optimize(&mut self, iterations: usize, huber: f64) -> OptimizeReport {
        let n = self.poses.len();
        let cost_before = self.cost(huber);
        let mut report = OptimizeReport {
            cost_before,
            cost_after: cost_before,
            iterations: 0,
        };
        if n < 2 || self.edges.is_empty() {
            return report;
        }
        for _ in 0..iterations {
            report.iterations += 1;
            let system = self.linearize(huber);
            let step = system.solve(2 * n + 100, 1e-7);
            let mut largest: f64 = 0.0;
            // Node 0 is the gauge: it never moves.
            for (pose, d) in self.poses.iter_mut().zip(&step).skip(1) {
                pose.x += d.x;
                pose.y += d.y;
                pose.theta = normalize_angle(pose.theta + d.z);
                largest = largest.max(d.abs().max_element());
            }
            if largest < 1e-6 {
                break;
            }
        }
        report.cost_after = self.cost(huber);
        report
    }

    /// The normal equations at the current estimate (iteratively reweighted for Huber).
    fn linearize(&self, huber: f64) -> NormalEquations {
        let n = self.poses.len();
        let mut diagonal = vec![DMat3::ZERO; n];
        let mut rhs = vec![DVec3::ZERO; n];
        let mut off = Vec::with_capacity(self.edges.len());
        for edge in &self.edges {
            let (i, j) = (edge.from, edge.to);
            let (xi, xj) = (self.poses[i], self.poses[j]);
            let (si, ci) = xi.theta.sin_cos();
            let (sz, cz) = edge.measurement.theta.sin_cos();
            let (dx, dy) = (xj.x - xi.x, xj.y - xi.y);
            // q = Rᵢᵀ (tⱼ − tᵢ); e_xy = R_zᵀ (q − t_z); e_θ = θⱼ − θᵢ − θ_z.
            let q = (ci * dx + si * dy, -si * dx + ci * dy);
            // R_zᵀ Rᵢᵀ, as rows.
            let m00 = cz * ci + sz * -si;
            let m01 = cz * si + sz * ci;
            let m10 = -sz * ci + cz * -si;
            let m11 = -sz * si + cz * ci;
            // ∂q/∂θᵢ = (q_y, −q_x), rotated by R_zᵀ.
            let dq = (cz * q.1 + sz * -q.0, -sz * q.1 + cz * -q.0);
            let a = DMat3::from_cols(
                DVec3::new(-m00, -m10, 0.0),
                DVec3::new(-m01, -m11, 0.0),
                DVec3::new(dq.0, dq.1, -1.0),
            );
            let b = DMat3::from_cols(
                DVec3::new(m00, m10, 0.0),
                DVec3::new(m01, m11, 0.0),
                DVec3::new(0.0, 0.0, 1.0),
            );
            let e = edge.error(&self.poses);
            let mut omega = edge.information;
            if edge.robust {
                let chi = e.dot(omega * e).max(0.0).sqrt();
                if chi > huber {
                    omega *= huber / chi;
                }
            }
            let at_omega = a.transpose() * omega;
            let bt_omega = b.transpose() * omega;
            diagonal[i] += at_omega * a;
            diagonal[j] += bt_omega * b;
            rhs[i] -= at_omega * e;
            rhs[j] -= bt_omega * e;
            off.push((i, j, at_omega * b));
        }
        // Hold node 0: a stiff prior on it fixes the gauge.
        let scale = diagonal
            .iter()
            .map(|d| d.x_axis.x + d.y_axis.y + d.z_axis.z)
            .fold(1.0, f64::max);
        diagonal[0] += DMat3::from_diagonal(DVec3::splat(1e6 * scale));
        rhs[0] = DVec3::ZERO;
        NormalEquations { diagonal, off, rhs }
    }
}

/// Block-sparse symmetric normal equations H Δ = rhs.
struct NormalEquations {
    diagonal: Vec<DMat3>,
    /// Upper blocks H_ij (i = from, j = to); H_ji is the transpose.
    off: Vec<(usize, usize, DMat3)>,
    rhs: Vec<DVec3>,
}

impl NormalEquations {
    fn multiply(&self, x: &[DVec3], y: &mut [DVec3]) {
        for ((yi, d), xi) in y.iter_mut().zip(&self.diagonal).zip(x) {
            *yi = *d * *xi;
        }
        for &(i, j, h) in &self.off {
            y[i] += h * x[j];
            y[j] += h.transpose() * x[i];
        }
    }

    /// Preconditioned conjugate gradients from Δ = 0.
    fn solve(&self, max_iterations: usize, tolerance: f64) -> Vec<DVec3> {
        let n = self.rhs.len();
        let inverse: Vec<DMat3> = self
            .diagonal
            .iter()
            .map(|d| {
                if d.determinant().abs() > 1e-30 {
                    d.inverse()
                } else {
                    DMat3::IDENTITY
                }
            })
            .collect();
        let dot = |a: &[DVec3], b: &[DVec3]| a.iter().zip(b).map(|(x, y)| x.dot(*y)).sum::<f64>();
        let mut x = vec![DVec3::ZERO; n];
        let mut r = self.rhs.clone();
        let mut z: Vec<DVec3> = inverse.iter().zip(&r).map(|(m, v)| *m * *v).collect();
        let mut p = z.clone();
        let mut rz = dot(&r, &z);
        let target = tolerance * dot(&self.rhs, &self.rhs).sqrt().max(1e-300);
        let mut hp = vec![DVec3::ZERO; n];
        for _ in 0..max_iterations {
            self.multiply(&p, &mut hp);
            let php = dot(&p, &hp);
            if php <= 0.0 || !php.is_finite() {
                break;
            }
            let alpha = rz / php;
            for k in 0..n {
                x[k] += alpha * p[k];
                r[k] -= alpha * hp[k];
            }
            if dot(&r, &r).sqrt() < target {
                break;
            }
            for k in 0..n {
                z[k] = inverse[k] * r[k];
            }
            let rz_next = dot(&r, &z);
            let beta = rz_next / rz;
            rz = rz_next;
            for k in 0..n {
                p[k] = z[k] + beta * p[k];
            }
        }
        x
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn info(sigma_xy: f64, sigma_theta: f64) -> DMat3 {
        DMat3::from_diagonal(DVec3::new(
            1.0 / (sigma_xy * sigma_xy),
            1.0 / (sigma_xy * sigma_xy),
            1.0 / (sigma_theta * sigma_theta),
        ))
    }

    /// A square driven with a heading bias in the odometry: one loop closure pulls the corners
    /// back onto the true square.
    #[test]
    fn a_loop_closure_corrects_drift_round_a_square() {
        let side = 4.0;
        let steps_per_side = 10;
        let step = side / steps_per_side as f64;
        let mut truth = vec![Pose2::default()];
        for k in 0..4 * steps_per_side {
            let turn = if (k + 1) % steps_per_side == 0 {
                std::f64::consts::FRAC_PI_2
            } else {
                0.0
            };
            let last = *truth.last().unwrap();
            truth.push(last.compose(&Pose2::new(step, 0.0, turn)));
        }
        let mut graph = PoseGraph::default();
        graph.add_node(truth[0]);
        for k in 1..truth.len() {
            let true_step = truth[k - 1].inverse().compose(&truth[k]);
            // Biased odometry: 2 % too long and 0.02 rad too far left per step.
            let measured = Pose2::new(true_step.x * 1.02, true_step.y, true_step.theta + 0.02);
            let last = graph.poses[k - 1];
            graph.add_node(last.compose(&measured));
            graph.add_edge(Edge {
                from: k - 1,
                to: k,
                measurement: measured,
                information: info(0.02, 0.02),
                robust: false,
            });
        }
        let end = truth.len() - 1;
        let drift_before = graph.poses[end].position().distance(truth[end].position());
        assert!(
            drift_before > 0.5,
            "the test needs real drift, got {drift_before}"
        );
        graph.add_edge(Edge {
            from: 0,
            to: end,
            measurement: truth[0].inverse().compose(&truth[end]),
            information: info(0.01, 0.005),
            robust: true,
        });
        let report = graph.optimize(20, 3.0);
        assert!(report.cost_after < report.cost_before * 0.1, "{report:?}");
        let drift_after = graph.poses[end].position().distance(truth[end].position());
        assert!(drift_after < 0.05, "end still {drift_after} m off");
        let worst = graph
            .poses
            .iter()
            .zip(&truth)
            .map(|(a, b)| a.position().distance(b.position()))
            .fold(0.0, f64::max);
        assert!(
            worst < 0.35,
            "a corner stayed {worst} m off (drift was {drift_before})"
        );
        assert_eq!(graph.poses[0], truth[0], "node 0 must stay fixed");
    }

    /// A wrong closure among right ones is down-weighted by the robust loss; without it the
    /// same graph is pulled well off.
    #[test]
    fn the_robust_loss_bounds_a_wrong_closure() {
        let end_offset = |robust: bool| {
            let mut graph = PoseGraph::default();
            for k in 0..20 {
                graph.add_node(Pose2::new(k as f64 * 0.5, 0.0, 0.0));
            }
            for k in 1..20 {
                graph.add_edge(Edge {
                    from: k - 1,
                    to: k,
                    measurement: Pose2::new(0.5, 0.0, 0.0),
                    information: info(0.05, 0.01),
                    robust: false,
                });
            }
            for (from, to) in [(0, 19), (2, 19), (4, 19)] {
                graph.add_edge(Edge {
                    from,
                    to,
                    measurement: Pose2::new((to - from) as f64 * 0.5, 0.0, 0.0),
                    information: info(0.05, 0.02),
                    robust,
                });
            }
            graph.add_edge(Edge {
                from: 1,
                to: 19,
                measurement: Pose2::new(9.0, 3.0, 0.0),
                information: info(0.05, 0.02),
                robust,
            });
            graph.optimize(30, 1.0);
            graph.poses[19].y.abs()
        };
        let (with, without) = (end_offset(true), end_offset(false));
        assert!(with < 0.3, "the wrong closure pulled the end {with} m");
        assert!(
            without > 2.0 * with,
            "least squares {without} m, robust {with} m"
        );
    }

    /// With the analytic Jacobians, Gauss–Newton drives a lone edge's error to zero.
    #[test]
    fn a_gauss_newton_step_solves_a_single_edge_exactly() {
        let mut graph = PoseGraph::default();
        graph.add_node(Pose2::new(0.0, 0.0, 0.3));
        graph.add_node(Pose2::new(1.0, 0.5, -0.2));
        graph.add_edge(Edge {
            from: 0,
            to: 1,
            measurement: Pose2::new(1.2, -0.3, 0.4),
            information: info(0.1, 0.1),
            robust: false,
        });
        graph.optimize(10, 3.0);
        let e = graph.edges[0].error(&graph.poses);
        assert!(e.length() < 1e-9, "error left {e:?}");
    }
}
