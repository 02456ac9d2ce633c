//! SE(3) pose-graph optimization: the solver of ORB-SLAM2's essential graph, and of any g2o pose
//! graph (`slam posegraph`).
//!
//! Vertices are poses `world_from_vertex`; an edge `(i, j)` measures `Z = T_i⁻¹ · T_j` with an
//! information matrix `Ω` in tangent order `(ω, υ)`. Its error is the SE(3) logarithm
//! `e = log(Z⁻¹ · T_i⁻¹ · T_j)` and the cost `½ Σ eᵀ Ω e` — GTSAM's `BetweenFactor<Pose3>` with a
//! Gaussian noise model, so final costs compare with GTSAM's directly. Levenberg–Marquardt on
//! left perturbations `exp(δ) · T`, Jacobians by central differences of the exact error, the
//! damped normal equations `(H + λ diag H) δ = −g` solved by faer's sparse Cholesky (symbolic
//! factorization once, numeric each iteration). Fixed vertices stay put; with none fixed the
//! first one is, to remove the gauge freedom.

use crate::sparse::BlockPattern;
use geometry::nalgebra::{Matrix6, Translation3, UnitQuaternion, Vector6};
use geometry::{Se3, se3_exp, se3_log};

/// One relative-pose measurement.
#[derive(Clone, Debug, PartialEq)]
pub struct PoseEdge {
    /// First vertex.
    pub from: usize,
    /// Second vertex.
    pub to: usize,
    /// `from_from_to = T_from⁻¹ · T_to`.
    pub measurement: Se3,
    /// Information, tangent order `(ω, υ)` (rotation first, as GTSAM's `Pose3`).
    pub information: Matrix6<f64>,
}

/// Poses and the relative measurements between them.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PoseGraph {
    /// `world_from_vertex` of every vertex.
    pub poses: Vec<Se3>,
    /// Vertices that do not move (same length as `poses`, or empty: then only the first is).
    pub fixed: Vec<bool>,
    /// The measurements.
    pub edges: Vec<PoseEdge>,
}

/// When [`optimize`] stops.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PoseGraphOptions {
    /// Most Levenberg–Marquardt iterations (accepted or not).
    pub max_iterations: usize,
    /// Stop when an accepted step lowers the cost by less than this fraction of it.
    pub relative_tolerance: f64,
    /// Starting damping factor λ.
    pub initial_lambda: f64,
}

impl Default for PoseGraphOptions {
    fn default() -> Self {
        Self { max_iterations: 100, relative_tolerance: 1e-12, initial_lambda: 1e-5 }
    }
}

/// What [`optimize`] did.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PoseGraphSummary {
    /// `½ Σ eᵀ Ω e` before.
    pub initial_cost: f64,
    /// `½ Σ eᵀ Ω e` after.
    pub final_cost: f64,
    /// Iterations run (accepted and rejected steps).
    pub iterations: usize,
    /// Whether it stopped on the tolerance rather than the iteration limit.
    pub converged: bool,
}

/// Why a graph could not be optimized.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum PoseGraphError {
    /// An edge names a vertex the graph does not have, or joins a vertex to itself.
    #[error("edge {edge} joins vertices {from} and {to}, but the graph has {vertices} vertices")]
    BadEdge {
        /// Index of the edge.
        edge: usize,
        /// Its first vertex.
        from: usize,
        /// Its second vertex.
        to: usize,
        /// Number of vertices.
        vertices: usize,
    },
    /// `fixed` has the wrong length.
    #[error("{fixed} fixed flags for {vertices} vertices")]
    FixedLength {
        /// Flags given.
        fixed: usize,
        /// Vertices.
        vertices: usize,
    },
    /// The damped normal equations could not be factorized (an information matrix is not
    /// positive semi-definite, or a value is not finite).
    #[error("the normal equations are not positive definite (check the information matrices)")]
    NotPositiveDefinite,
}

/// The error `log(Z⁻¹ · T_i⁻¹ · T_j)` of an edge at the given poses.
pub fn edge_error(from: &Se3, to: &Se3, measurement: &Se3) -> Vector6<f64> {
    se3_log(&(measurement.inverse() * from.inverse() * to))
}

/// `½ Σ eᵀ Ω e` of the graph at its poses.
pub fn cost(graph: &PoseGraph) -> f64 {
    graph
        .edges
        .iter()
        .map(|e| {
            let r = edge_error(&graph.poses[e.from], &graph.poses[e.to], &e.measurement);
            0.5 * (r.transpose() * e.information * r)[(0, 0)]
        })
        .sum()
}

const STEP: f64 = 1e-6;

/// The 6×6 Jacobian of an edge's error with respect to a left perturbation of its second pose,
/// by central differences. A left perturbation `δ` of the first pose changes the error by
/// exactly minus that (`Z⁻¹ T_i⁻¹ exp(−δ) T_j` = `E · exp(−Ad(T_j⁻¹) δ)`, and `exp(δ) T_j` gives
/// `E · exp(Ad(T_j⁻¹) δ)`), so one Jacobian serves both ends.
fn jacobian_to(from: &Se3, to: &Se3, measurement: &Se3) -> Matrix6<f64> {
    let left = measurement.inverse() * from.inverse();
    let mut j = Matrix6::zeros();
    for k in 0..6 {
        let mut d = Vector6::zeros();
        d[k] = STEP;
        let plus = se3_log(&(left * se3_exp(&d) * to));
        let minus = se3_log(&(left * se3_exp(&-d) * to));
        j.set_column(k, &((plus - minus) / (2.0 * STEP)));
    }
    j
}

/// Minimizes `½ Σ eᵀ Ω e` over the free poses, in place.
pub fn optimize(
    graph: &mut PoseGraph,
    options: &PoseGraphOptions,
) -> Result<PoseGraphSummary, PoseGraphError> {
    let n = graph.poses.len();
    for (k, e) in graph.edges.iter().enumerate() {
        if e.from >= n || e.to >= n || e.from == e.to {
            return Err(PoseGraphError::BadEdge { edge: k, from: e.from, to: e.to, vertices: n });
        }
    }
    let fixed: Vec<bool> = match graph.fixed.len() {
        0 => (0..n).map(|i| i == 0).collect(),
        m if m == n => graph.fixed.clone(),
        m => return Err(PoseGraphError::FixedLength { fixed: m, vertices: n }),
    };
    // Column block of each free vertex.
    let mut block = vec![usize::MAX; n];
    let mut free = 0;
    for i in 0..n {
        if !fixed[i] {
            block[i] = free;
            free += 1;
        }
    }
    let initial_cost = cost(graph);
    let mut summary =
        PoseGraphSummary { initial_cost, final_cost: initial_cost, iterations: 0, converged: false };
    if free == 0 || graph.edges.is_empty() {
        summary.converged = true;
        return Ok(summary);
    }
    let free_of = |v: usize| (block[v] != usize::MAX).then_some(block[v]);
    let pairs = graph.edges.iter().filter_map(|e| Some((free_of(e.from)?, free_of(e.to)?)));
    let pattern = BlockPattern::new(free, pairs).map_err(|_| PoseGraphError::NotPositiveDefinite)?;
    // Per edge: the diagonal block of `from`, of `to`, and their off-diagonal block (when free).
    let edge_blocks: Vec<[Option<usize>; 3]> = graph
        .edges
        .iter()
        .map(|e| {
            let (a, b) = (free_of(e.from), free_of(e.to));
            [a, b, a.zip(b).and_then(|(a, b)| pattern.block(a, b))]
        })
        .collect();
    let mut lambda = options.initial_lambda;
    let mut current = initial_cost;
    let mut values = vec![Matrix6::<f64>::zeros(); pattern.len()];
    let mut gradient = vec![0.0; 6 * free];
    while summary.iterations < options.max_iterations {
        // Normal equations H δ = −g by blocks; an edge adds M = JᵀΩJ to both diagonal blocks,
        // −M off the diagonal, and ∓JᵀΩr to the gradients (J_from = −J_to).
        values.iter_mut().for_each(|m| *m = Matrix6::zeros());
        gradient.iter_mut().for_each(|g| *g = 0.0);
        for (e, [a, b, off]) in graph.edges.iter().zip(&edge_blocks) {
            let (ti, tj) = (&graph.poses[e.from], &graph.poses[e.to]);
            let r = edge_error(ti, tj, &e.measurement);
            let j = jacobian_to(ti, tj, &e.measurement);
            let jt_omega = j.transpose() * e.information;
            let m = jt_omega * j;
            let g = jt_omega * r;
            if let Some(a) = *a {
                values[a] += m;
                for k in 0..6 {
                    gradient[6 * a + k] -= g[k];
                }
            }
            if let Some(b) = *b {
                values[b] += m;
                for k in 0..6 {
                    gradient[6 * b + k] += g[k];
                }
            }
            if let Some(off) = *off {
                values[off] -= m;
            }
        }
        // Try steps, raising λ until one lowers the cost.
        loop {
            summary.iterations += 1;
            let rhs: Vec<f64> = gradient.iter().map(|g| -g).collect();
            let step = pattern
                .solve(&values, |v| v + lambda * v.max(1e-9) + 1e-12, &rhs)
                .map_err(|_| PoseGraphError::NotPositiveDefinite)?;
            let mut candidate = graph.poses.clone();
            for i in 0..n {
                if !fixed[i] {
                    let d = Vector6::from_fn(|k, _| step[6 * block[i] + k]);
                    let mut p = se3_exp(&d) * candidate[i];
                    p.rotation.renormalize();
                    candidate[i] = p;
                }
            }
            let old = std::mem::replace(&mut graph.poses, candidate);
            let new_cost = cost(graph);
            if new_cost.is_finite() && new_cost < current {
                let decrease = current - new_cost;
                current = new_cost;
                lambda = (lambda / 10.0).max(1e-12);
                if decrease <= options.relative_tolerance * current.max(f64::MIN_POSITIVE) || current < 1e-30
                {
                    summary.converged = true;
                }
                break;
            }
            graph.poses = old;
            lambda *= 10.0;
            if lambda > 1e12 || summary.iterations >= options.max_iterations {
                // No step lowers the cost any more: a minimum (to rounding).
                summary.converged = lambda > 1e12;
                summary.final_cost = current;
                return Ok(summary);
            }
        }
        if summary.converged {
            break;
        }
    }
    summary.final_cost = current;
    Ok(summary)
}

/// Deterministic values in [-1, 1] (a hash, not a distribution).
fn wiggle(k: usize, axis: usize) -> f64 {
    ((k as f64 * 12.9898 + axis as f64 * 78.233).sin() * 43758.5453).fract() * 2.0 - 1.0
}

/// A test graph: poses on `rings` circles of latitude of a sphere of radius 20 m (`per_ring` each, facing along the circle),
/// odometry from each pose to the next and a loop edge to the pose above it in the next ring;
/// measurements perturbed by rotation `σ_r` (rad) and translation `σ_t` (m) noise, information
/// to match, and the start dead-reckoned along the odometry (as in GTSAM's sphere examples).
pub fn sphere_graph(rings: usize, per_ring: usize, sigma_r: f64, sigma_t: f64) -> PoseGraph {
    let n = rings * per_ring;
    let truth: Vec<Se3> = (0..n)
        .map(|k| {
            let (r, a) = (k / per_ring, k % per_ring);
            let lat = -std::f64::consts::FRAC_PI_2 + std::f64::consts::PI * (r as f64 + 0.5) / rings as f64;
            let lon = std::f64::consts::TAU * a as f64 / per_ring as f64;
            let radius = 20.0;
            Se3::from_parts(
                Translation3::new(
                    radius * lat.cos() * lon.cos(),
                    radius * lat.sin(),
                    radius * lat.cos() * lon.sin(),
                ),
                UnitQuaternion::from_euler_angles(0.0, -lon, lat),
            )
        })
        .collect();
    let information = Matrix6::from_diagonal(&Vector6::new(
        1.0 / (sigma_r * sigma_r),
        1.0 / (sigma_r * sigma_r),
        1.0 / (sigma_r * sigma_r),
        1.0 / (sigma_t * sigma_t),
        1.0 / (sigma_t * sigma_t),
        1.0 / (sigma_t * sigma_t),
    ));
    let mut pairs: Vec<(usize, usize)> = (0..n - 1).map(|k| (k, k + 1)).collect();
    pairs.extend((0..n - per_ring).map(|k| (k, k + per_ring)));
    let edges: Vec<PoseEdge> = pairs
        .iter()
        .enumerate()
        .map(|(e, &(i, j))| {
            let noise = Vector6::from_fn(|a, _| wiggle(e, a) * if a < 3 { sigma_r } else { sigma_t });
            PoseEdge {
                from: i,
                to: j,
                measurement: se3_exp(&noise) * (truth[i].inverse() * truth[j]),
                information,
            }
        })
        .collect();
    let mut poses = vec![truth[0]];
    for e in edges.iter().take(n - 1) {
        let next = poses[e.from] * e.measurement;
        poses.push(next);
    }
    PoseGraph { poses, fixed: Vec::new(), edges }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A loop of `n` poses around a circle, odometry edges between neighbours and one closing
    /// edge, measurements perturbed deterministically.
    fn ring(n: usize, noise: f64) -> (PoseGraph, Vec<Se3>) {
        let truth: Vec<Se3> = (0..n)
            .map(|i| {
                let a = i as f64 / n as f64 * std::f64::consts::TAU;
                Se3::from_parts(
                    Translation3::new(10.0 * a.cos(), 0.3 * (3.0 * a).sin(), 10.0 * a.sin()),
                    UnitQuaternion::from_euler_angles(0.05 * a.sin(), a, 0.02 * a.cos()),
                )
            })
            .collect();
        let mut edges = Vec::new();
        let info = Matrix6::from_diagonal(&Vector6::new(400.0, 400.0, 400.0, 100.0, 100.0, 100.0));
        for (k, (i, j)) in (0..n).map(|i| (i, (i + 1) % n)).chain([(0, n / 2)]).enumerate() {
            let f = k as f64;
            let d = Vector6::new(
                (f * 1.3).sin(),
                (f * 2.1).cos(),
                (f * 0.7).sin(),
                (f * 1.9).cos(),
                (f * 0.3).sin(),
                (f * 2.7).cos(),
            ) * noise;
            let z = se3_exp(&d) * (truth[i].inverse() * truth[j]);
            edges.push(PoseEdge { from: i, to: j, measurement: z, information: info });
        }
        // Start from dead reckoning along the odometry.
        let mut poses = vec![truth[0]];
        for e in edges.iter().take(n - 1) {
            let next = poses[e.from] * e.measurement;
            poses.push(next);
        }
        (PoseGraph { poses, fixed: Vec::new(), edges }, truth)
    }

    #[test]
    fn exact_measurements_are_met_exactly() {
        let (mut graph, truth) = ring(40, 0.0);
        // Drift the start so there is something to correct.
        for (i, p) in graph.poses.iter_mut().enumerate().skip(1) {
            *p = se3_exp(&(Vector6::new(0.01, -0.02, 0.01, 0.3, 0.1, -0.2) * (i as f64 / 40.0))) * *p;
        }
        let s = optimize(&mut graph, &PoseGraphOptions::default()).unwrap();
        assert!(s.initial_cost > 1.0 && s.final_cost < 1e-16, "{s:?}");
        for (p, t) in graph.poses.iter().zip(&truth) {
            assert!((p.inverse() * t).translation.vector.norm() < 1e-8);
        }
    }

    #[test]
    fn noisy_loop_reaches_a_minimum() {
        let (mut graph, _) = ring(60, 0.01);
        let s = optimize(&mut graph, &PoseGraphOptions::default()).unwrap();
        assert!(s.converged && s.final_cost < s.initial_cost, "{s:?}");
        // At a minimum, no small move of any free pose lowers the cost.
        let base = cost(&graph);
        for i in [1, 17, 30, 59] {
            for k in 0..6 {
                for sign in [-1.0, 1.0] {
                    let mut d = Vector6::zeros();
                    d[k] = sign * 1e-4;
                    let mut moved = graph.clone();
                    moved.poses[i] = se3_exp(&d) * moved.poses[i];
                    assert!(cost(&moved) >= base - 1e-12, "vertex {i}, axis {k}");
                }
            }
        }
        // The first vertex is held.
        assert_eq!(graph.poses[0], ring(60, 0.01).0.poses[0]);
    }

    #[test]
    fn bad_graphs_are_refused() {
        let (mut graph, _) = ring(5, 0.0);
        graph.edges[0].to = 9;
        assert!(matches!(
            optimize(&mut graph, &PoseGraphOptions::default()),
            Err(PoseGraphError::BadEdge { .. })
        ));
        let (mut graph, _) = ring(5, 0.0);
        graph.fixed = vec![true];
        assert!(matches!(
            optimize(&mut graph, &PoseGraphOptions::default()),
            Err(PoseGraphError::FixedLength { .. })
        ));
    }
}
