//! New points from a stereo / RGB-D keyframe's keypoints that have none, placed at their stereo
//! depth and confirmed by a neighbour's keypoint.

use std::collections::BTreeMap;

use geometry::nalgebra::Point3;
use map::{KeyFrameGrid, KeyFrameId, MapEdit};

use crate::{LocalMapper, PAUSE_EVERY};

impl LocalMapper {
    /// New points from the keyframe's stereo keypoints that have none: each is placed at its stereo
    /// depth, searched in the neighbours, and created when a neighbour's free keypoint matches it.
    pub(crate) fn create_points(
        &self,
        edit: &mut impl MapEdit,
        keyframe: KeyFrameId,
        neighbours: &[KeyFrameId],
        grids: &mut BTreeMap<KeyFrameId, KeyFrameGrid>,
    ) -> usize {
        let map = edit.map();
        for &k in neighbours {
            self.grid(grids, map, k);
        }
        let grids: Vec<(KeyFrameId, &KeyFrameGrid)> =
            neighbours.iter().filter_map(|&k| grids.get(&k).map(|g| (k, g))).collect();
        let Some(kf) = map.keyframe(keyframe) else { return 0 };
        let world_from_camera = kf.camera_from_world.inverse();
        let candidates: Vec<(usize, Point3<f64>, [u8; 32])> = kf
            .features
            .iter()
            .enumerate()
            .filter(|(i, _)| kf.point(*i).is_none())
            .filter_map(|(i, f)| {
                let (_, depth) = f.stereo?;
                let p = self.camera.camera.unproject(f64::from(f.x), f64::from(f.y), f64::from(depth));
                Some((i, world_from_camera * p, kf.descriptors[i]))
            })
            .collect();
        let mut created = 0;
        for (n, (i, position, descriptor)) in candidates.into_iter().enumerate() {
            if n % PAUSE_EVERY == PAUSE_EVERY - 1 {
                edit.pause();
            }
            let map = edit.map();
            let matches: Vec<(KeyFrameId, usize)> = grids
                .iter()
                .filter_map(|&(k, grid)| {
                    let (j, existing) = self.find_in(map, grid, k, &position, &descriptor, None)?;
                    existing.is_none().then_some((k, j))
                })
                .collect();
            if matches.is_empty() {
                continue;
            }
            let Ok(point) = map.add_point(position, descriptor, keyframe) else { continue };
            let _ = map.add_observation(point, keyframe, i);
            for (k, j) in matches {
                let _ = map.add_observation(point, k, j);
            }
            created += 1;
        }
        created
    }
}
