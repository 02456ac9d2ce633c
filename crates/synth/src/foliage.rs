//! Leaves: a tiling texture of overlapping leaves in clumps with gaps between them, and the test
//! that makes crowns and hedges let the background through (alpha-tested faces).
//!
//! A crown is a cluster of boxes whose every face, back faces included, is covered by leaves
//! whose density falls off toward the face's rim, so that its outline is ragged and round, not a
//! box's; a hedge is dense but ragged along its top.

use crate::rng::{Rng, fbm, hash};
use crate::texture::Texture;
use crate::world::{Block, Material};

/// Size of one tile of the leaf texture, metres.
const TILE_M: f32 = 1.0;
/// Texels along each side of the tile.
const TEXELS: usize = 512;

/// The leaf texture: gray level of the leaves and their coverage (0 gap, 1 leaf).
pub(crate) struct Leaves {
    pub(crate) albedo: Texture,
    coverage: Texture,
}

impl Leaves {
    /// Leaves of 4–7 cm, in clumps a few decimetres across with gaps between them; each leaf
    /// its own tone, lit along one edge, with a darker midrib. `tint` (a photo texture) adds its
    /// detail to the leaves' tones where given; `contrast` multiplies the tones' deviations from
    /// their mean.
    pub(crate) fn new(seed: u64, tint: Option<&Texture>, contrast: f32) -> Self {
        let mut rng = Rng::new(hash(&[seed, 0x1EAF]));
        let mut albedo = vec![35.0f32; TEXELS * TEXELS];
        let mut coverage = vec![0.0f32; TEXELS * TEXELS];
        let per_m = TEXELS as f32 / TILE_M;
        let mut placed = 0;
        while placed < 1400 {
            let (cx, cy) = (rng.unit() as f32, rng.unit() as f32);
            // Clumps: leaves where the low-frequency noise is high, gaps where it is low.
            if fbm(seed ^ 0x1EA, cx, cy, 4, 3) < rng.range(0.35, 0.75) as f32 {
                continue;
            }
            placed += 1;
            let length = rng.range(0.04, 0.07) as f32;
            let width = length * rng.range(0.4, 0.6) as f32;
            let angle = rng.range(0.0, std::f64::consts::PI) as f32;
            let tone = rng.range(30.0, 175.0) as f32;
            let (sin, cos) = angle.sin_cos();
            let reach = (0.5 * length * per_m).ceil() as i32 + 1;
            let (px, py) = (cx * per_m, cy * per_m);
            for dy in -reach..=reach {
                for dx in -reach..=reach {
                    // Leaf coordinates of the texel centre, metres: a along the leaf, b across.
                    let (ox, oy) = (
                        (px.floor() + dx as f32 + 0.5 - px) / per_m,
                        (py.floor() + dy as f32 + 0.5 - py) / per_m,
                    );
                    let a = ox * cos + oy * sin;
                    let b = -ox * sin + oy * cos;
                    let r = (2.0 * a / length).powi(2) + (2.0 * b / width).powi(2);
                    if r > 1.0 {
                        continue;
                    }
                    let x = (px.floor() as i32 + dx).rem_euclid(TEXELS as i32) as usize;
                    let y = (py.floor() as i32 + dy).rem_euclid(TEXELS as i32) as usize;
                    let lit = 0.75 + 0.5 * (b / width + 0.5);
                    let midrib = if (b / width).abs() < 0.06 { 0.7 } else { 1.0 };
                    albedo[y * TEXELS + x] = tone * lit * midrib;
                    coverage[y * TEXELS + x] = 1.0;
                }
            }
        }
        if let Some(tint) = tint {
            for y in 0..TEXELS {
                for x in 0..TEXELS {
                    let (u, v) = ((x as f32 + 0.5) / per_m, (y as f32 + 0.5) / per_m);
                    let i = y * TEXELS + x;
                    albedo[i] = (0.5 * albedo[i] + 0.5 * tint.sample(u, v, 0.0)).clamp(0.0, 255.0);
                }
            }
        }
        let at = |data: &[f32], x: usize, y: usize| data[y * TEXELS + x];
        Self {
            albedo: Texture::with_contrast(TEXELS, TEXELS, (TILE_M, TILE_M), contrast, |x, y| {
                at(&albedo, x, y)
            }),
            coverage: Texture::new(TEXELS, TEXELS, (TILE_M, TILE_M), |x, y| at(&coverage, x, y)),
        }
    }

    /// Whether the leaves of `face` cover world point `p`, seen with a pixel footprint of
    /// `footprint_m`.
    #[inline]
    pub(crate) fn covers(&self, face: &LeafFace, p: [f32; 3], footprint_m: f32) -> bool {
        let ([h, v], [rim_h, rim_v]) = face.at(p);
        let density = match face.material {
            // Dense; ragged along the top (rim_v = 1 is the top edge).
            Material::Hedge => 3.0 * (1.0 - smoothstep(0.7, 1.0, rim_v)),
            // Thinning toward the rim in every direction: a round, ragged outline.
            _ => 1.6 * (1.0 - smoothstep(0.55, 1.05, (rim_h * rim_h + rim_v * rim_v).sqrt())),
        };
        density > 0.5 && self.coverage.sample(h, v, footprint_m) * density > 0.5
    }
}

fn smoothstep(lo: f32, hi: f32, x: f32) -> f32 {
    let t = ((x - lo) / (hi - lo)).clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

/// One face of a cutout block, ready to map world points to leaf-texture and rim coordinates.
#[derive(Clone, Copy)]
pub(crate) struct LeafFace {
    centre: [f32; 3],
    axis: (f32, f32),
    /// Which face coordinate is horizontal: along the box's `u` axis (else `w`).
    along_u: bool,
    top_or_bottom: bool,
    /// 1 / half extents of the face: horizontal, vertical (or `w` on the top and bottom).
    inv_half: (f32, f32),
    /// Texture shift of this face, metres, so that no two faces show the same leaves.
    shift: (f32, f32),
    pub(crate) material: Material,
}

impl LeafFace {
    pub(crate) fn new(block: &Block, which: u32) -> Self {
        let half_height = 0.5 * (block.y_bottom - block.y_top);
        let along_u = which >= 2;
        let top_or_bottom = which >= 4;
        let inv_half = match which {
            0 | 1 => (1.0 / block.half_w, 1.0 / half_height.max(1e-3)),
            2 | 3 => (1.0 / block.half_u, 1.0 / half_height.max(1e-3)),
            _ => (1.0 / block.half_u, 1.0 / block.half_w),
        };
        let key = hash(&[u64::from(block.variant), u64::from(which)]);
        let shift =
            ((key & 0xffff) as f32 / 65536.0 * TILE_M, ((key >> 16) & 0xffff) as f32 / 65536.0 * TILE_M);
        Self {
            centre: [block.x, 0.5 * (block.y_top + block.y_bottom), block.z],
            axis: block.axis,
            along_u,
            top_or_bottom,
            inv_half,
            shift,
            material: block.material,
        }
    }

    /// Leaf-texture coordinates (metres) and rim coordinates (`[-1, 1]`, 0 at the face's centre)
    /// of world point `p` on the face.
    #[inline]
    pub(crate) fn at(&self, p: [f32; 3]) -> ([f32; 2], [f32; 2]) {
        let (rx, rz) = (p[0] - self.centre[0], p[2] - self.centre[2]);
        let u = rx * self.axis.0 + rz * self.axis.1;
        let w = rx * self.axis.1 - rz * self.axis.0;
        // Up from the box's middle.
        let up = self.centre[1] - p[1];
        let (h, v) = match (self.top_or_bottom, self.along_u) {
            (true, _) => (u, w),
            (false, true) => (u, up),
            (false, false) => (w, up),
        };
        ([h + self.shift.0, v + self.shift.1], [h * self.inv_half.0, v * self.inv_half.1])
    }
}
