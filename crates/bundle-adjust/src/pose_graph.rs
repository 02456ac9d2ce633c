//! Pose-graph optimization: SE(3) graphs ([`optimize`], any g2o pose graph, `slam posegraph`)
//! and Sim(3) graphs ([`optimize_sim3`], ORB-SLAM2's essential graph, whose similarities let a
//! monocular loop correct scale), one Levenberg–Marquardt solver for both.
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
use geometry::nalgebra::{Matrix6, SMatrix, SVector, Translation3, UnitQuaternion, Vector6};
use geometry::sim3::{Sim3, Vector7};
use geometry::{Se3, se3_exp, se3_log};

/// A 7×7 information matrix of a Sim(3) edge, tangent order `(ω, υ, σ)`.
pub type Matrix7<T> = SMatrix<T, 7, 7>;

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
    total_cost::<6, Se3>(&graph.poses, &links(&graph.edges), &[true; 6])
}

/// Minimizes `½ Σ eᵀ Ω e` over the free poses, in place.
pub fn optimize(
    graph: &mut PoseGraph,
    options: &PoseGraphOptions,
) -> Result<PoseGraphSummary, PoseGraphError> {
    let edges = links(&graph.edges);
    levenberg_marquardt(&mut graph.poses, &graph.fixed, &edges, &[true; 6], options)
}

fn links(edges: &[PoseEdge]) -> Vec<Link<'_, 6, Se3>> {
    edges
        .iter()
        .map(|e| Link { from: e.from, to: e.to, measurement: &e.measurement, information: &e.information })
        .collect()
}

/// One relative-similarity measurement of a [`Sim3Graph`].
#[derive(Clone, Debug, PartialEq)]
pub struct Sim3Edge {
    /// First vertex.
    pub from: usize,
    /// Second vertex.
    pub to: usize,
    /// `from_from_to = S_from⁻¹ · S_to`.
    pub measurement: Sim3,
    /// Information, tangent order `(ω, υ, σ)` (g2o's).
    pub information: Matrix7<f64>,
}

/// A Sim(3) pose graph — ORB-SLAM2's essential graph, whose vertices are similarities so that a
/// loop can correct a monocular map's scale drift. The error of an edge is the Sim(3) logarithm
/// `log(Z⁻¹ · S_i⁻¹ · S_j)`, minimized as [`optimize`] does for SE(3).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Sim3Graph {
    /// `world_from_vertex` of every vertex.
    pub poses: Vec<Sim3>,
    /// Vertices that do not move (same length as `poses`, or empty: then only the first is).
    pub fixed: Vec<bool>,
    /// The measurements.
    pub edges: Vec<Sim3Edge>,
    /// Keep every vertex's scale (ORB-SLAM2's `bFixScale`, for stereo and RGB-D): only rotation
    /// and translation move, and the optimization is the SE(3) one.
    pub fix_scale: bool,
}

fn sim3_links(edges: &[Sim3Edge]) -> Vec<Link<'_, 7, Sim3>> {
    edges
        .iter()
        .map(|e| Link { from: e.from, to: e.to, measurement: &e.measurement, information: &e.information })
        .collect()
}

impl Sim3Graph {
    fn active(&self) -> [bool; 7] {
        std::array::from_fn(|k| k < 6 || !self.fix_scale)
    }
}

/// `½ Σ eᵀ Ω e` of a Sim(3) graph at its poses.
pub fn sim3_cost(graph: &Sim3Graph) -> f64 {
    total_cost::<7, Sim3>(&graph.poses, &sim3_links(&graph.edges), &graph.active())
}

/// Minimizes `½ Σ eᵀ Ω e` of a Sim(3) graph over its free poses, in place.
pub fn optimize_sim3(
    graph: &mut Sim3Graph,
    options: &PoseGraphOptions,
) -> Result<PoseGraphSummary, PoseGraphError> {
    let active = graph.active();
    let edges = sim3_links(&graph.edges);
    levenberg_marquardt(&mut graph.poses, &graph.fixed, &edges, &active, options)
}

/// A group the graph's vertices live in, with a `D`-dimensional tangent perturbed on the left.
trait Vertex<const D: usize>: Copy {
    /// `log(Z⁻¹ · from⁻¹ · to)`.
    fn error(from: &Self, to: &Self, measurement: &Self) -> SVector<f64, D>;
    /// `exp(δ) · self`, its rotation renormalized.
    fn perturbed(&self, delta: &SVector<f64, D>) -> Self;
}

impl Vertex<6> for Se3 {
    fn error(from: &Self, to: &Self, measurement: &Self) -> Vector6<f64> {
        edge_error(from, to, measurement)
    }

    fn perturbed(&self, delta: &Vector6<f64>) -> Self {
        let mut p = se3_exp(delta) * self;
        p.rotation.renormalize();
        p
    }
}

impl Vertex<7> for Sim3 {
    fn error(from: &Self, to: &Self, measurement: &Self) -> Vector7 {
        measurement.inverse().compose(&from.inverse()).compose(to).log()
    }

    fn perturbed(&self, delta: &Vector7) -> Self {
        let mut p = Sim3::exp(delta).compose(self);
        p.rotation.renormalize();
        p
    }
}

/// An edge as the solver reads it.
struct Link<'a, const D: usize, V> {
    from: usize,
    to: usize,
    measurement: &'a V,
    information: &'a SMatrix<f64, D, D>,
}

/// The error with the tangent directions `active` says are fixed left out (zero).
fn masked<const D: usize>(mut e: SVector<f64, D>, active: &[bool; D]) -> SVector<f64, D> {
    for k in 0..D {
        if !active[k] {
            e[k] = 0.0;
        }
    }
    e
}

fn total_cost<const D: usize, V: Vertex<D>>(
    poses: &[V],
    edges: &[Link<'_, D, V>],
    active: &[bool; D],
) -> f64 {
    edges
        .iter()
        .map(|e| {
            let r = V::error(&poses[e.from], &poses[e.to], e.measurement);
            // A fixed scale takes no part in the cost (its residual stays what it is).
            let r = if active.iter().all(|a| *a) { r } else { masked(r, active) };
            0.5 * (r.transpose() * e.information * r)[(0, 0)]
        })
        .sum()
}

const STEP: f64 = 1e-6;

/// The Jacobian of an edge's error with respect to a left perturbation of its second vertex, by
/// central differences (the columns of fixed directions zero). A left perturbation `δ` of the
/// first vertex changes the error by exactly minus that (`Z⁻¹ T_i⁻¹ exp(−δ) T_j` =
/// `E · exp(−Ad(T_j⁻¹) δ)`, and `exp(δ) T_j` gives `E · exp(Ad(T_j⁻¹) δ)`, in any Lie group), so
/// one Jacobian serves both ends.
fn jacobian_to<const D: usize, V: Vertex<D>>(
    from: &V,
    to: &V,
    measurement: &V,
    active: &[bool; D],
) -> SMatrix<f64, D, D> {
    let mut j = SMatrix::<f64, D, D>::zeros();
    for k in (0..D).filter(|&k| active[k]) {
        let mut d = SVector::<f64, D>::zeros();
        d[k] = STEP;
        let plus = V::error(from, &to.perturbed(&d), measurement);
        let minus = V::error(from, &to.perturbed(&-d), measurement);
        j.set_column(k, &((plus - minus) / (2.0 * STEP)));
    }
    j
}

/// Levenberg–Marquardt on the free vertices (see the module documentation), in place.
fn levenberg_marquardt<const D: usize, V: Vertex<D>>(
    poses: &mut Vec<V>,
    fixed: &[bool],
    edges: &[Link<'_, D, V>],
    active: &[bool; D],
    options: &PoseGraphOptions,
) -> Result<PoseGraphSummary, PoseGraphError> {
    let n = poses.len();
    for (k, e) in edges.iter().enumerate() {
        if e.from >= n || e.to >= n || e.from == e.to {
            return Err(PoseGraphError::BadEdge { edge: k, from: e.from, to: e.to, vertices: n });
        }
    }
    let fixed: Vec<bool> = match fixed.len() {
        0 => (0..n).map(|i| i == 0).collect(),
        m if m == n => fixed.to_vec(),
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
    let initial_cost = total_cost(poses, edges, active);
    let mut summary =
        PoseGraphSummary { initial_cost, final_cost: initial_cost, iterations: 0, converged: false };
    if free == 0 || edges.is_empty() {
        summary.converged = true;
        return Ok(summary);
    }
    let free_of = |v: usize| (block[v] != usize::MAX).then_some(block[v]);
    let pairs = edges.iter().filter_map(|e| Some((free_of(e.from)?, free_of(e.to)?)));
    let pattern = BlockPattern::<D>::new(free, pairs).map_err(|_| PoseGraphError::NotPositiveDefinite)?;
    // Per edge: the diagonal block of `from`, of `to`, and their off-diagonal block (when free).
    let edge_blocks: Vec<[Option<usize>; 3]> = edges
        .iter()
        .map(|e| {
            let (a, b) = (free_of(e.from), free_of(e.to));
            [a, b, a.zip(b).and_then(|(a, b)| pattern.block(a, b))]
        })
        .collect();
    let mut lambda = options.initial_lambda;
    let mut current = initial_cost;
    let mut values = vec![SMatrix::<f64, D, D>::zeros(); pattern.len()];
    let mut gradient = vec![0.0; D * free];
    while summary.iterations < options.max_iterations {
        // Normal equations H δ = −g by blocks; an edge adds M = JᵀΩJ to both diagonal blocks,
        // −M off the diagonal, and ∓JᵀΩr to the gradients (J_from = −J_to).
        values.iter_mut().for_each(|m| *m = SMatrix::zeros());
        gradient.iter_mut().for_each(|g| *g = 0.0);
        for (e, [a, b, off]) in edges.iter().zip(&edge_blocks) {
            let (ti, tj) = (&poses[e.from], &poses[e.to]);
            let r = masked(V::error(ti, tj, e.measurement), active);
            let j = jacobian_to(ti, tj, e.measurement, active);
            let jt_omega = j.transpose() * e.information;
            let m = jt_omega * j;
            let g = jt_omega * r;
            if let Some(a) = *a {
                values[a] += m;
                for k in 0..D {
                    gradient[D * a + k] -= g[k];
                }
            }
            if let Some(b) = *b {
                values[b] += m;
                for k in 0..D {
                    gradient[D * b + k] += g[k];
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
            let mut candidate = poses.clone();
            for i in 0..n {
                if !fixed[i] {
                    let d = masked(SVector::<f64, D>::from_fn(|k, _| step[D * block[i] + k]), active);
                    candidate[i] = candidate[i].perturbed(&d);
                }
            }
            let old = std::mem::replace(poses, candidate);
            let new_cost = total_cost(poses, edges, active);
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
            *poses = old;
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

    /// The SE(3) ring as a Sim(3) graph, every scale 1.
    fn as_sim3(graph: &PoseGraph, fix_scale: bool) -> Sim3Graph {
        let mut information = Matrix7::identity();
        for e in &graph.edges {
            information.fixed_view_mut::<6, 6>(0, 0).copy_from(&e.information);
        }
        Sim3Graph {
            poses: graph.poses.iter().map(Sim3::from_se3).collect(),
            fixed: graph.fixed.clone(),
            edges: graph
                .edges
                .iter()
                .map(|e| Sim3Edge {
                    from: e.from,
                    to: e.to,
                    measurement: Sim3::from_se3(&e.measurement),
                    information,
                })
                .collect(),
            fix_scale,
        }
    }

    /// With the scale held, the Sim(3) graph is the SE(3) one: the same minimum.
    #[test]
    fn a_fixed_scale_sim3_graph_is_the_se3_graph() {
        let (mut se3, _) = ring(40, 0.01);
        let mut sim3 = as_sim3(&se3, true);
        let a = optimize(&mut se3, &PoseGraphOptions::default()).unwrap();
        let b = optimize_sim3(&mut sim3, &PoseGraphOptions::default()).unwrap();
        assert!((a.initial_cost - b.initial_cost).abs() < 1e-9 * a.initial_cost, "{a:?} {b:?}");
        assert!((a.final_cost - b.final_cost).abs() < 1e-6 * a.final_cost.max(1e-12), "{a:?} {b:?}");
        for (p, q) in se3.poses.iter().zip(&sim3.poses) {
            assert_eq!(q.scale, 1.0);
            assert!((p.translation.vector - q.translation).norm() < 1e-6);
            assert!(p.rotation.angle_to(&q.rotation) < 1e-8);
        }
    }

    /// Scale drift: the truth has a scale per vertex, shrinking around the ring; the start is
    /// dead-reckoned with every scale 1 after the first. Exact measurements are met exactly,
    /// scales included, only when the scale is free.
    #[test]
    fn a_free_scale_corrects_scale_drift() {
        let (se3, _) = ring(30, 0.0);
        let truth: Vec<Sim3> = se3
            .poses
            .iter()
            .enumerate()
            .map(|(i, p)| Sim3::new(p.rotation, p.translation.vector, 1.0 - 0.01 * i as f64))
            .collect();
        let edges: Vec<Sim3Edge> = se3
            .edges
            .iter()
            .map(|e| Sim3Edge {
                from: e.from,
                to: e.to,
                measurement: truth[e.from].inverse().compose(&truth[e.to]),
                information: Matrix7::identity(),
            })
            .collect();
        let mut poses = vec![truth[0]];
        for e in edges.iter().take(29) {
            let next = Sim3 { scale: 1.0, ..poses[e.from].compose(&e.measurement) };
            poses.push(next);
        }
        let start = Sim3Graph { poses, fixed: Vec::new(), edges, fix_scale: false };
        let mut free = start.clone();
        let s = optimize_sim3(&mut free, &PoseGraphOptions::default()).unwrap();
        assert!(s.initial_cost > 1e-3 && s.final_cost < 1e-16, "{s:?}");
        for (p, t) in free.poses.iter().zip(&truth) {
            assert!((p.scale - t.scale).abs() < 1e-8, "scale {} vs {}", p.scale, t.scale);
            assert!((p.translation - t.translation).norm() < 1e-7);
        }
        let mut held = Sim3Graph { fix_scale: true, ..start };
        let h = optimize_sim3(&mut held, &PoseGraphOptions::default()).unwrap();
        assert!(held.poses.iter().skip(1).all(|p| p.scale == 1.0));
        assert!(h.final_cost > 1e3 * s.final_cost.max(1e-20), "{h:?}");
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
