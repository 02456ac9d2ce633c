//! Moving objects: cars in the lanes beside the camera's (both ways), parked cars that pull out,
//! cyclists and pedestrians on the sidewalks, pedestrians crossing the road. Each follows its own
//! route in the path's coordinates (arc length along the camera's path, lateral offset to its
//! right), so that traffic drives the same streets as the camera.
//!
//! Nothing a route does hits the camera or a static box: lanes, sidewalk tracks and parking are
//! apart by construction, every actor of a track moves at its track's speed (so none catches
//! up with another), a pull-out waits for a gap in the lane, and a crossing is kept only where
//! its corridor is free and the camera is at least [`CROSSING_CLEARANCE_M`] away while it walks.
//! Where the path revisits a street, actors of the two passes share it and may meet.

use geometry::Se3;

use crate::rng::{Rng, hash};
use crate::world::{Block, Material, PathSamples};

/// Lateral offset of the lanes beside the camera's (the camera drives on the centre line), m.
const LANE_M: f64 = 2.65;
/// Lateral offset of the pedestrians' sidewalk track, m.
const WALK_M: f64 = 7.0;
/// Lateral offset of the cyclists' track at the outer edge of the sidewalk, m.
const BIKE_M: f64 = 7.95;
/// A crossing pedestrian keeps at least this far from the camera, m.
pub(crate) const CROSSING_CLEARANCE_M: f64 = 12.0;
/// Time a parked car takes to pull out into the lane, s.
const PULL_OUT_S: f64 = 4.0;
/// Pedestrians' walking speed, m/s.
const WALK_SPEED: f64 = 1.35;
/// Cyclists' speed, m/s.
const BIKE_SPEED: f64 = 4.5;

/// How an actor moves, in path coordinates.
#[derive(Clone, Copy, Debug)]
enum Route {
    /// Along the path: arc length `s0 + speed · t`, at `lateral`.
    Along { s0: f64, speed: f64, lateral: f64 },
    /// Across the road at arc length `s`, from lateral `from` to `to` at `speed`, starting at `t0`.
    Across { s: f64, t0: f64, from: f64, to: f64, speed: f64 },
    /// Parked at `(s, lateral)` until `t0`, then into the lane at [`LANE_M`], accelerating to
    /// `speed` over [`PULL_OUT_S`].
    PullOut { s: f64, lateral: f64, t0: f64, speed: f64 },
}

impl Route {
    /// Arc length and lateral offset at time `t`, or `None` while the actor is not in the world.
    fn at(&self, t: f64, length: f64) -> Option<(f64, f64)> {
        let (s, lateral) = match *self {
            Self::Along { s0, speed, lateral } => (s0 + speed * t, lateral),
            Self::Across { s, t0, from, to, speed } => {
                let walked = (t - t0) * speed;
                if walked < 0.0 || walked > (to - from).abs() {
                    return None;
                }
                (s, from + walked * (to - from).signum())
            }
            Self::PullOut { s, lateral, t0, speed } => {
                let tau = (t - t0).max(0.0);
                let along = if tau < PULL_OUT_S {
                    speed * tau * tau / (2.0 * PULL_OUT_S)
                } else {
                    speed * (0.5 * PULL_OUT_S + tau - PULL_OUT_S)
                };
                // Out of the parking row within the first 60 % of the manoeuvre.
                let x = (tau / (0.6 * PULL_OUT_S)).min(1.0);
                (s + along, lateral + (LANE_M - lateral) * x * x * (3.0 - 2.0 * x))
            }
        };
        (0.0..=length).contains(&s).then_some((s, lateral))
    }
}

/// One moving object.
#[derive(Clone, Debug)]
pub(crate) struct Actor {
    route: Route,
    material: Material,
    half_u: f32,
    half_w: f32,
    height: f32,
    tone: f32,
    variant: u32,
}

impl Actor {
    /// Its box at time `t`, or `None` while it is not in the world.
    pub(crate) fn block(
        &self,
        path: &PathSamples,
        ground: impl Fn(f64, f64) -> f32,
        t: f64,
    ) -> Option<Block> {
        let length = path.length();
        let (s, lateral) = self.route.at(t, length)?;
        let position = |s: f64, lateral: f64| {
            let (pos, tangent, _) = path.at(s);
            ([pos[0] + lateral * tangent[1], pos[1] - lateral * tangent[0]], tangent)
        };
        let (centre, tangent) = position(s, lateral);
        // Facing where it goes: the motion over the next 0.2 s, else (parked) along the path.
        let axis = self
            .route
            .at(t + 0.2, length)
            .map(|(s2, l2)| position(s2, l2).0)
            .map(|ahead| [ahead[0] - centre[0], ahead[1] - centre[1]])
            .filter(|d| d[0].hypot(d[1]) > 1e-3)
            .map_or(tangent, |d| {
                let n = d[0].hypot(d[1]);
                [d[0] / n, d[1] / n]
            });
        let ground_y = ground(centre[0], centre[1]);
        Some(Block {
            x: centre[0] as f32,
            z: centre[1] as f32,
            axis: (axis[0] as f32, axis[1] as f32),
            half_u: self.half_u,
            half_w: self.half_w,
            y_top: ground_y - self.height,
            y_bottom: ground_y + 0.05,
            ground_y,
            material: self.material,
            tone: self.tone,
            offset: 0.0,
            variant: self.variant,
        })
    }
}

/// A parked car of the static layout that may pull out: its block, where it stands, and the gap
/// to the next parked car ahead of it, m.
#[derive(Clone, Copy, Debug)]
pub(crate) struct ParkedCar {
    pub(crate) block: usize,
    pub(crate) s: f64,
    pub(crate) lateral: f64,
    pub(crate) gap_ahead_m: f64,
}

/// What traffic generation needs of the static world.
pub(crate) struct TrafficSite<'a> {
    pub(crate) path: &'a PathSamples,
    /// Camera poses `world_from_camera`, one per frame.
    pub(crate) poses: &'a [Se3],
    pub(crate) rate_hz: f64,
    pub(crate) seed: u64,
    pub(crate) density: f64,
    /// Whether a footprint (centre `(x, z)`, half extents, axis) overlaps a static box.
    pub(crate) blocked: &'a dyn Fn(&Block) -> bool,
    /// Parked cars on the right of the path, in path order.
    pub(crate) parked: &'a [ParkedCar],
}

/// The actors of a world and the parked cars (block indices) that became actors by pulling out.
pub(crate) fn generate(site: &TrafficSite<'_>) -> (Vec<Actor>, Vec<usize>) {
    let duration = site.poses.len() as f64 / site.rate_hz;
    let length = site.path.length();
    let mut rng = Rng::new(hash(&[site.seed, 0x7AFF1C]));
    let density = site.density.max(1e-3);
    let mut actors = Vec::new();
    let variant = |rng: &mut Rng| (rng.next_u64() >> 32) as u32;
    let car = |rng: &mut Rng, route: Route, variant: u32| Actor {
        route,
        material: Material::Car,
        half_u: rng.range(1.9, 2.45) as f32,
        half_w: rng.range(0.82, 0.95) as f32,
        height: rng.range(1.4, 1.9) as f32,
        tone: rng.range(0.3, 1.6) as f32,
        variant,
    };
    // A track of actors all moving at `speed`: spaced so that the track is equally full over
    // the whole path at every moment.
    let track = |rng: &mut Rng, speed: f64, spacing: f64| -> Vec<f64> {
        let (lo, hi) =
            if speed >= 0.0 { (-speed * duration, length) } else { (0.0, length - speed * duration) };
        let mut s0 = Vec::new();
        let mut s = lo - rng.range(0.0, spacing);
        while s < hi {
            s0.push(s);
            s += spacing * rng.range(0.4, 1.6);
        }
        s0
    };
    let right_speed = rng.range(9.0, 12.0);
    let left_speed = -rng.range(10.0, 13.0);
    let right_lane = track(&mut rng, right_speed, 70.0 / density);
    for &s0 in &right_lane {
        let v = variant(&mut rng);
        actors.push(car(&mut rng, Route::Along { s0, speed: right_speed, lateral: LANE_M }, v));
    }
    for s0 in track(&mut rng, left_speed, 45.0 / density) {
        let v = variant(&mut rng);
        actors.push(car(&mut rng, Route::Along { s0, speed: left_speed, lateral: -LANE_M }, v));
    }
    for (side, speed) in [(1.0, WALK_SPEED), (-1.0, -WALK_SPEED)] {
        for s0 in track(&mut rng, speed, 30.0 / density) {
            let route = Route::Along { s0, speed, lateral: side * WALK_M };
            actors.push(pedestrian(&mut rng, route));
        }
    }
    for (side, speed) in [(1.0, -BIKE_SPEED), (-1.0, BIKE_SPEED)] {
        for s0 in track(&mut rng, speed, 150.0 / density) {
            let v = variant(&mut rng);
            actors.push(Actor {
                route: Route::Along { s0, speed, lateral: side * BIKE_M },
                material: Material::Cyclist,
                half_u: 0.85,
                half_w: 0.28,
                height: rng.range(1.65, 1.85) as f32,
                tone: rng.range(0.5, 1.4) as f32,
                variant: v,
            });
        }
    }
    // Crossings, where the corridor is free of static boxes and the camera far.
    let mut s = rng.range(20.0, 120.0 / density);
    while s < length {
        for _attempt in 0..6 {
            let from = if rng.chance(0.5) { WALK_M } else { -WALK_M };
            let t0 = rng.range(0.0, duration.max(1e-3));
            let route = Route::Across { s, t0, from, to: -from, speed: rng.range(1.1, 1.6) };
            let walker = pedestrian(&mut rng, route);
            if crossing_is_clear(site, &walker, &actors, t0) {
                actors.push(walker);
                break;
            }
        }
        s += (120.0 / density) * rng.range(0.5, 1.5);
    }
    // Parked cars pulling out into a gap of the lane beside the camera.
    let mut pulled = Vec::new();
    for parked in site.parked {
        if !rng.chance((0.125 * density).min(1.0)) || parked.gap_ahead_m < 4.0 {
            continue;
        }
        let t0 = rng.range(0.0, duration.max(1e-3));
        let route = Route::PullOut { s: parked.s, lateral: parked.lateral, t0, speed: right_speed };
        let lane_is_free = (0..=16).all(|k| {
            let t = t0 + f64::from(k) * 0.5;
            let Some((s, _)) = route.at(t, f64::INFINITY) else { return true };
            right_lane.iter().all(|&s0| (s0 + right_speed * t - s).abs() > 9.0)
        });
        if lane_is_free {
            let v = variant(&mut rng);
            actors.push(car(&mut rng, route, v));
            pulled.push(parked.block);
        }
    }
    (actors, pulled)
}

fn pedestrian(rng: &mut Rng, route: Route) -> Actor {
    Actor {
        route,
        material: Material::Pedestrian,
        half_u: 0.2,
        half_w: rng.range(0.2, 0.26) as f32,
        height: rng.range(1.55, 1.95) as f32,
        tone: rng.range(0.4, 1.5) as f32,
        variant: (rng.next_u64() >> 32) as u32,
    }
}

/// Whether a crossing pedestrian walks through no static box, no car of the lanes, and keeps
/// clear of the camera.
fn crossing_is_clear(site: &TrafficSite<'_>, walker: &Actor, others: &[Actor], t0: f64) -> bool {
    let Route::Across { from, to, speed, .. } = walker.route else { return false };
    let crossing_s = (to - from).abs() / speed;
    let ground = |_: f64, _: f64| 0.0;
    let mut t = t0;
    while t <= t0 + crossing_s {
        let Some(me) = walker.block(site.path, ground, t) else { break };
        if (site.blocked)(&me) {
            return false;
        }
        let clash = others.iter().filter(|o| o.material == Material::Car).any(|o| {
            o.block(site.path, ground, t).is_some_and(|b| {
                (b.x - me.x).hypot(b.z - me.z) < b.bounding_radius() + me.bounding_radius() + 0.5
            })
        });
        if clash {
            return false;
        }
        t += 0.25;
    }
    // The camera, at every frame of the crossing (the path may come back here later).
    let first = (t0 * site.rate_hz).floor().max(0.0) as usize;
    let last = (((t0 + crossing_s) * site.rate_hz).ceil() as usize).min(site.poses.len());
    (first..last).all(|i| {
        let t = i as f64 / site.rate_hz;
        let Some(me) = walker.block(site.path, ground, t) else { return true };
        let c = site.poses[i].translation.vector;
        (c.x - f64::from(me.x)).hypot(c.z - f64::from(me.z)) > CROSSING_CLEARANCE_M
    })
}
