//! The seam a merge leaves open, and where the route crosses it.
//!
//! A merge (a loop between two maps of the atlas, [`crate::correct`]) ties the two maps where the
//! loop matched them, and only there: where tracking was lost and the newer map started, the two
//! maps meet with no constraint between them, off by the newer map's dead-reckoned start and by
//! the drift of both up to the merge. When the route later crosses from one former map onto the
//! other there (the second pass through a blackout, say), no loop is detected: tracking matches
//! both maps' points in the same frames, so the keyframe is covisible with both sides from its
//! first moment. Local bundle adjustment alone then bends the seam locally and keeps the offset
//! everywhere else.
//!
//! [`find_crossing`] tells whether a keyframe observes at least [`SEAM_POINTS`] points of each
//! former map away from the merge place; [`SeamWatch`] follows the keyframes that do, from the
//! first (which sees more of the side the route comes from) to the first that sees more of the
//! other side: the route has then passed over the seam, and the keyframes mapped on the way are
//! the constraint across it that the merged map lacked. When tracking finds only its own side,
//! the loop that finds the other is the crossing instead ([`loop_crossing`]), corrected from its
//! matched side, the one that drifted. Either way a global bundle adjustment of at most
//! [`SEAM_BA_ITERATIONS`] then bends both former maps to it (`slam`'s keyframe worker starts it
//! once that keyframe is mapped).

use std::collections::BTreeMap;

use map::{KeyFrameId, Map, MapIndex};

use crate::detect::DetectedLoop;

/// Points of each former map a keyframe must observe to cross the seam.
pub const SEAM_POINTS: usize = 50;

/// Most iterations of the global BA after a seam is crossed. More than after a loop
/// ([`crate::global::GLOBAL_BA_ITERATIONS`]): a loop correction has moved the map most of the way
/// before its BA starts, while a crossing that tracking found leaves the BA alone to bend a whole
/// former map by the seam's offset (docs/RELIABILITY.md has the measured effect of the count).
pub const SEAM_BA_ITERATIONS: usize = 20;

/// A merge whose two maps are tied only where its loop matched them.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct OpenSeam {
    /// The map that was merged (moved into `into`'s world).
    pub merged: MapIndex,
    /// The map it was merged into.
    pub into: MapIndex,
    /// The merged map's keyframe whose loop merged them; the merged map's keyframes up to it were
    /// made before the merge.
    pub at: KeyFrameId,
}

/// A keyframe that sees both sides of an open seam away from where they were merged.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SeamCrossing {
    /// The seam crossed.
    pub seam: OpenSeam,
    /// The keyframe.
    pub keyframe: KeyFrameId,
    /// Its frame.
    pub frame_index: usize,
    /// The keyframe of map `into` that shares most points with it.
    pub into_keyframe: KeyFrameId,
    /// The keyframe of the merged map, made before the merge, that shares most points with it.
    pub merged_keyframe: KeyFrameId,
    /// The frames of those two keyframes: `(into, merged)`.
    pub side_frames: (usize, usize),
    /// Points it observes of each side: `(into, merged)`.
    pub points: (usize, usize),
}

/// An open seam, watched keyframe after keyframe until the route has passed over it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SeamWatch {
    /// The seam.
    pub seam: OpenSeam,
    /// Whether the first keyframe crossing it saw more of the merged map than of the other
    /// (`None` before one crossed it).
    entered_from_merged: Option<bool>,
}

impl SeamWatch {
    /// Watches `seam`, which no keyframe has crossed yet.
    pub fn new(seam: OpenSeam) -> Self {
        Self { seam, entered_from_merged: None }
    }

    /// Looks at keyframe `keyframe` (call once per keyframe, in order): its crossing when it is
    /// the first keyframe crossing the seam that sees more of the other side than the first one
    /// did.
    pub fn passed(&mut self, map: &Map, keyframe: KeyFrameId) -> Option<SeamCrossing> {
        let crossing = find_crossing(map, &self.seam, keyframe)?;
        let merged_side = crossing.points.1 > crossing.points.0;
        match self.entered_from_merged {
            None => {
                self.entered_from_merged = Some(merged_side);
                None
            }
            Some(entered) => (entered != merged_side).then_some(crossing),
        }
    }
}

/// The side of `seam` keyframe `k` was made on: 0 in map `into`, 1 in the merged map before the
/// merge, `None` after the merge (or in another map).
fn side(map: &Map, seam: &OpenSeam, k: KeyFrameId) -> Option<usize> {
    match map.started_in(k)? {
        m if m == seam.into => Some(0),
        m if m == seam.merged && k <= seam.at => Some(1),
        _ => None,
    }
}

/// Points of each side of `seam` that `keyframe` observes, and per side the other keyframes of
/// that side sharing them, with how many.
fn sides_seen(
    map: &Map,
    seam: &OpenSeam,
    keyframe: KeyFrameId,
) -> ([usize; 2], [BTreeMap<KeyFrameId, usize>; 2]) {
    let mut points = [0usize; 2];
    let mut sharing: [BTreeMap<KeyFrameId, usize>; 2] = [BTreeMap::new(), BTreeMap::new()];
    let Some(kf) = map.keyframe(keyframe) else { return (points, sharing) };
    for (_, p) in kf.points() {
        let Some(mp) = map.point(p) else { continue };
        let Some(s) = side(map, seam, mp.reference) else { continue };
        points[s] += 1;
        for &other in mp.observations().keys() {
            if other != keyframe && side(map, seam, other) == Some(s) {
                *sharing[s].entry(other).or_default() += 1;
            }
        }
    }
    (points, sharing)
}

/// The keyframe sharing most points (the oldest of a tie).
fn best(shared: &BTreeMap<KeyFrameId, usize>) -> Option<KeyFrameId> {
    shared.iter().max_by_key(|&(k, c)| (*c, std::cmp::Reverse(*k))).map(|(k, _)| *k)
}

/// Whether `keyframe` of the merged side is where the merge tied the maps (they agree there by
/// construction).
fn at_merge_place(map: &Map, seam: &OpenSeam, keyframe: KeyFrameId) -> bool {
    keyframe == seam.at || map.covisible(seam.at, usize::MAX).contains(&keyframe)
}

/// The crossing `(into_keyframe, merged_keyframe)` of `keyframe` that sees `points` of each side.
fn crossing(
    map: &Map,
    seam: &OpenSeam,
    keyframe: KeyFrameId,
    sides: (KeyFrameId, KeyFrameId),
    points: [usize; 2],
) -> Option<SeamCrossing> {
    let frame = |k| map.keyframe(k).map(|kf| kf.frame_index);
    Some(SeamCrossing {
        seam: *seam,
        keyframe,
        frame_index: frame(keyframe)?,
        into_keyframe: sides.0,
        merged_keyframe: sides.1,
        side_frames: (frame(sides.0)?, frame(sides.1)?),
        points: (points[0], points[1]),
    })
}

/// Whether keyframe `keyframe` of `map` crosses `seam` away from where it was merged: it observes
/// at least [`SEAM_POINTS`] points made in map `into` and as many made in the merged map before
/// the merge, and the merged map's keyframe it shares most with is neither the merge's keyframe
/// nor covisible with it.
pub fn find_crossing(map: &Map, seam: &OpenSeam, keyframe: KeyFrameId) -> Option<SeamCrossing> {
    let (points, sharing) = sides_seen(map, seam, keyframe);
    if points.iter().any(|&n| n < SEAM_POINTS) {
        return None;
    }
    let sides = (best(&sharing[0])?, best(&sharing[1])?);
    if at_merge_place(map, seam, sides.1) {
        return None;
    }
    crossing(map, seam, keyframe, sides, points)
}

/// Whether loop `found`, between two keyframes of the merged map, joins the two sides of `seam`
/// away from the merge place: its matched keyframe was made on one side, and its current one sees
/// more points of the other side than of the matched one's (a loop's matched side is the one
/// tracking did not find, so the current keyframe may see few of either). Such a
/// loop crosses the seam (the crossing's keyframe is the current one, its side keyframes the
/// matched one and the one the current shares most with), and correcting it as a loop would
/// move the current keyframe's side, which is right, onto the matched side, which was tied to
/// the other only at the merge place: it is corrected from the matched side instead
/// ([`DetectedLoop::reversed`]).
pub fn loop_crossing(map: &Map, seam: &OpenSeam, found: &DetectedLoop) -> Option<SeamCrossing> {
    let matched_side = side(map, seam, found.matched)?;
    let (points, sharing) = sides_seen(map, seam, found.current);
    let other = 1 - matched_side;
    if points[other] <= points[matched_side] {
        return None;
    }
    let seen = best(&sharing[other])?;
    let sides = if matched_side == 1 { (seen, found.matched) } else { (found.matched, seen) };
    if at_merge_place(map, seam, sides.1) {
        return None;
    }
    crossing(map, seam, found.current, sides, points)
}

#[cfg(test)]
mod tests {
    use geometry::nalgebra::Point3;
    use geometry::sim3::Sim3;
    use map::{Feature, KeyFrame, MapPointId};

    use super::*;
    use crate::test_support::truth;

    /// Adds keyframe `i` (at the test path's pose `i`) observing the points of `sees` and
    /// `new` points it makes; returns it and those.
    fn keyframe(
        map: &mut Map,
        i: usize,
        sees: &[&[MapPointId]],
        new: usize,
    ) -> (KeyFrameId, Vec<MapPointId>) {
        let n = sees.iter().map(|s| s.len()).sum::<usize>() + new;
        let feature = Feature { x: 600.0, y: 180.0, octave: 0, angle_deg: 0.0, stereo: None };
        let k = map.add_keyframe(KeyFrame::new(i, i as f64, truth(i), vec![feature; n], vec![[0; 32]; n]));
        let made: Vec<MapPointId> = (0..new)
            .map(|_| map.add_point(Point3::new(0.0, 0.0, 10.0), [0; 32], k).expect("point"))
            .collect();
        for (index, &p) in sees.iter().flat_map(|s| s.iter()).chain(&made).enumerate() {
            map.add_observation(p, k, index).expect("observation");
        }
        map.update_connections(k).expect("connections");
        (k, made)
    }

    /// Map 0 (keyframes 0–1) sees points `a`; map 1 starts at keyframe 2 (points `b`), goes on
    /// through keyframe 3, and its keyframe 4 (points `c`) closes the loop that merges it into
    /// map 0.
    fn merged() -> (Map, OpenSeam, [Vec<MapPointId>; 3]) {
        let mut map = Map::new();
        let (_, a) = keyframe(&mut map, 0, &[], 120);
        keyframe(&mut map, 1, &[&a[..100]], 0);
        map.start_map();
        let (_, b) = keyframe(&mut map, 2, &[], 120);
        let (_, between) = keyframe(&mut map, 3, &[&b[100..]], 60);
        let (at, c) = keyframe(&mut map, 4, &[&between], 120);
        map.merge(1, 0, at);
        (map, OpenSeam { merged: 1, into: 0, at }, [a, b, c])
    }

    #[test]
    fn a_keyframe_seeing_both_former_maps_away_from_the_merge_crosses_the_seam() {
        let (mut map, seam, [a, b, c]) = merged();
        let (k, _) = keyframe(&mut map, 5, &[&a[..60], &b[..SEAM_POINTS]], 30);
        let crossing = find_crossing(&map, &seam, k).expect("a crossing");
        assert_eq!((crossing.into_keyframe, crossing.merged_keyframe), (0, 2));
        assert_eq!((crossing.points, crossing.side_frames), ((60, SEAM_POINTS), (0, 2)));
        assert_eq!(crossing.frame_index, 5);
        // Too few of one side.
        let (k, _) = keyframe(&mut map, 6, &[&a[..60], &b[..SEAM_POINTS - 1]], 0);
        assert_eq!(find_crossing(&map, &seam, k), None);
        // Where the merge tied them: the merged side's best keyframe is the merge's.
        let (k, _) = keyframe(&mut map, 7, &[&a[..60], &c[..60]], 0);
        assert_eq!(find_crossing(&map, &seam, k), None);
        // Points made after the merge belong to neither side.
        let (_, after) = keyframe(&mut map, 8, &[], 60);
        let (k, _) = keyframe(&mut map, 9, &[&a[..60], &after], 0);
        assert_eq!(find_crossing(&map, &seam, k), None);
    }

    #[test]
    fn the_route_has_passed_the_seam_when_a_crossing_keyframe_sees_more_of_the_other_side() {
        let (mut map, seam, [a, b, _]) = merged();
        let mut watch = SeamWatch::new(seam);
        let sides = [(100, 50), (80, 60), (60, 60), (55, 70)];
        let passed: Vec<bool> = sides
            .iter()
            .enumerate()
            .map(|(i, &(into, merged))| {
                let (k, _) = keyframe(&mut map, 5 + i, &[&a[..into], &b[..merged]], 0);
                watch.passed(&map, k).is_some()
            })
            .collect();
        assert_eq!(passed, [false, false, false, true]);
        // From the other side: the first crossing sees more of the merged map.
        let mut watch = SeamWatch::new(seam);
        let (k, _) = keyframe(&mut map, 9, &[&a[..50], &b[..90]], 0);
        assert!(watch.passed(&map, k).is_none());
        let (k, _) = keyframe(&mut map, 10, &[&a[..90], &b[..50]], 0);
        assert!(watch.passed(&map, k).is_some());
    }

    /// A loop from `current` to `matched` (only the two keyframes matter here).
    fn found(current: KeyFrameId, matched: KeyFrameId) -> DetectedLoop {
        DetectedLoop {
            current,
            matched,
            frames: (current as usize, matched as usize),
            current_from_matched: Sim3::identity(),
            corrected_camera_from_world: Sim3::identity(),
            correction: 0.0,
            path_length: 0.0,
            inliers: 0,
            matches: 0,
            matched_points: Vec::new(),
        }
    }

    #[test]
    fn a_loop_from_one_side_to_the_other_away_from_the_merge_crosses_the_seam() {
        let (mut map, seam, [a, _, c]) = merged();
        // Keyframe 5 tracks the first map (20 of its points) and closes a loop with keyframe 2,
        // where the merged map started.
        let (k, _) = keyframe(&mut map, 5, &[&a[..20]], 30);
        let crossing = loop_crossing(&map, &seam, &found(k, 2)).expect("a crossing");
        assert_eq!((crossing.into_keyframe, crossing.merged_keyframe), (0, 2));
        assert_eq!((crossing.keyframe, crossing.points, crossing.side_frames), (k, (20, 0), (0, 2)));
        // A loop onto its own side is an ordinary loop, and so is one to the merge place.
        assert_eq!(loop_crossing(&map, &seam, &found(k, 1)), None);
        assert_eq!(loop_crossing(&map, &seam, &found(k, seam.at)), None);
        // A keyframe that sees as much of the matched side as of the other is not on the other.
        let (k, _) = keyframe(&mut map, 6, &[&a[..20], &c[..20]], 0);
        assert_eq!(loop_crossing(&map, &seam, &found(k, 2)), None);
        // Nor one that sees neither.
        let (k, _) = keyframe(&mut map, 7, &[], 30);
        assert_eq!(loop_crossing(&map, &seam, &found(k, 2)), None);
    }
}
