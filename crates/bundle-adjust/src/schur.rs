//! The Levenberg–Marquardt solve of [`crate::ba`]: the Schur complement of the points, the
//! block-sparse reduced camera system, and the passes over the points spread over threads.
//!
//! The points are split into consecutive chunks by the problem alone (about
//! [`CHUNK_OBSERVATIONS`] observations each, at most [`MAX_CHUNKS`]). A chunk keeps its points,
//! their linearization and their inverted blocks from pass to pass; each pass (cost,
//! linearization, Schur complement, back-substitution) runs chunk by chunk on the calling
//! thread and on `threads − 1` helpers started once per solve, whichever takes a chunk first,
//! and the caller adds the chunks' sums in chunk order. The result is therefore the same to the
//! last bit for any number of threads, and a core that is busy elsewhere holds nobody up.

use std::ops::Range;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::mpsc::{Sender, channel};
use std::sync::{Arc, Condvar, Mutex, PoisonError};
use std::thread::ScopedJoinHandle;
use std::time::Duration;

use geometry::nalgebra::{Matrix3, Matrix6, Matrix6x3, Point3, Vector2, Vector3, Vector6};
use geometry::{Pinhole, Se3, se3_exp};

use crate::ba::{Linearized, Problem, Summary, huber, linearize_seen, residual_seen, threshold};
use crate::pose::Measurement;
use crate::sparse::BlockPattern;

/// A chunk of points is given about this many observations (at most [`MAX_CHUNKS`] chunks).
const CHUNK_OBSERVATIONS: usize = 1024;
/// Chunks of a solve: more than the cores of the machines it is meant for, so that uneven chunks
/// even out, few enough that the per-chunk sums of the reduced system stay small.
const MAX_CHUNKS: usize = 16;

/// An active observation as the passes read it: stored in point order, so that a pass over a
/// chunk of points reads its edges in one run of memory.
#[derive(Clone, Copy)]
struct Edge {
    pose: usize,
    /// The pose's block in the reduced system, `usize::MAX` for a fixed pose.
    block: usize,
    measurement: Measurement,
    information: f64,
}

/// A pose as a rotation matrix and a translation, made once a pass rather than per observation.
type Rigid = (Matrix3<f64>, Vector3<f64>);

fn rigid(poses: &[Se3]) -> Arc<Vec<Rigid>> {
    Arc::new(
        poses.iter().map(|p| (p.rotation.to_rotation_matrix().into_inner(), p.translation.vector)).collect(),
    )
}

/// The structure of the reduced camera system of one problem, fixed while it is solved: which
/// pose blocks are free, which observations each point has, and for each pair of its
/// observations from free poses the block of the system it adds to.
struct ReducedSystem {
    free: usize,
    /// Block of each pose, `None` when fixed.
    block: Vec<Option<usize>>,
    /// Per point: its active observations, `point_at[j]..point_at[j + 1]` of `edges`.
    point_at: Vec<usize>,
    edges: Vec<Edge>,
    /// Per point: the stored block of each pair `(x, k ≥ x)` of its free observations, in order,
    /// from `pair_at[j]`.
    pair_at: Vec<usize>,
    pairs: Vec<usize>,
    pattern: BlockPattern<6>,
    /// Consecutive ranges of points, each with about [`CHUNK_OBSERVATIONS`] edges.
    chunks: Vec<Range<usize>>,
}

impl ReducedSystem {
    /// `None` when a pattern cannot be made (no free pose is fine: an empty system).
    fn new(problem: &Problem) -> Option<Self> {
        // Free poses get consecutive blocks.
        let mut block = vec![None; problem.poses.len()];
        let mut free = 0;
        for (b, fixed) in block.iter_mut().zip(&problem.fixed) {
            if !fixed {
                *b = Some(free);
                free += 1;
            }
        }
        // Edges in point order, by counting sort: a point's edges keep the observations' order.
        let n = problem.points.len();
        let active = || problem.observations.iter().zip(&problem.active).filter(|(_, active)| **active);
        let mut point_at = vec![0; n + 1];
        for (o, _) in active() {
            point_at[o.point + 1] += 1;
        }
        for j in 0..n {
            point_at[j + 1] += point_at[j];
        }
        let mut fill = point_at.clone();
        let empty =
            Edge { pose: 0, block: 0, measurement: Measurement::Mono(Vector2::zeros()), information: 0.0 };
        let mut edges = vec![empty; point_at[n]];
        for (o, _) in active() {
            let block = block[o.pose].unwrap_or(usize::MAX);
            edges[fill[o.point]] =
                Edge { pose: o.pose, block, measurement: o.measurement, information: o.information };
            fill[o.point] += 1;
        }
        let mut pair_keys = Vec::new();
        let mut pair_at = Vec::with_capacity(n + 1);
        let mut free_blocks = Vec::new();
        for j in 0..n {
            pair_at.push(pair_keys.len());
            free_blocks.clear();
            let blocks = edges[point_at[j]..point_at[j + 1]].iter().map(|e| e.block);
            free_blocks.extend(blocks.filter(|&b| b != usize::MAX));
            for (x, &bi) in free_blocks.iter().enumerate() {
                for &bk in &free_blocks[x..] {
                    pair_keys.push((bi, bk));
                }
            }
        }
        pair_at.push(pair_keys.len());
        let pattern = BlockPattern::new(free, pair_keys.iter().copied()).ok()?;
        let pairs = pair_keys.iter().map(|&(a, b)| pattern.block(a, b).unwrap_or(usize::MAX)).collect();
        let count = edges.len().div_ceil(CHUNK_OBSERVATIONS).clamp(1, MAX_CHUNKS);
        let mut chunks = Vec::with_capacity(count);
        let mut start = 0;
        for k in 1..=count {
            let end = if k == count {
                n
            } else {
                point_at.partition_point(|&at| at < edges.len() * k / count).clamp(start, n)
            };
            chunks.push(start..end);
            start = end;
        }
        Some(Self { free, block, point_at, edges, pair_at, pairs, pattern, chunks })
    }

    /// The edges of point `j`, with the index of the first of them among its chunk's edges
    /// (`first` being the chunk's first edge).
    fn point_edges(&self, j: usize, first: usize) -> (usize, &[Edge]) {
        (self.point_at[j] - first, &self.edges[self.point_at[j]..self.point_at[j + 1]])
    }
}

/// A pass over the chunks, each chunk run by whichever thread takes it.
enum Job {
    /// The robust cost at these poses and the chunks' current points.
    Cost(Arc<Vec<Rigid>>),
    /// Linearize at these poses and the current points, and keep the result.
    Linearize(Arc<Vec<Rigid>>),
    /// The Schur complement of the kept linearization with the point blocks damped by λ.
    Schur(f64),
    /// Back-substitute this pose step into candidate points and return the cost there, with
    /// these candidate poses.
    Try(Arc<Vec<f64>>, Arc<Vec<Rigid>>),
    /// The candidate points become the current ones.
    Accept,
}

/// One chunk's answer to a [`Job`].
enum Reply {
    Cost(f64),
    /// The free poses' blocks `A_i`, gradients, and the largest diagonal entry of the points'.
    Linear(Vec<Matrix6<f64>>, Vec<f64>, f64),
    /// The chunk's terms of the reduced system's stored blocks and right-hand side.
    Schur(Vec<Matrix6<f64>>, Vec<f64>),
    None,
}

/// What a chunk keeps from pass to pass.
struct Chunk {
    points: Range<usize>,
    current: Vec<Point3<f64>>,
    candidate: Vec<Point3<f64>>,
    /// The points' blocks `C_j = Σ Jₗᵀ W Jₗ` and gradients `Σ Jₗᵀ W r`.
    c: Vec<Matrix3<f64>>,
    gl: Vec<Vector3<f64>>,
    /// Per edge of the chunk, its coupling `B = Jₚᵀ W Jₗ` (zero for a fixed pose or an
    /// observation behind its camera).
    b: Vec<Matrix6x3<f64>>,
    /// `(C_j + λI)⁻¹` of the last Schur pass (zero where it has none).
    c_inv: Vec<Matrix3<f64>>,
}

/// The camera and cost of one solve.
#[derive(Clone, Copy)]
struct Model<'a> {
    camera: &'a Pinhole,
    bf: f64,
    robust: bool,
}

impl Chunk {
    /// Runs one pass on this chunk.
    fn run(&mut self, job: &Job, system: &ReducedSystem, model: &Model<'_>) -> Reply {
        match job {
            Job::Cost(poses) => Reply::Cost(self.cost(system, model, poses, false)),
            Job::Linearize(poses) => self.linearize(system, model, poses),
            Job::Schur(lambda) => self.schur(system, *lambda),
            Job::Try(dp, poses) => {
                self.back_substitute(system, dp);
                Reply::Cost(self.cost(system, model, poses, true))
            }
            Job::Accept => {
                std::mem::swap(&mut self.current, &mut self.candidate);
                Reply::None
            }
        }
    }

    /// The robust cost of the chunk's edges at `poses` and its current (or candidate) points.
    fn cost(&self, system: &ReducedSystem, model: &Model<'_>, poses: &[Rigid], candidate: bool) -> f64 {
        let points = if candidate { &self.candidate } else { &self.current };
        let mut sum = 0.0;
        for (j, x) in self.points.clone().zip(points) {
            for e in &system.edges[system.point_at[j]..system.point_at[j + 1]] {
                let (rotation, translation) = &poses[e.pose];
                let p = Point3::from(rotation * x.coords + translation);
                let r = residual_seen(model.camera, model.bf, &p, &e.measurement);
                let e2 = r.map_or(f64::INFINITY, |r| e.information * r.norm_squared());
                sum += huber(e2, threshold(&e.measurement), model.robust).0;
            }
        }
        sum
    }

    /// Linearizes the chunk's edges at `poses` and its current points; keeps the point terms
    /// and returns the pose terms.
    fn linearize(&mut self, system: &ReducedSystem, model: &Model<'_>, poses: &[Rigid]) -> Reply {
        let free = system.free;
        let mut a = vec![Matrix6::<f64>::zeros(); free];
        let mut gp = vec![0.0; 6 * free];
        let first = system.point_at[self.points.start];
        self.c.iter_mut().for_each(|m| *m = Matrix3::zeros());
        self.gl.iter_mut().for_each(|v| *v = Vector3::zeros());
        for (local, j) in self.points.clone().enumerate() {
            let (slot, edges) = system.point_edges(j, first);
            for (slot, e) in (slot..).zip(edges) {
                let (rotation, translation) = &poses[e.pose];
                let p = Point3::from(rotation * self.current[local].coords + translation);
                // Every slot of `b` is written once a pass (a zero where the edge adds nothing).
                let Some(l) = linearize_seen(model.camera, model.bf, &p, rotation, &e.measurement) else {
                    self.b[slot] = Matrix6x3::zeros();
                    continue;
                };
                let e2 = e.information * l.residual.norm_squared();
                let (_, w) = huber(e2, threshold(&e.measurement), model.robust);
                let weight = e.information * w;
                let pose =
                    (e.block != usize::MAX).then(|| (&mut a[e.block], &mut gp[6 * e.block..6 * e.block + 6]));
                let (c, gl) = (&mut self.c[local], &mut self.gl[local]);
                // A monocular measurement's third row is zero: its products take two rows.
                self.b[slot] = match e.measurement {
                    Measurement::Mono(_) => add_edge::<2>(&l, weight, c, gl, pose),
                    Measurement::Stereo { .. } => add_edge::<3>(&l, weight, c, gl, pose),
                };
            }
        }
        let max_c = self.c.iter().flat_map(|m| [m[(0, 0)], m[(1, 1)], m[(2, 2)]]).fold(0.0, f64::max);
        Reply::Linear(a, gp, max_c)
    }

    /// The chunk's terms of `S = A − Σ_j B_j C_j⁻¹ B_jᵀ` (stored lower blocks) and of
    /// `rhs = −g_p + Σ_j B_j C_j⁻¹ g_l`, with `C_j` damped by λ; keeps the inverses.
    fn schur(&mut self, system: &ReducedSystem, lambda: f64) -> Reply {
        let mut values = vec![Matrix6::<f64>::zeros(); system.pattern.len()];
        let mut rhs = vec![0.0; 6 * system.free];
        let first = system.point_at[self.points.start];
        // Per free observation of the point: its block, B_i C⁻¹ and its slot in `b`.
        let mut bc: Vec<(usize, Matrix6x3<f64>, usize)> = Vec::new();
        for (local, j) in self.points.clone().enumerate() {
            let damped = self.c[local] + Matrix3::identity() * lambda;
            let Some(inv) = damped.try_inverse() else {
                self.c_inv[local] = Matrix3::zeros();
                continue;
            };
            self.c_inv[local] = inv;
            bc.clear();
            let (slot, edges) = system.point_edges(j, first);
            for (slot, e) in (slot..).zip(edges) {
                if e.block != usize::MAX {
                    bc.push((e.block, self.b[slot] * inv, slot));
                }
            }
            let mut pair = system.pair_at[j];
            for (x, &(bi, ref bci, _)) in bc.iter().enumerate() {
                let r = bci * self.gl[local];
                for k in 0..6 {
                    rhs[6 * bi + k] += r[k];
                }
                for (y, &(bk, _, k_slot)) in bc.iter().enumerate().skip(x) {
                    // The (bi, bk) block of B C⁻¹ Bᵀ, B_i C⁻¹ B_kᵀ; stored blocks are the lower
                    // ones, so above the diagonal its transpose B_k (B_i C⁻¹)ᵀ goes in.
                    let target = &mut values[system.pairs[pair]];
                    pair += 1;
                    let bk_mat = &self.b[k_slot];
                    if bi > bk || (bi == bk && x == y) {
                        subtract_product(target, bci, bk_mat);
                    } else if bi < bk {
                        subtract_product(target, bk_mat, bci);
                    } else {
                        subtract_product(target, bci, bk_mat);
                        subtract_product(target, bk_mat, bci);
                    }
                }
            }
        }
        Reply::Schur(values, rhs)
    }

    /// Candidate points `x_j + δl_j`, `δl_j = C⁻¹ (−g_l − Σ B_iᵀ δp_i)`.
    fn back_substitute(&mut self, system: &ReducedSystem, dp: &[f64]) {
        let first = system.point_at[self.points.start];
        for (local, j) in self.points.clone().enumerate() {
            let mut v = -self.gl[local];
            let (slot, edges) = system.point_edges(j, first);
            for (slot, e) in (slot..).zip(edges) {
                if e.block != usize::MAX {
                    let b = e.block;
                    v -= self.b[slot].transpose() * Vector6::from_column_slice(&dp[6 * b..6 * b + 6]);
                }
            }
            self.candidate[local] = self.current[local] + self.c_inv[local] * v;
        }
    }
}

/// Adds one edge's terms (its first `R` rows) to its point's block `c` and gradient `gl`, and,
/// for a free pose, to the pose's block and gradient; returns its coupling `B = Jₚᵀ W Jₗ` (zero
/// for a fixed pose).
fn add_edge<const R: usize>(
    l: &Linearized,
    weight: f64,
    c: &mut Matrix3<f64>,
    gl: &mut Vector3<f64>,
    pose: Option<(&mut Matrix6<f64>, &mut [f64])>,
) -> Matrix6x3<f64> {
    let jp = l.d_pose.fixed_rows::<R>(0);
    let jl = l.d_point.fixed_rows::<R>(0);
    let r = l.residual.fixed_rows::<R>(0);
    let wjl_t = (weight * jl).transpose();
    *c += wjl_t * jl;
    *gl += wjl_t * r;
    let Some((a, gp)) = pose else { return Matrix6x3::zeros() };
    let wjp_t = (weight * jp).transpose();
    *a += wjp_t * jp;
    let g = wjp_t * r;
    for (sum, x) in gp.iter_mut().zip(g.iter()) {
        *sum += x;
    }
    wjp_t * jl
}

/// `target −= a bᵀ` for 6×3 `a` and `b`, written out so that it inlines and vectorizes (the
/// innermost work of the Schur complement).
#[inline]
fn subtract_product(target: &mut Matrix6<f64>, a: &Matrix6x3<f64>, b: &Matrix6x3<f64>) {
    for c in 0..6 {
        let (b0, b1, b2) = (b[(c, 0)], b[(c, 1)], b[(c, 2)]);
        for r in 0..6 {
            target[(r, c)] -= a[(r, 0)] * b0 + a[(r, 1)] * b1 + a[(r, 2)] * b2;
        }
    }
}

/// One pass in progress: the chunks are taken in turn by whichever worker comes first (a busy
/// core does not hold the others up), and their replies kept by chunk.
struct Pass {
    job: Job,
    next: AtomicUsize,
    /// Chunks done, and their replies.
    done: Mutex<(usize, Vec<Option<Reply>>)>,
    finished: Condvar,
}

impl Pass {
    /// Takes chunks until none is left.
    fn work(&self, chunks: &[Mutex<Chunk>], system: &ReducedSystem, model: &Model<'_>) {
        loop {
            let k = self.next.fetch_add(1, Ordering::Relaxed);
            let Some(chunk) = chunks.get(k) else { break };
            let reply = chunk.lock().unwrap_or_else(PoisonError::into_inner).run(&self.job, system, model);
            let mut done = self.done.lock().unwrap_or_else(PoisonError::into_inner);
            done.1[k] = Some(reply);
            done.0 += 1;
            if done.0 == chunks.len() {
                self.finished.notify_all();
            }
        }
    }
}

/// The chunks, and the channels that wake the helper threads for a pass.
struct Team<'s, 'scope> {
    chunks: &'s [Mutex<Chunk>],
    system: &'s ReducedSystem,
    model: Model<'s>,
    helpers: Vec<(Sender<Arc<Pass>>, ScopedJoinHandle<'scope, ()>)>,
}

impl Team<'_, '_> {
    /// Runs `job` on every chunk, the calling thread among the workers; the replies in chunk
    /// order.
    fn run(&mut self, job: Job) -> Vec<Reply> {
        let n = self.chunks.len();
        let pass = Arc::new(Pass {
            job,
            next: AtomicUsize::new(0),
            done: Mutex::new((0, (0..n).map(|_| None).collect())),
            finished: Condvar::new(),
        });
        for (wake, _) in &self.helpers {
            let _ = wake.send(Arc::clone(&pass));
        }
        pass.work(self.chunks, self.system, &self.model);
        let mut done = pass.done.lock().unwrap_or_else(PoisonError::into_inner);
        while done.0 < n {
            // A helper that panicked leaves its chunk undone: stop waiting, the solve's end
            // passes its panic on.
            if self.helpers.iter().any(|(_, handle)| handle.is_finished()) {
                break;
            }
            done = pass
                .finished
                .wait_timeout(done, Duration::from_millis(20))
                .unwrap_or_else(PoisonError::into_inner)
                .0;
        }
        std::mem::take(&mut done.1).into_iter().map(|r| r.unwrap_or(Reply::None)).collect()
    }

    fn cost(&mut self, poses: &[Se3], job: impl FnOnce(Arc<Vec<Rigid>>) -> Job) -> f64 {
        self.run(job(rigid(poses))).into_iter().map(|r| if let Reply::Cost(c) = r { c } else { 0.0 }).sum()
    }
}

/// Levenberg–Marquardt on `problem` (see [`crate::ba::solve_until`]).
pub(crate) fn solve(
    problem: &mut Problem,
    camera: &Pinhole,
    bf: f64,
    iterations: usize,
    robust: bool,
    threads: usize,
    stop: &dyn Fn() -> bool,
) -> Summary {
    let Some(system) = ReducedSystem::new(problem) else {
        let cost = problem.cost(camera, bf, robust);
        return Summary { initial_cost: cost, final_cost: cost, accepted: 0 };
    };
    let model = Model { camera, bf, robust };
    let chunks: Vec<Mutex<Chunk>> = system
        .chunks
        .iter()
        .map(|points| {
            let edges = system.point_at[points.end] - system.point_at[points.start];
            let n = points.len();
            Mutex::new(Chunk {
                points: points.clone(),
                current: problem.points[points.clone()].to_vec(),
                candidate: problem.points[points.clone()].to_vec(),
                c: vec![Matrix3::zeros(); n],
                gl: vec![Vector3::zeros(); n],
                b: vec![Matrix6x3::zeros(); edges],
                c_inv: vec![Matrix3::zeros(); n],
            })
        })
        .collect();
    let summary = std::thread::scope(|s| {
        let helpers = (1..threads.clamp(1, chunks.len()))
            .map(|_| {
                let (wake, passes) = channel::<Arc<Pass>>();
                let (chunks, system) = (&chunks[..], &system);
                let handle = s.spawn(move || {
                    while let Ok(pass) = passes.recv() {
                        pass.work(chunks, system, &model);
                    }
                });
                (wake, handle)
            })
            .collect();
        let mut team = Team { chunks: &chunks, system: &system, model, helpers };
        iterate(&mut team, problem, iterations, stop)
        // Dropping the team closes the channels; the scope then joins the helpers.
    });
    for chunk in chunks {
        let chunk = chunk.into_inner().unwrap_or_else(PoisonError::into_inner);
        problem.points[chunk.points.clone()].copy_from_slice(&chunk.current);
    }
    summary
}

/// The Levenberg–Marquardt iterations; the points live in the team's chunks, the poses in
/// `problem`.
fn iterate(
    team: &mut Team<'_, '_>,
    problem: &mut Problem,
    iterations: usize,
    stop: &dyn Fn() -> bool,
) -> Summary {
    let system = team.system;
    let free = system.free;
    let initial_cost = team.cost(&problem.poses, Job::Cost);
    let mut current = initial_cost;
    let mut lambda: Option<f64> = None;
    let mut nu = 2.0;
    let mut accepted = 0;
    let mut candidate_poses = Vec::new();
    for _ in 0..iterations {
        if stop() {
            break;
        }
        let before = current;
        // Normal equations: pose blocks A_i and gradients summed over the chunks in order.
        let mut a = vec![Matrix6::<f64>::zeros(); free];
        let mut gp = vec![0.0; 6 * free];
        let mut max_c: f64 = 0.0;
        for reply in team.run(Job::Linearize(rigid(&problem.poses))) {
            if let Reply::Linear(part_a, part_gp, part_max) = reply {
                a.iter_mut().zip(&part_a).for_each(|(sum, x)| *sum += x);
                gp.iter_mut().zip(&part_gp).for_each(|(sum, x)| *sum += x);
                max_c = max_c.max(part_max);
            }
        }
        let lambda_now = *lambda.get_or_insert_with(|| {
            let max_a = a.iter().flat_map(|m| (0..6).map(move |k| m[(k, k)])).fold(0.0, f64::max);
            1e-5 * max_a.max(max_c).max(1e-12)
        });
        let mut lam = lambda_now;
        let mut improved = false;
        for _ in 0..10 {
            let mut values = vec![Matrix6::<f64>::zeros(); system.pattern.len()];
            values[..free].copy_from_slice(&a);
            let mut rhs: Vec<f64> = gp.iter().map(|g| -g).collect();
            for reply in team.run(Job::Schur(lam)) {
                if let Reply::Schur(part_values, part_rhs) = reply {
                    values.iter_mut().zip(&part_values).for_each(|(sum, x)| *sum += x);
                    rhs.iter_mut().zip(&part_rhs).for_each(|(sum, x)| *sum += x);
                }
            }
            let dp = if free > 0 {
                system.pattern.solve(&values, |v| v + lam, &rhs).ok()
            } else {
                Some(Vec::new())
            };
            let Some(dp) = dp else {
                lam *= nu;
                nu *= 2.0;
                continue;
            };
            candidate_poses.clone_from(&problem.poses);
            for (pose, b) in candidate_poses.iter_mut().zip(&system.block) {
                if let Some(b) = b {
                    let twist = Vector6::from_column_slice(&dp[6 * b..6 * b + 6]);
                    *pose = se3_exp(&twist) * *pose;
                    pose.rotation.renormalize();
                }
            }
            let dp = Arc::new(dp);
            let new_cost = team.cost(&candidate_poses, |poses| Job::Try(dp, poses));
            if new_cost < current {
                team.run(Job::Accept);
                std::mem::swap(&mut problem.poses, &mut candidate_poses);
                current = new_cost;
                lam = (lam / 3.0).max(1e-12);
                nu = 2.0;
                improved = true;
                accepted += 1;
                break;
            }
            lam *= nu;
            nu *= 2.0;
        }
        lambda = Some(lam);
        // Converged: the last step changed the cost by less than a millionth.
        if !improved || before - current < 1e-6 * before {
            break;
        }
    }
    Summary { initial_cost, final_cost: current, accepted }
}

#[cfg(test)]
pub(crate) fn chunk_count(problem: &Problem) -> usize {
    ReducedSystem::new(problem).map_or(0, |s| s.chunks.len())
}
