//! The CPU stage between the two GPU submissions: the corners the detection hands over per level
//! ([`LevelCandidates`]), the plan that selects among them ([`LevelPlan`]) and the keypoints it
//! keeps for the descriptors ([`LevelSelection`]).

use orb_features::descriptor::rotation;
use orb_features::orientation::fast_atan2_deg;
use orb_features::quadtree::{Candidate, Quadtree};
use orb_features::{CellGrid, LevelKeypoint};

/// The FAST corners one detection found in one level of one image, as the quadtree takes them.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct LevelCandidates {
    /// Corners in cell-grid coordinates, in ORB-SLAM2's cell order.
    pub candidates: Vec<Candidate>,
    /// Intensity-centroid moments `(m_10, m_01)` of each corner, from the unblurred level.
    pub moments: Vec<(i32, i32)>,
}

/// The keypoints the CPU kept in one level of one image, with their angles and the rotation of
/// the descriptor pattern.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct LevelSelection {
    /// Kept keypoints in level coordinates, with their angle.
    pub keypoints: Vec<LevelKeypoint>,
    /// `(cos, sin)` of each keypoint's angle (`orb_features::descriptor::rotation`).
    pub rotations: Vec<(f32, f32)>,
}

/// What the CPU needs to select one level's keypoints: its cell grid and how many it wants.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct LevelPlan {
    /// The level's cell grid; `None` when it has no full cell (no keypoints).
    pub grid: Option<CellGrid>,
    /// Keypoints wanted in the level (ORB-SLAM2's geometric series).
    pub wanted: usize,
}

impl LevelPlan {
    /// The CPU stage between the two GPU submissions: the quadtree keeps `wanted` of the
    /// candidates, each gets its intensity-centroid angle (`fastAtan2` of its moments) and the
    /// rotation of its pattern — the float steps whose rounding the GPU does not promise.
    pub fn select(&self, found: &LevelCandidates, tree: &mut Quadtree, out: &mut LevelSelection) {
        out.keypoints.clear();
        out.rotations.clear();
        let Some(grid) = self.grid else { return };
        grid.distribute(&found.candidates, self.wanted, tree, &mut out.keypoints);
        for (kp, &k) in out.keypoints.iter_mut().zip(tree.kept()) {
            let (m_10, m_01) = found.moments[k];
            kp.angle_deg = fast_atan2_deg(m_01 as f32, m_10 as f32);
            out.rotations.push(rotation(kp.angle_deg));
        }
    }
}
