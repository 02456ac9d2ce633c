//! The built-in trajectory: a town block driven twice, then a second, larger loop that closes on
//! the first, with KITTI-like speeds (slower in the turns) and a little pitch and roll.

use geometry::Se3;
use geometry::nalgebra::{Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3};

/// Corner waypoints `(x, z)` of one cycle, metres, driven with right turns (KITTI axes: x right,
/// z forward, seen from above). The cycle repeats for longer runs.
const CYCLE: [(f64, f64); 16] = [
    (0.0, 50.0),
    (70.0, 50.0),
    (70.0, 0.0),
    (0.0, 0.0),
    (0.0, 50.0),
    (70.0, 50.0),
    (70.0, 0.0),
    (0.0, 0.0),
    (0.0, 50.0),
    (140.0, 50.0),
    (140.0, 0.0),
    (70.0, 0.0),
    (70.0, 50.0),
    (140.0, 50.0),
    (140.0, 0.0),
    (0.0, 0.0),
];
/// Arc length of a right-angle turn, metres (its tightest radius is 2 L / (3 π) ≈ 8.5 m).
const TURN_LENGTH_M: f64 = 20.0;
const START: (f64, f64) = (0.0, 4.0);
/// Metres per frame at 10 Hz on straights and in turns.
const FAST_M_PER_FRAME: f64 = 1.25;
const SLOW_M_PER_FRAME: f64 = 0.55;

/// The route as a dense polyline (≤ 0.25 m spacing) with the distance of each point to the
/// nearest turn.
struct Route {
    points: Vec<(f64, f64)>,
    arc: Vec<f64>,
    to_turn: Vec<f64>,
}

fn route(cycles: usize) -> Route {
    let mut corners = vec![START];
    for _ in 0..cycles {
        corners.extend_from_slice(&CYCLE);
    }
    let mut points = vec![START];
    let mut turns = Vec::new();
    let push_line = |points: &mut Vec<(f64, f64)>, to: (f64, f64)| {
        let from = *points.last().unwrap_or(&to);
        let length = (to.0 - from.0).hypot(to.1 - from.1);
        let steps = (length / 0.25).ceil().max(1.0) as usize;
        for k in 1..=steps {
            let f = k as f64 / steps as f64;
            points.push((from.0 + f * (to.0 - from.0), from.1 + f * (to.1 - from.1)));
        }
    };
    for w in corners.windows(3) {
        let (a, b, c) = (w[0], w[1], w[2]);
        let din = ((b.0 - a.0) / (b.0 - a.0).hypot(b.1 - a.1), (b.1 - a.1) / (b.0 - a.0).hypot(b.1 - a.1));
        let dout = ((c.0 - b.0) / (c.0 - b.0).hypot(c.1 - b.1), (c.1 - b.1) / (c.0 - b.0).hypot(c.1 - b.1));
        let straight = (din.0 * dout.0 + din.1 * dout.1) > 0.999;
        if straight {
            push_line(&mut points, b);
            continue;
        }
        // A right-angle turn whose heading follows a smoothstep of the arc length, so the yaw
        // rate ramps up and down as a driver steers (a circular fillet would start the yaw rate
        // at full value in one frame, which no car does).
        let sign = if din.0 * dout.1 - din.1 * dout.0 > 0.0 { 1.0 } else { -1.0 };
        let steps = 80;
        let ds = TURN_LENGTH_M / steps as f64;
        let heading = |k: usize| {
            let x = k as f64 / steps as f64;
            let theta = sign * std::f64::consts::FRAC_PI_2 * x * x * (3.0 - 2.0 * x);
            let (sin, cos) = theta.sin_cos();
            (din.0 * cos - din.1 * sin, din.0 * sin + din.1 * cos)
        };
        // The turn starts where its symmetric curve ends as far past the corner as it began before.
        let reach: f64 = (0..steps)
            .map(|k| {
                let (h0, h1) = (heading(k), heading(k + 1));
                0.5 * ds * (h0.0 * din.0 + h0.1 * din.1 + h1.0 * din.0 + h1.1 * din.1)
            })
            .sum();
        let entry = (b.0 - reach * din.0, b.1 - reach * din.1);
        push_line(&mut points, entry);
        let mut at = entry;
        for k in 0..steps {
            let (h0, h1) = (heading(k), heading(k + 1));
            at = (at.0 + 0.5 * ds * (h0.0 + h1.0), at.1 + 0.5 * ds * (h0.1 + h1.1));
            points.push(at);
        }
        turns.push(points.len() - steps / 2);
    }
    if let Some(&last) = corners.last() {
        push_line(&mut points, last);
    }
    let mut arc = vec![0.0];
    for k in 1..points.len() {
        let (a, b) = (points[k - 1], points[k]);
        arc.push(arc[k - 1] + (b.0 - a.0).hypot(b.1 - a.1));
    }
    let to_turn = arc
        .iter()
        .map(|&s| turns.iter().map(|&t| (arc[t] - s).abs()).fold(f64::INFINITY, f64::min))
        .collect();
    Route { points, arc, to_turn }
}

impl Route {
    /// Position, unit tangent and distance to the nearest turn at arc length `s`. The tangent is
    /// interpolated between the polyline's vertex tangents, so the heading has no steps.
    fn sample(&self, s: f64) -> ((f64, f64), (f64, f64), f64) {
        let i = self.arc.partition_point(|&a| a < s).clamp(1, self.points.len() - 1);
        let (a, b) = (self.points[i - 1], self.points[i]);
        let span = (self.arc[i] - self.arc[i - 1]).max(1e-12);
        let f = ((s - self.arc[i - 1]) / span).clamp(0.0, 1.0);
        let (ta, tb) = (self.vertex_tangent(i - 1), self.vertex_tangent(i));
        let t = (ta.0 + f * (tb.0 - ta.0), ta.1 + f * (tb.1 - ta.1));
        let len = t.0.hypot(t.1).max(1e-12);
        ((a.0 + f * (b.0 - a.0), a.1 + f * (b.1 - a.1)), (t.0 / len, t.1 / len), self.to_turn[i])
    }

    /// The unit tangent at vertex `i`: the direction from its predecessor to its successor.
    fn vertex_tangent(&self, i: usize) -> (f64, f64) {
        let (a, b) = (self.points[i.saturating_sub(1)], self.points[(i + 1).min(self.points.len() - 1)]);
        let len = (b.0 - a.0).hypot(b.1 - a.1).max(1e-12);
        ((b.0 - a.0) / len, (b.1 - a.1) / len)
    }
}

/// `frames` poses `world_from_camera` at 10 Hz along the built-in route; frame 0 is the identity.
pub fn builtin_trajectory(frames: usize) -> Vec<Se3> {
    // One cycle is about 790 m; enough cycles for the frames asked.
    let cycles = 1 + frames / 600;
    let route = route(cycles);
    let total = *route.arc.last().unwrap_or(&0.0);
    let mut poses = Vec::with_capacity(frames);
    let mut s: f64 = 0.0;
    let mut speed = SLOW_M_PER_FRAME;
    for frame in 0..frames {
        let (position, tangent, to_turn) = route.sample(s.min(total));
        let yaw_forward = Vector3::new(tangent.0, 0.0, tangent.1);
        let down = Vector3::new(0.0, 1.0, 0.0);
        let right = down.cross(&yaw_forward);
        let level = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[right, down, yaw_forward]));
        let t = frame as f64 * 0.1;
        // Suspension: small pitch and roll oscillations, zero at frame 0.
        let pitch = 0.004 * (1.3 * t).sin() + 0.002 * (3.1 * t).sin();
        let roll = 0.003 * (0.9 * t).sin();
        let wobble = Rotation3::from_euler_angles(pitch, 0.0, roll);
        let rotation = UnitQuaternion::from_rotation_matrix(&(level * wobble));
        poses.push(Se3::from_parts(Translation3::new(position.0, 0.0, position.1), rotation));
        // Smooth speed: slow near turns, fast on straights, and never a jump.
        let target = SLOW_M_PER_FRAME
            + (FAST_M_PER_FRAME - SLOW_M_PER_FRAME) * ((to_turn - 8.0) / 25.0).clamp(0.0, 1.0);
        speed += (target - speed).clamp(-0.04, 0.03);
        s += speed;
    }
    let first_inverse = poses.first().map(|p| p.inverse()).unwrap_or_else(Se3::identity);
    poses.iter().map(|p| first_inverse * p).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn starts_at_identity_and_moves_like_a_car() {
        let poses = builtin_trajectory(800);
        assert!(poses[0].translation.vector.norm() < 1e-12 && poses[0].rotation.angle() < 1e-12);
        let steps: Vec<f64> =
            poses.windows(2).map(|w| (w[1].translation.vector - w[0].translation.vector).norm()).collect();
        assert!(
            steps.iter().all(|&s| (0.4..1.4).contains(&s)),
            "speeds {:?}",
            steps.iter().fold((9.0f64, 0.0f64), |a, &s| (a.0.min(s), a.1.max(s)))
        );
        // The camera stays level (y constant) and turns by right angles in the corners.
        assert!(poses.iter().all(|p| p.translation.vector.y.abs() < 1e-9));
        // The yaw rate changes by at most 0.5° per frame² (no instant steering).
        let yaw: Vec<f64> = poses.windows(2).map(|w| (w[0].inverse() * w[1]).rotation.angle()).collect();
        let jerk = yaw.windows(2).map(|w| (w[1] - w[0]).abs().to_degrees()).fold(0.0, f64::max);
        assert!(jerk < 0.5, "yaw rate step {jerk}° per frame");
    }
}
