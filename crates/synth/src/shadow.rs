//! Cast shadows of the sun: depth maps of everything that stands, seen along the sun's rays (an
//! orthographic view), made once per moment and shared by both cameras; a point is lit where
//! nothing lies between it and the sun. Crowns cast the dappled shadows of their leaves.
//!
//! Two maps (cascades) cover the world ahead of the camera: a fine one near it and a coarse one
//! farther out; beyond them everything is lit.

use crate::foliage::{LeafFace, Leaves};
use crate::world::{Block, Material};

type V3 = [f32; 3];

fn dot(a: V3, b: V3) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// One map of a cascade.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Level {
    /// Texels along each side.
    size: usize,
    /// Side of one texel, metres.
    texel_m: f32,
    /// The map's centre is this far ahead of the camera, metres.
    ahead_m: f32,
}

/// How fine the shadows are: the maps of the cascade, finest first.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Detail(&'static [Level]);

impl Detail {
    /// For the images: texels of 8 cm over 61 m from just behind the camera (about the
    /// penumbra of a sunlit edge a few metres from its shadow), then of 40 cm over 205 m.
    pub(crate) const IMAGE: Self = Self(&[
        Level { size: 768, texel_m: 0.08, ahead_m: 27.0 },
        Level { size: 512, texel_m: 0.4, ahead_m: 90.0 },
    ]);
    /// For metering the exposure: one coarse map.
    pub(crate) const METERING: Self = Self(&[Level { size: 160, texel_m: 1.6, ahead_m: 90.0 }]);
}

/// The light frame: `e1`, `e2` span the maps, `e3` points along the rays (away from the sun).
#[derive(Clone, Copy)]
struct Frame {
    e1: V3,
    e2: V3,
    e3: V3,
}

/// The depth of the first surface along the sun's rays, over a square of the world.
struct Map {
    level: Level,
    /// Map coordinates of texel (0, 0)'s corner.
    origin: (f32, f32),
    depth: Vec<f32>,
}

/// The sun's shadows around a camera.
pub(crate) struct ShadowMap {
    frame: Frame,
    maps: Vec<Map>,
}

impl ShadowMap {
    /// The maps of `blocks` for the sun at `sun` (unit vector toward it) around a camera at
    /// `eye` looking along the horizontal unit direction `forward` (`(x, z)`); cutout faces cast
    /// the shadows of their `leaves`.
    pub(crate) fn new(
        sun: V3,
        eye: V3,
        forward: (f32, f32),
        detail: Detail,
        blocks: &[&Block],
        leaves: Option<&Leaves>,
    ) -> Self {
        let e3 = [-sun[0], -sun[1], -sun[2]];
        let horizontal = (e3[0] * e3[0] + e3[2] * e3[2]).sqrt().max(1e-6);
        let e1 = [e3[2] / horizontal, 0.0, -e3[0] / horizontal];
        let e2 =
            [e3[1] * e1[2] - e3[2] * e1[1], e3[2] * e1[0] - e3[0] * e1[2], e3[0] * e1[1] - e3[1] * e1[0]];
        let frame = Frame { e1, e2, e3 };
        let maps = detail
            .0
            .iter()
            .map(|&level| {
                let focus = [eye[0] + level.ahead_m * forward.0, eye[1], eye[2] + level.ahead_m * forward.1];
                Map::new(frame, level, focus, sun, blocks, leaves)
            })
            .collect();
        Self { frame, maps }
    }

    /// The slope of a surface of normal `normal` to the rays: its own depth varies across a
    /// texel by this many texel widths, which the shadow test must tolerate.
    pub(crate) fn slope(&self, normal: V3) -> f32 {
        let f = &self.frame;
        let n3 = dot(normal, f.e3).abs().max(0.25);
        (dot(normal, f.e1).powi(2) + dot(normal, f.e2).powi(2)).sqrt() / n3
    }

    /// How much of the sun reaches world point `p` on a surface of slope `slope`
    /// ([`ShadowMap::slope`]), in `[0, 1]`: the finest map that holds it, its four texels around
    /// `p` compared and blended (a soft edge one texel wide).
    #[inline]
    pub(crate) fn light(&self, p: V3, slope: f32) -> f32 {
        let f = &self.frame;
        let (u, v) = (dot(p, f.e1), dot(p, f.e2));
        let d = dot(p, f.e3);
        for map in &self.maps {
            if let Some(light) = map.light(u, v, d, slope) {
                return light;
            }
        }
        1.0
    }
}

impl Map {
    fn new(
        frame: Frame,
        level: Level,
        focus: V3,
        sun: V3,
        blocks: &[&Block],
        leaves: Option<&Leaves>,
    ) -> Self {
        let half = 0.5 * level.size as f32 * level.texel_m;
        let origin = (dot(focus, frame.e1) - half, dot(focus, frame.e2) - half);
        let mut map = Self { level, origin, depth: vec![f32::INFINITY; level.size * level.size] };
        for block in blocks {
            let centre = [block.x, 0.5 * (block.y_top + block.y_bottom), block.z];
            let radius = block.half_u.hypot(block.half_w).hypot(0.5 * (block.y_bottom - block.y_top));
            let (u, v) = (dot(centre, frame.e1) - map.origin.0, dot(centre, frame.e2) - map.origin.1);
            if u + radius < 0.0 || v + radius < 0.0 || u - radius > 2.0 * half || v - radius > 2.0 * half {
                continue;
            }
            let leaves = leaves.filter(|_| block.material.is_cutout());
            for face in 0..6 {
                let (corners, normal) = crate::faces::box_face(block, face);
                // The faces toward the sun: a closed box's first surface, and enough leaves for
                // a crown's dappled shadow.
                if dot(normal, sun) <= 0.0 {
                    continue;
                }
                match leaves {
                    Some(leaves) => {
                        let leaf_face = LeafFace::new(block, face);
                        map.draw(
                            frame,
                            &corners,
                            normal,
                            Some(|p| leaves.covers(&leaf_face, p, level.texel_m)),
                        );
                    }
                    None => map.draw(frame, &corners, normal, None::<fn(V3) -> bool>),
                }
            }
        }
        map
    }

    /// Rasterizes a planar convex face into the map, keeping the nearest depth per texel centre
    /// (where `covers` says there is a leaf, for a cutout face).
    fn draw(&mut self, frame: Frame, corners: &[V3; 4], normal: V3, covers: Option<impl Fn(V3) -> bool>) {
        let Frame { e1, e2, e3 } = frame;
        let n3 = dot(normal, e3);
        if n3.abs() < 1e-3 {
            return; // edge-on to the rays: its outline is drawn by its neighbours
        }
        let Level { size, texel_m, .. } = self.level;
        let screen =
            corners.map(|c| ((dot(c, e1) - self.origin.0) / texel_m, (dot(c, e2) - self.origin.1) / texel_m));
        // Depth on the face's plane n·p = k as a function of map position.
        let k = dot(normal, corners[0]);
        let (n1, n2) = (dot(normal, e1), dot(normal, e2));
        let depth_at = |x: f32, y: f32| {
            let (u, v) = (self.origin.0 + x * texel_m, self.origin.1 + y * texel_m);
            (k - u * n1 - v * n2) / n3
        };
        let (y_min, y_max) = screen.iter().fold((f32::MAX, f32::MIN), |(a, b), s| (a.min(s.1), b.max(s.1)));
        let row0 = (y_min - 0.5).ceil().max(0.0) as usize;
        let row1 = ((y_max - 0.5).floor() as i64).min(size as i64 - 1);
        if row1 < row0 as i64 {
            return;
        }
        // Depth is affine along a row.
        let step = -texel_m * n1 / n3;
        for row in row0..=row1 as usize {
            let y = row as f32 + 0.5;
            let (mut left, mut right) = (f32::MAX, f32::MIN);
            for e in 0..4 {
                let (p, q) = (screen[e], screen[(e + 1) % 4]);
                let (lo, hi) = if p.1 < q.1 { (p, q) } else { (q, p) };
                if y < lo.1 || y > hi.1 || hi.1 - lo.1 < 1e-9 {
                    continue;
                }
                let x = lo.0 + (y - lo.1) * (hi.0 - lo.0) / (hi.1 - lo.1);
                left = left.min(x);
                right = right.max(x);
            }
            if left > right {
                continue;
            }
            let x0 = (left - 0.5).ceil().max(0.0) as usize;
            let x1 = ((right - 0.5).floor() as i64).min(size as i64 - 1);
            if x1 < x0 as i64 {
                continue;
            }
            let mut d = depth_at(x0 as f32 + 0.5, y);
            let depths = &mut self.depth[row * size..(row + 1) * size];
            for (x, slot) in depths.iter_mut().enumerate().take(x1 as usize + 1).skip(x0) {
                if d < *slot {
                    let covered = covers.as_ref().is_none_or(|covers| {
                        let (u, v) =
                            (self.origin.0 + (x as f32 + 0.5) * texel_m, self.origin.1 + y * texel_m);
                        covers([
                            u * e1[0] + v * e2[0] + d * e3[0],
                            u * e1[1] + v * e2[1] + d * e3[1],
                            u * e1[2] + v * e2[2] + d * e3[2],
                        ])
                    });
                    if covered {
                        *slot = d;
                    }
                }
                d += step;
            }
        }
    }

    /// The light at map coordinates `(u, v)` and depth `d`, or `None` outside the map.
    #[inline]
    fn light(&self, u: f32, v: f32, d: f32, slope: f32) -> Option<f32> {
        let Level { size, texel_m, .. } = self.level;
        let x = (u - self.origin.0) / texel_m - 0.5;
        let y = (v - self.origin.1) / texel_m - 0.5;
        if !(x >= 0.0 && y >= 0.0 && x < (size - 1) as f32 && y < (size - 1) as f32) {
            return None;
        }
        let bias = 0.04 + texel_m * slope;
        let (xi, yi) = (x as usize, y as usize);
        let (tx, ty) = (x - xi as f32, y - yi as f32);
        let lit = |i: usize| if d <= self.depth[i] + bias { 1.0 } else { 0.0 };
        let i = yi * size + xi;
        let top = lit(i) + (lit(i + 1) - lit(i)) * tx;
        let bottom = lit(i + size) + (lit(i + size + 1) - lit(i + size)) * tx;
        Some(top + (bottom - top) * ty)
    }
}

/// Whether a material casts a shadow (lamps are inside the tunnel's own shadow anyway).
pub(crate) fn casts(material: Material) -> bool {
    material != Material::Lamp
}
