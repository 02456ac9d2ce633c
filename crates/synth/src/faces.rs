//! The world's planar faces as the renderer sees them: box faces and terrain triangles in world
//! coordinates, and the ids that name them in the z-buffer (`8 · box + face`, terrain cells with
//! the top bit set).

use crate::world::{Block, World};

/// The z-buffer's id where no face is hit: the sky.
pub(crate) const SKY: u32 = u32::MAX;
/// Set in the ids of terrain triangles.
pub(crate) const TERRAIN_BIT: u32 = 1 << 31;
/// Face ids of a box: `8 · box + face`.
pub(crate) const FACES_PER_BOX: u32 = 8;

pub(crate) type V3 = [f32; 3];

pub(crate) fn dot(a: V3, b: V3) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
pub(crate) fn sub(a: V3, b: V3) -> V3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
pub(crate) fn cross(a: V3, b: V3) -> V3 {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}

/// A planar face in world coordinates: its corners (convex, ≤ 4) and outward normal.
pub(crate) struct Face {
    pub(crate) corners: [V3; 4],
    pub(crate) count: usize,
    pub(crate) normal: V3,
}

/// Face `face` of a box (0, 1: the ends, normal ±u; 2, 3: the sides, ±w; 4: top; 5: bottom):
/// its corners and outward normal.
pub(crate) fn box_face(b: &Block, face: u32) -> ([V3; 4], V3) {
    let e_u = [b.axis.0, 0.0, b.axis.1];
    let e_w = [b.axis.1, 0.0, -b.axis.0];
    let at = |su: f32, sw: f32, y: f32| {
        [
            b.x + su * b.half_u * e_u[0] + sw * b.half_w * e_w[0],
            y,
            b.z + su * b.half_u * e_u[2] + sw * b.half_w * e_w[2],
        ]
    };
    let (t, d) = (b.y_top, b.y_bottom);
    match face {
        0 => ([at(1.0, -1.0, t), at(1.0, 1.0, t), at(1.0, 1.0, d), at(1.0, -1.0, d)], e_u),
        1 => (
            [at(-1.0, 1.0, t), at(-1.0, -1.0, t), at(-1.0, -1.0, d), at(-1.0, 1.0, d)],
            [-e_u[0], 0.0, -e_u[2]],
        ),
        2 => ([at(1.0, 1.0, t), at(-1.0, 1.0, t), at(-1.0, 1.0, d), at(1.0, 1.0, d)], e_w),
        3 => (
            [at(-1.0, -1.0, t), at(1.0, -1.0, t), at(1.0, -1.0, d), at(-1.0, -1.0, d)],
            [-e_w[0], 0.0, -e_w[2]],
        ),
        4 => ([at(-1.0, -1.0, t), at(1.0, -1.0, t), at(1.0, 1.0, t), at(-1.0, 1.0, t)], [0.0, -1.0, 0.0]),
        _ => ([at(-1.0, 1.0, d), at(1.0, 1.0, d), at(1.0, -1.0, d), at(-1.0, -1.0, d)], [0.0, 1.0, 0.0]),
    }
}

pub(crate) fn terrain_triangle(world: &World, id: u32) -> Face {
    let cell = (id & !TERRAIN_BIT) / 2;
    let upper = (id & 1) == 1;
    let (nx, _) = world.terrain.dims();
    let (i, j) = ((cell as usize) % (nx - 1), (cell as usize) / (nx - 1));
    let vertex = |i: usize, j: usize| {
        let (x, z) = world.terrain.position(i, j);
        [x as f32, world.terrain.at(i, j), z as f32]
    };
    let (a, b, c, d) = (vertex(i, j), vertex(i + 1, j), vertex(i + 1, j + 1), vertex(i, j + 1));
    let corners = if upper { [a, c, d, d] } else { [a, b, c, c] };
    let mut normal = cross(sub(corners[1], corners[0]), sub(corners[2], corners[0]));
    let len = dot(normal, normal).sqrt().max(1e-12);
    normal = normal.map(|v| v / len);
    // The terrain faces up (negative y).
    if normal[1] > 0.0 {
        normal = normal.map(|v| -v);
    }
    Face { corners, count: 3, normal }
}
