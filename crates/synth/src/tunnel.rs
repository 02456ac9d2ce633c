//! Short tunnels over the road: a concrete deck on two walls behind the sidewalks, ceiling lamps,
//! and the daylight that reaches inside only near the portals.

use crate::world::{Block, Material, PathSamples};

/// Length of a tunnel, m.
pub(crate) const LENGTH_M: f64 = 60.0;
/// Inner half width (to the walls' inner faces), m: the road, the sidewalks and their tracks.
const INNER_HALF_WIDTH_M: f32 = 8.55;
/// Wall thickness, m.
const WALL_M: f32 = 0.8;
/// Clear height under the deck, m.
const CLEAR_HEIGHT_M: f32 = 5.5;
/// Deck thickness, m.
const DECK_M: f32 = 0.9;
/// Daylight under the deck falls off with the distance to the nearer portal over this length, m.
const DAYLIGHT_FALLOFF_M: f32 = 5.0;
/// Light deep inside (the lamps'), fraction of the open sky's.
const DEEP_INSIDE: f32 = 0.05;

/// One tunnel: a straight stretch of road under a deck.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Tunnel {
    centre: (f32, f32),
    axis: (f32, f32),
    half_length: f32,
    /// World `y` of the road at the centre.
    ground_y: f32,
}

impl Tunnel {
    /// The tunnel over the path from arc length `s` on, if the road is straight there (the path
    /// stays within 0.4 m of the chord).
    pub(crate) fn along(path: &PathSamples, s: f64) -> Option<Self> {
        let (a, _, ground_a) = path.at(s);
        let (b, _, ground_b) = path.at(s + LENGTH_M);
        let (dx, dz) = (b[0] - a[0], b[1] - a[1]);
        let chord = dx.hypot(dz);
        if chord < 0.95 * LENGTH_M {
            return None;
        }
        let straight = (1..20).all(|k| {
            let (p, _, _) = path.at(s + LENGTH_M * f64::from(k) / 20.0);
            ((p[0] - a[0]) * dz - (p[1] - a[1]) * dx).abs() / chord < 0.4
        });
        straight.then(|| Self {
            centre: (0.5 * (a[0] + b[0]) as f32, 0.5 * (a[1] + b[1]) as f32),
            axis: ((dx / chord) as f32, (dz / chord) as f32),
            half_length: 0.5 * chord as f32,
            ground_y: 0.5 * (ground_a + ground_b) as f32,
        })
    }

    /// Tunnel coordinates of a ground point: along the axis from the centre, and across it.
    fn local(&self, x: f32, z: f32) -> (f32, f32) {
        let (rx, rz) = (x - self.centre.0, z - self.centre.1);
        (rx * self.axis.0 + rz * self.axis.1, rx * self.axis.1 - rz * self.axis.0)
    }

    /// Whether a footprint overlaps the tunnel's site (walls included, with 0.3 m to spare):
    /// a point of the footprint's outline or centre on the site, or a corner of the site in the
    /// footprint.
    pub(crate) fn overlaps(&self, block: &Block) -> bool {
        let (half_along, half_across) = (self.half_length + 0.3, INNER_HALF_WIDTH_M + WALL_M + 0.3);
        let on_site = |(x, z): (f64, f64)| {
            let (along, across) = self.local(x as f32, z as f32);
            along.abs() < half_along && across.abs() < half_across
        };
        let c = block.corners();
        let outline = (0..4).any(|k| {
            let (a, b) = (c[k], c[(k + 1) % 4]);
            (0..8).any(|f| {
                let f = f64::from(f) / 8.0;
                on_site((a.0 + f * (b.0 - a.0), a.1 + f * (b.1 - a.1)))
            })
        });
        let site_corner_inside =
            [(-1.0f32, -1.0f32), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)].iter().any(|&(u, w)| {
                let (x, z) = self.world(u * half_along, w * half_across);
                let (rx, rz) = (x as f32 - block.x, z as f32 - block.z);
                let along = rx * block.axis.0 + rz * block.axis.1;
                let across = rx * block.axis.1 - rz * block.axis.0;
                along.abs() < block.half_u && across.abs() < block.half_w
            });
        outline || on_site((f64::from(block.x), f64::from(block.z))) || site_corner_inside
    }

    /// The footprints of its walls, for checking that no other street runs through them.
    pub(crate) fn wall_probes(&self) -> Vec<(f64, f64)> {
        let mut probes = Vec::new();
        for side in [-1.0f32, 1.0] {
            let across = side * (INNER_HALF_WIDTH_M + 0.5 * WALL_M);
            for k in 0..=24 {
                let along = -self.half_length + 2.0 * self.half_length * k as f32 / 24.0;
                probes.push(self.world(along, across));
            }
        }
        probes
    }

    fn world(&self, along: f32, across: f32) -> (f64, f64) {
        let x = self.centre.0 + along * self.axis.0 + across * self.axis.1;
        let z = self.centre.1 + along * self.axis.1 - across * self.axis.0;
        (f64::from(x), f64::from(z))
    }

    /// Its boxes: two walls, the deck, and a row of lamps along each side of the ceiling.
    pub(crate) fn blocks(&self, variant: u32) -> Vec<Block> {
        let box_at = |along: f32, across: f32, half_u: f32, half_w: f32, top: f32, bottom: f32, material| {
            let (x, z) = self.world(along, across);
            Block {
                x: x as f32,
                z: z as f32,
                axis: self.axis,
                half_u,
                half_w,
                y_top: self.ground_y - top,
                y_bottom: self.ground_y - bottom,
                ground_y: self.ground_y,
                material,
                tone: 1.0,
                offset: 0.0,
                variant,
            }
        };
        let hl = self.half_length;
        let mut blocks = Vec::new();
        for side in [-1.0f32, 1.0] {
            let across = side * (INNER_HALF_WIDTH_M + 0.5 * WALL_M);
            // Up into the deck, so that no ray slips between the two.
            blocks.push(box_at(
                0.0,
                across,
                hl,
                0.5 * WALL_M,
                CLEAR_HEIGHT_M + 0.5 * DECK_M,
                -1.0,
                Material::Concrete,
            ));
        }
        blocks.push(box_at(
            0.0,
            0.0,
            hl,
            INNER_HALF_WIDTH_M + WALL_M,
            CLEAR_HEIGHT_M + DECK_M,
            CLEAR_HEIGHT_M,
            Material::Concrete,
        ));
        let mut along = -hl + 4.0;
        while along < hl - 3.0 {
            for side in [-1.0f32, 1.0] {
                blocks.push(box_at(
                    along,
                    side * 4.5,
                    0.6,
                    0.12,
                    CLEAR_HEIGHT_M,
                    CLEAR_HEIGHT_M - 0.08,
                    Material::Lamp,
                ));
            }
            along += 8.0;
        }
        blocks
    }

    /// Fraction of the open sky's light that reaches world point `p` (1 outside the tunnel).
    pub(crate) fn daylight(&self, p: [f32; 3]) -> f32 {
        let (along, across) = self.local(p[0], p[2]);
        // Inside: within the walls and below the deck, up to their middles (the wall's top
        // reaches into the deck, and a ray at the corner may find either).
        let under = along.abs() < self.half_length
            && across.abs() < INNER_HALF_WIDTH_M + 0.5 * WALL_M
            && p[1] > self.ground_y - CLEAR_HEIGHT_M - 0.5 * DECK_M;
        if !under {
            return 1.0;
        }
        let depth = self.half_length - along.abs();
        DEEP_INSIDE + (1.0 - DEEP_INSIDE) * 0.5 * (-depth / DAYLIGHT_FALLOFF_M).exp()
    }
}
