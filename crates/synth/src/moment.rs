//! The world at one instant: where the moving objects are, and the sun's shadow maps, made once
//! a frame and shared by both cameras.

use geometry::Se3;

use crate::faces::{FACES_PER_BOX, Face, SKY, TERRAIN_BIT, V3, box_face, dot, sub, terrain_triangle};
use crate::shadow::{self, Detail, ShadowMap};
use crate::world::{Block, World};

/// Time step for the motion of moving objects, seconds.
const MOTION_STEP_S: f64 = 1e-3;

/// The world at one instant: where the moving objects are, and the sun's shadows, shared by
/// every view rendered at that time.
pub(crate) struct Moment<'w> {
    pub(crate) world: &'w World,
    /// Boxes of the moving objects now, and (for their motion) a moment later.
    actors: Vec<Block>,
    actors_later: Vec<Block>,
    shadows: Option<ShadowMap>,
}

impl<'w> Moment<'w> {
    /// The world at `time_s`, with shadows of `detail` around a point ahead of
    /// `world_from_camera`, and the moving objects' motion when `with_motion`.
    pub(crate) fn new(
        world: &'w World,
        time_s: f64,
        world_from_camera: &Se3,
        with_motion: bool,
        detail: Detail,
    ) -> Self {
        let ground = |x: f64, z: f64| world.terrain.sample(x, z, 0.0);
        let mut actors = Vec::new();
        let mut actors_later = Vec::new();
        for actor in &world.actors {
            if let Some(now) = actor.block(&world.path, ground, time_s) {
                if with_motion {
                    actors_later
                        .push(actor.block(&world.path, ground, time_s + MOTION_STEP_S).unwrap_or(now));
                }
                actors.push(now);
            }
        }
        let mut moment = Self { world, actors, actors_later, shadows: None };
        if let Some(sun) = world.sun {
            let forward = world_from_camera.rotation * geometry::nalgebra::Vector3::z();
            let horizontal = forward.x.hypot(forward.z).max(1e-9);
            let forward = ((forward.x / horizontal) as f32, (forward.z / horizontal) as f32);
            let c = world_from_camera.translation.vector;
            let eye = [c.x as f32, c.y as f32, c.z as f32];
            let casters: Vec<&Block> = moment.all_blocks().filter(|b| shadow::casts(b.material)).collect();
            moment.shadows =
                Some(ShadowMap::new(sun, eye, forward, detail, &casters, world.palette.leaves.as_ref()));
        }
        moment
    }

    /// The same moment with its moving objects taken away (for comparing against the street
    /// alone).
    #[cfg(test)]
    pub(crate) fn without_traffic(mut self) -> Self {
        self.actors.clear();
        self.actors_later.clear();
        self
    }

    pub(crate) fn all_blocks(&self) -> impl Iterator<Item = &Block> {
        self.world.blocks.iter().chain(&self.actors)
    }

    /// The box of index `index`: the static ones first, then the moving ones.
    fn block(&self, index: usize) -> &Block {
        let statics = self.world.blocks.len();
        if index < statics { &self.world.blocks[index] } else { &self.actors[index - statics] }
    }

    /// The box and face of a face id, or `None` for terrain.
    pub(crate) fn block_of(&self, id: u32) -> Option<(&Block, u32)> {
        (id & TERRAIN_BIT == 0).then(|| (self.block((id / FACES_PER_BOX) as usize), id % FACES_PER_BOX))
    }

    pub(crate) fn is_moving(&self, id: u32) -> bool {
        id != SKY && id & TERRAIN_BIT == 0 && (id / FACES_PER_BOX) as usize >= self.world.blocks.len()
    }

    /// The slope to the sun's rays of a surface of normal `normal`, for the shadow test.
    pub(crate) fn shadow_slope(&self, normal: V3) -> f32 {
        self.shadows.as_ref().map_or(0.0, |s| s.slope(normal))
    }

    /// How much sunlight reaches `p` on a surface of slope `slope` to the rays (1 without
    /// shadows).
    #[inline]
    pub(crate) fn sunlight(&self, p: V3, slope: f32) -> f32 {
        self.shadows.as_ref().map_or(1.0, |s| s.light(p, slope))
    }

    fn face(&self, id: u32) -> Face {
        match self.block_of(id) {
            None => terrain_triangle(self.world, id),
            Some((block, face)) => {
                let (corners, normal) = box_face(block, face);
                Face { corners, count: 4, normal }
            }
        }
    }

    /// The face of `id` with its normal toward `eye` (the back faces of leaves are seen through
    /// the front ones).
    pub(crate) fn face_seen_from(&self, id: u32, eye: V3) -> Face {
        let mut face = self.face(id);
        let cutout = self.block_of(id).is_some_and(|(b, _)| b.material.is_cutout());
        if cutout && dot(face.normal, sub(eye, face.corners[0])) < 0.0 {
            face.normal = face.normal.map(|v| -v);
        }
        face
    }

    /// Whether any object moves at this moment.
    pub(crate) fn has_traffic(&self) -> bool {
        !self.actors.is_empty()
    }

    /// World velocity of world point `p` on box `id`, metres per second (0 for what stands).
    pub(crate) fn velocity(&self, id: u32, p: V3) -> V3 {
        if !self.is_moving(id) {
            return [0.0; 3];
        }
        let k = (id / FACES_PER_BOX) as usize - self.world.blocks.len();
        let (now, later) = (&self.actors[k], &self.actors_later[k]);
        let (rx, rz) = (p[0] - now.x, p[2] - now.z);
        let u = rx * now.axis.0 + rz * now.axis.1;
        let w = rx * now.axis.1 - rz * now.axis.0;
        let moved = [
            later.x + u * later.axis.0 + w * later.axis.1,
            p[1] + later.ground_y - now.ground_y,
            later.z + u * later.axis.1 - w * later.axis.0,
        ];
        sub(moved, p).map(|d| d / MOTION_STEP_S as f32)
    }
}
