//! The map file: a [`Map`] with everything ORB-SLAM2 keeps in one (keyframes with their
//! keypoints, descriptors, bags of words and graph links, map points with their observations,
//! the keyframe database, the erased keyframes' poses), so that a later run can localize in it
//! or extend it.
//!
//! Layout, little-endian: the magic `DFSLAMAP`, the format version (u32), 4 reserved bytes, the
//! payload's length (u64) and its [`Checksum`] (u64), then the payload: the [`MapFileInfo`]
//! (what the map was made with, for the loader to check), then the map. Every count is checked
//! against the bytes left before anything is allocated, and the decoded map is checked for
//! consistency (both sides of every observation, the spanning tree, ids below the counters), so
//! a truncated, bit-flipped or foreign file is an error, never a panic or a broken map.
//!
//! The encoding is canonical — keyframes, points and every list in id order, floats bit for
//! bit — so saving a loaded map gives the same bytes. Writing the bytes to disk (atomically) is the caller's.

use std::collections::BTreeSet;

use geometry::Se3;
use geometry::nalgebra::{Point3, Quaternion, Translation3, UnitQuaternion};

use crate::bow::{BowVector, FeatureVector};
use crate::checksum::Checksum;
use crate::{Feature, KeyFrame, KeyFrameId, Map, MapPoint, Observations};

/// First bytes of a map file.
pub const MAGIC: &[u8; 8] = b"DFSLAMAP";
/// The format version this build writes and reads.
pub const VERSION: u32 = 2;
const HEADER_BYTES: usize = 8 + 4 + 4 + 8 + 8;
const NONE: u64 = u64::MAX;

/// What a map was made with; a run that loads it checks these against its own.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct MapFileInfo {
    /// Fingerprint of the vocabulary the keyframes' bags of words came from (`None`: none).
    pub vocabulary: Option<u64>,
    /// Left camera `fx, fy, cx, cy` (pixels) and stereo `bf` (baseline × fx, pixel·metres) of the
    /// rectified images.
    pub camera: [f64; 5],
    /// Image width and height, pixels.
    pub image_size: (u32, u32),
    /// Pyramid levels and scale factor of the keypoints.
    pub pyramid: (u32, f32),
}

/// Why a map file was refused.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum MapFileError {
    /// Not a map file.
    #[error("not a map file (bad magic bytes)")]
    BadMagic,
    /// Written by another version of the format.
    #[error("map format version {0}, this build reads version {VERSION}")]
    Version(u32),
    /// Shorter than it says.
    #[error("truncated: {0}")]
    Truncated(String),
    /// The bytes do not hash to the stored checksum.
    #[error("checksum mismatch (corrupt file)")]
    Checksum,
    /// Decoded, but not a consistent map.
    #[error("inconsistent map: {0}")]
    Inconsistent(String),
}

struct Writer(Vec<u8>);

impl Writer {
    fn u8(&mut self, v: u8) {
        self.0.push(v);
    }
    fn u32(&mut self, v: u32) {
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    fn u64(&mut self, v: u64) {
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    fn len(&mut self, n: usize) {
        self.u64(n as u64);
    }
    fn f32(&mut self, v: f32) {
        self.u32(v.to_bits());
    }
    fn f64(&mut self, v: f64) {
        self.u64(v.to_bits());
    }
    fn id(&mut self, v: Option<u64>) {
        self.u64(v.unwrap_or(NONE));
    }
    fn pose(&mut self, p: &Se3) {
        let (t, q) = (p.translation.vector, p.rotation.coords);
        for v in [t.x, t.y, t.z, q.x, q.y, q.z, q.w] {
            self.f64(v);
        }
    }
}

struct Reader<'a> {
    bytes: &'a [u8],
    at: usize,
}

type Result<T> = std::result::Result<T, MapFileError>;

impl<'a> Reader<'a> {
    fn take(&mut self, n: usize, what: &str) -> Result<&'a [u8]> {
        if self.bytes.len() - self.at < n {
            return Err(MapFileError::Truncated(format!("the file ends inside {what}")));
        }
        let out = &self.bytes[self.at..self.at + n];
        self.at += n;
        Ok(out)
    }
    fn array<const N: usize>(&mut self, what: &str) -> Result<[u8; N]> {
        let b = self.take(N, what)?;
        Ok(std::array::from_fn(|i| b[i]))
    }
    fn u8(&mut self, what: &str) -> Result<u8> {
        Ok(self.take(1, what)?[0])
    }
    fn u32(&mut self, what: &str) -> Result<u32> {
        Ok(u32::from_le_bytes(self.array(what)?))
    }
    fn u64(&mut self, what: &str) -> Result<u64> {
        Ok(u64::from_le_bytes(self.array(what)?))
    }
    fn f32(&mut self, what: &str) -> Result<f32> {
        Ok(f32::from_bits(self.u32(what)?))
    }
    fn f64(&mut self, what: &str) -> Result<f64> {
        Ok(f64::from_bits(self.u64(what)?))
    }
    fn id(&mut self, what: &str) -> Result<Option<u64>> {
        Ok(Some(self.u64(what)?).filter(|&v| v != NONE))
    }
    /// A count of items at least `min_bytes` each: refused when the rest of the file cannot hold
    /// them, so that a corrupt count allocates nothing.
    fn len(&mut self, min_bytes: usize, what: &str) -> Result<usize> {
        let n = self.u64(what)?;
        let left = (self.bytes.len() - self.at) as u64;
        if n.saturating_mul(min_bytes.max(1) as u64) > left {
            return Err(MapFileError::Truncated(format!("{n} {what} do not fit in the {left} bytes left")));
        }
        Ok(n as usize)
    }
    fn pose(&mut self, what: &str) -> Result<Se3> {
        let mut v = [0.0; 7];
        for x in &mut v {
            *x = self.f64(what)?;
        }
        let q = Quaternion::new(v[6], v[3], v[4], v[5]);
        if !v.iter().all(|x| x.is_finite()) || (q.norm() - 1.0).abs() > 1e-6 {
            return Err(MapFileError::Inconsistent(format!("{what}: not a rigid motion")));
        }
        Ok(Se3::from_parts(Translation3::new(v[0], v[1], v[2]), UnitQuaternion::new_unchecked(q)))
    }
}

impl Map {
    /// The map file of this map (see the module documentation).
    pub fn to_file_bytes(&self, info: &MapFileInfo) -> Vec<u8> {
        let mut w = Writer(Vec::new());
        w.u64(info.vocabulary.unwrap_or(0));
        w.u8(u8::from(info.vocabulary.is_some()));
        for v in info.camera {
            w.f64(v);
        }
        w.u32(info.image_size.0);
        w.u32(info.image_size.1);
        w.u32(info.pyramid.0);
        w.f32(info.pyramid.1);
        w.u64(self.next_keyframe);
        w.u64(self.next_point);
        w.len(self.keyframes.len());
        for id in self.keyframe_ids() {
            let kf = &self.keyframes[&id];
            w.u64(id);
            w.u64(kf.frame_index as u64);
            w.f64(kf.timestamp_s);
            w.pose(&kf.camera_from_world);
            w.len(kf.features.len());
            for (f, d) in kf.features.iter().zip(&kf.descriptors) {
                w.f32(f.x);
                w.f32(f.y);
                w.u8(f.octave);
                w.f32(f.angle_deg);
                let (u_right, depth) = f.stereo.unwrap_or((f32::NAN, f32::NAN));
                w.u8(u8::from(f.stereo.is_some()));
                w.f32(u_right);
                w.f32(depth);
                w.0.extend_from_slice(d);
            }
            for p in &kf.points {
                w.id(*p);
            }
            w.len(kf.weights.len());
            for (&k, &n) in &kf.weights {
                w.u64(k);
                w.len(n);
            }
            w.len(kf.ordered.len());
            for &(k, n) in &kf.ordered {
                w.u64(k);
                w.len(n);
            }
            w.id(kf.parent);
            w.len(kf.children.len());
            for &c in &kf.children {
                w.u64(c);
            }
            w.len(kf.bow.entries().len());
            for &(word, weight) in kf.bow.entries() {
                w.u32(word);
                w.f64(weight);
            }
            w.len(kf.feature_vector.entries().len());
            for (node, features) in kf.feature_vector.entries() {
                w.u32(*node);
                w.len(features.len());
                for &f in features {
                    w.u32(f);
                }
            }
        }
        w.len(self.points.len());
        for id in self.point_ids() {
            let mp = &self.points[&id];
            w.u64(id);
            for v in [mp.position.x, mp.position.y, mp.position.z] {
                w.f64(v);
            }
            w.0.extend_from_slice(&mp.descriptor);
            w.u64(mp.reference);
            w.u32(mp.visible);
            w.u32(mp.found);
            w.len(mp.observations.len());
            for (&k, &i) in &mp.observations {
                w.u64(k);
                w.len(i);
            }
        }
        w.len(self.inverted.len());
        for (&word, list) in &self.inverted {
            w.u32(word);
            w.len(list.len());
            for &k in list {
                w.u64(k);
            }
        }
        w.len(self.erased.len());
        for (&id, (parent, pose)) in &self.erased {
            w.u64(id);
            w.u64(*parent);
            w.pose(pose);
        }
        w.len(self.maps.len());
        for m in &self.maps {
            w.u64(m.root);
            let (into, at) = m.merged_into.map_or((NONE, NONE), |(into, at)| (into as u64, at));
            w.u64(into);
            w.u64(at);
        }
        with_header(&w.0)
    }

    /// Reads a map file, checking its checksum and the map's consistency.
    pub fn from_file_bytes(bytes: &[u8]) -> Result<(Self, MapFileInfo)> {
        if !bytes.starts_with(MAGIC) {
            return Err(MapFileError::BadMagic);
        }
        let mut header = Reader { bytes, at: MAGIC.len() };
        let version = header.u32("the header")?;
        if version != VERSION {
            return Err(MapFileError::Version(version));
        }
        header.take(4, "the header")?;
        let (len, stored) = (header.u64("the header")?, header.u64("the header")?);
        let payload = &bytes[HEADER_BYTES.min(bytes.len())..];
        if payload.len() as u64 != len {
            return Err(MapFileError::Truncated(format!(
                "{} bytes of map, the header says {len}",
                payload.len()
            )));
        }
        let mut hash = Checksum::default();
        hash.add(payload);
        if hash.finish() != stored {
            return Err(MapFileError::Checksum);
        }
        let mut r = Reader { bytes: payload, at: 0 };
        let info = read_info(&mut r)?;
        let map = read_map(&mut r)?;
        if r.at != payload.len() {
            return Err(MapFileError::Inconsistent(format!("{} bytes after the map", payload.len() - r.at)));
        }
        map.check()?;
        Ok((map, info))
    }

    /// Everything a decoded map must satisfy for its methods to be safe to call.
    fn check(&self) -> Result<()> {
        let bad = |what: String| Err(MapFileError::Inconsistent(what));
        let known = |k: &KeyFrameId| self.keyframes.contains_key(k);
        for (&id, kf) in &self.keyframes {
            if id >= self.next_keyframe {
                return bad(format!("keyframe {id} at or above the next id {}", self.next_keyframe));
            }
            for (i, p) in kf.points() {
                if self.points.get(&p).and_then(|mp| mp.observations.get(&id)) != Some(&i) {
                    return bad(format!(
                        "keyframe {id} keypoint {i} sees point {p}, which does not see it back"
                    ));
                }
            }
            if let Some(parent) = kf.parent
                && !self.keyframes.get(&parent).is_some_and(|p| p.children.contains(&id))
            {
                return bad(format!("keyframe {id}'s parent {parent} does not list it as a child"));
            }
            for c in &kf.children {
                if self.keyframes.get(c).and_then(|c| c.parent) != Some(id) {
                    return bad(format!("keyframe {id}'s child {c} has another parent"));
                }
            }
            if !kf.weights.keys().all(known) || !kf.ordered.iter().all(|(k, _)| known(k)) {
                return bad(format!("keyframe {id} is connected to a keyframe not in the map"));
            }
            let n = kf.features.len();
            if kf.feature_vector.entries().iter().any(|(_, f)| f.iter().any(|&i| i as usize >= n)) {
                return bad(format!("keyframe {id}'s direct index names a keypoint it does not have"));
            }
        }
        for (&id, mp) in &self.points {
            if id >= self.next_point {
                return bad(format!("point {id} at or above the next id {}", self.next_point));
            }
            if !known(&mp.reference) && !self.erased.contains_key(&mp.reference) {
                return bad(format!("point {id}'s reference keyframe {} was never in the map", mp.reference));
            }
            for (&k, &i) in &mp.observations {
                if self.keyframes.get(&k).and_then(|kf| kf.point(i)) != Some(id) {
                    return bad(format!(
                        "point {id} is seen by keyframe {k} keypoint {i}, which does not see it"
                    ));
                }
            }
        }
        let roots_ascend = self.maps.windows(2).all(|w| w[0].root < w[1].root);
        if !roots_ascend || self.maps.iter().any(|m| !known(&m.root)) {
            return bad("the maps' roots are not keyframes of the map in id order".into());
        }
        let merged_earlier = |i: usize, m: &crate::MapRecord| m.merged_into.is_none_or(|(into, _)| into < i);
        if !self.maps.iter().enumerate().all(|(i, m)| merged_earlier(i, m)) {
            return bad("a map is merged into one that started after it".into());
        }
        if self.keyframes.is_empty() != self.maps.is_empty() {
            return bad("keyframes without a map, or a map without keyframes".into());
        }
        if !self.inverted.values().flatten().all(known) {
            return bad("the keyframe database names a keyframe not in the map".into());
        }
        Ok(())
    }
}

/// A payload behind its header: magic, version, length and checksum.
fn with_header(payload: &[u8]) -> Vec<u8> {
    let mut hash = Checksum::default();
    hash.add(payload);
    let mut out = Vec::with_capacity(HEADER_BYTES + payload.len());
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&VERSION.to_le_bytes());
    out.extend_from_slice(&[0; 4]);
    out.extend_from_slice(&(payload.len() as u64).to_le_bytes());
    out.extend_from_slice(&hash.finish().to_le_bytes());
    out.extend_from_slice(payload);
    out
}

fn read_info(r: &mut Reader<'_>) -> Result<MapFileInfo> {
    let what = "the map's description";
    let vocabulary = r.u64(what)?;
    let has_vocabulary = r.u8(what)? != 0;
    let mut camera = [0.0; 5];
    for v in &mut camera {
        *v = r.f64(what)?;
    }
    Ok(MapFileInfo {
        vocabulary: has_vocabulary.then_some(vocabulary),
        camera,
        image_size: (r.u32(what)?, r.u32(what)?),
        pyramid: (r.u32(what)?, r.f32(what)?),
    })
}

fn read_map(r: &mut Reader<'_>) -> Result<Map> {
    let mut map =
        Map { next_keyframe: r.u64("the counters")?, next_point: r.u64("the counters")?, ..Map::default() };
    for _ in 0..r.len(80, "keyframes")? {
        let id = r.u64("a keyframe")?;
        let kf = read_keyframe(r, id)?;
        if map.keyframes.insert(id, kf).is_some() {
            return Err(MapFileError::Inconsistent(format!("keyframe {id} twice")));
        }
    }
    for _ in 0..r.len(76, "map points")? {
        let id = r.u64("a map point")?;
        let what = "a map point";
        let position = Point3::new(r.f64(what)?, r.f64(what)?, r.f64(what)?);
        let descriptor = r.array::<32>(what)?;
        let (reference, visible, found) = (r.u64(what)?, r.u32(what)?, r.u32(what)?);
        let mut observations = Observations::default();
        for _ in 0..r.len(16, "observations")? {
            if observations.insert(r.u64(what)?, r.u64(what)? as usize).is_some() {
                return Err(MapFileError::Inconsistent(format!("map point {id} seen twice by one keyframe")));
            }
        }
        let point = MapPoint { position, descriptor, reference, visible, found, observations };
        if map.points.insert(id, point).is_some() {
            return Err(MapFileError::Inconsistent(format!("map point {id} twice")));
        }
    }
    for _ in 0..r.len(12, "words of the keyframe database")? {
        let word = r.u32("the keyframe database")?;
        let list = (0..r.len(8, "keyframes of a word")?)
            .map(|_| r.u64("the keyframe database"))
            .collect::<Result<Vec<_>>>()?;
        map.inverted.insert(word, list);
    }
    for _ in 0..r.len(72, "erased keyframes")? {
        let (id, parent) = (r.u64("an erased keyframe")?, r.u64("an erased keyframe")?);
        map.erased.insert(id, (parent, r.pose("an erased keyframe's pose")?));
    }
    for _ in 0..r.len(24, "maps")? {
        let what = "a map of the atlas";
        let (root, into, at) = (r.u64(what)?, r.u64(what)?, r.u64(what)?);
        let merged_into = (into != NONE).then_some((into as usize, at));
        map.maps.push(crate::MapRecord { root, merged_into });
    }
    Ok(map)
}

fn read_keyframe(r: &mut Reader<'_>, id: KeyFrameId) -> Result<KeyFrame> {
    let what = format!("keyframe {id}");
    let what = what.as_str();
    let frame_index = r.u64(what)? as usize;
    let timestamp_s = r.f64(what)?;
    let camera_from_world = r.pose(what)?;
    let n = r.len(54, "keypoints")?;
    let mut features = Vec::with_capacity(n);
    let mut descriptors = Vec::with_capacity(n);
    for _ in 0..n {
        let (x, y, octave, angle_deg) = (r.f32(what)?, r.f32(what)?, r.u8(what)?, r.f32(what)?);
        let has_stereo = r.u8(what)? != 0;
        let (u_right, depth) = (r.f32(what)?, r.f32(what)?);
        features.push(Feature { x, y, octave, angle_deg, stereo: has_stereo.then_some((u_right, depth)) });
        descriptors.push(r.array::<32>(what)?);
    }
    let mut kf = KeyFrame::new(frame_index, timestamp_s, camera_from_world, features, descriptors);
    for slot in &mut kf.points {
        *slot = r.id(what)?;
    }
    for _ in 0..r.len(16, "covisibility weights")? {
        kf.weights.insert(r.u64(what)?, r.u64(what)? as usize);
    }
    for _ in 0..r.len(16, "covisible keyframes")? {
        kf.ordered.push((r.u64(what)?, r.u64(what)? as usize));
    }
    kf.parent = r.id(what)?;
    let children = (0..r.len(8, "children")?).map(|_| r.u64(what)).collect::<Result<BTreeSet<_>>>()?;
    kf.children = children;
    let words =
        (0..r.len(12, "words")?).map(|_| Ok((r.u32(what)?, r.f64(what)?))).collect::<Result<Vec<_>>>()?;
    let mut nodes = Vec::new();
    for _ in 0..r.len(12, "direct-index nodes")? {
        let node = r.u32(what)?;
        let list =
            (0..r.len(4, "direct-index keypoints")?).map(|_| r.u32(what)).collect::<Result<Vec<_>>>()?;
        nodes.push((node, list));
    }
    kf.bow = BowVector::from_entries(words)
        .ok_or_else(|| MapFileError::Inconsistent(format!("{what}: bag of words out of order")))?;
    kf.feature_vector = FeatureVector::from_entries(nodes)
        .ok_or_else(|| MapFileError::Inconsistent(format!("{what}: direct index out of order")))?;
    Ok(kf)
}

#[cfg(test)]
mod tests {
    use geometry::nalgebra::Vector3;

    use super::*;

    const INFO: MapFileInfo = MapFileInfo {
        vocabulary: Some(0x0123_4567_89ab_cdef),
        camera: [718.856, 718.856, 607.1928, 185.2157, 386.1448],
        image_size: (1241, 376),
        pyramid: (8, 1.2),
    };

    /// Five keyframes in a chain, each sharing points with the next, with bags of words and
    /// stereo keypoints; one keyframe culled and one point erased, so every part of the map
    /// (the erased keyframes' poses too) is in the file.
    fn sample() -> Map {
        let mut map = Map::new();
        let mut previous: Vec<crate::MapPointId> = Vec::new();
        for k in 0..5u32 {
            let features: Vec<Feature> = (0..50u32)
                .map(|i| Feature {
                    x: 10.0 + i as f32 * 7.25,
                    y: 20.0 + k as f32 * 0.5,
                    octave: (i % 8) as u8,
                    angle_deg: i as f32 * 3.3,
                    stereo: (i % 3 != 0).then_some((5.0 + i as f32 * 7.0, 4.0 + i as f32 * 0.1)),
                })
                .collect();
            let descriptors = (0..50u8).map(|i| [i.wrapping_mul(k as u8 + 1); 32]).collect();
            let pose = Se3::from_parts(
                Translation3::new(f64::from(k), 0.1, -0.2),
                UnitQuaternion::from_scaled_axis(Vector3::new(0.01, 0.02 * f64::from(k), 0.0)),
            );
            if k == 2 {
                // A second map of the atlas, merged into the first below.
                map.start_map();
            }
            let bow = BowVector::from_weights((0..20).map(|w| (w * (k + 1), 1.0 + f64::from(w))));
            let fv = FeatureVector::from_assignments((0..50).map(|i| (i % 7, i)));
            let id = map.add_keyframe(
                KeyFrame::new(k as usize, f64::from(k) * 0.1, pose, features, descriptors).with_bow(bow, fv),
            );
            // Keypoints 0..30 see the previous keyframe's last 30 points, 30..50 make new ones.
            let mut made = Vec::new();
            for (i, &p) in previous.iter().enumerate().take(30) {
                map.add_observation(p, id, i).expect("observation");
                made.push(p);
            }
            for i in made.len()..50 {
                let p = map
                    .add_point(Point3::new(f64::from(k), i as f64, 10.0), [i as u8; 32], id)
                    .expect("point");
                map.add_observation(p, id, i).expect("observation");
                made.push(p);
            }
            map.update_connections(id).expect("connections");
            previous = made.split_off(20);
        }
        map.count_sighting(previous[0], true);
        map.erase_point(previous[1]).expect("erase point");
        map.erase_keyframe(3).expect("cull keyframe 3");
        map.merge(1, 0, 4);
        map
    }

    #[test]
    fn save_load_save_gives_the_same_bytes_and_map() {
        let map = sample();
        let bytes = map.to_file_bytes(&INFO);
        let (loaded, info) = Map::from_file_bytes(&bytes).expect("loads");
        assert_eq!(info, INFO);
        assert_eq!(loaded.to_file_bytes(&INFO), bytes);
        assert_eq!(loaded.keyframe_ids().collect::<Vec<_>>(), map.keyframe_ids().collect::<Vec<_>>());
        assert_eq!(loaded.point_ids().collect::<Vec<_>>(), map.point_ids().collect::<Vec<_>>());
        for k in map.keyframe_ids() {
            let (a, b) = (map.keyframe(k).expect("kf"), loaded.keyframe(k).expect("kf"));
            assert_eq!(a, b, "keyframe {k}");
            assert_eq!(map.covisible(k, 10), loaded.covisible(k, 10));
        }
        for p in map.point_ids() {
            assert_eq!(map.point(p), loaded.point(p), "point {p}");
        }
        // The culled keyframe still gives a pose, through its parent.
        assert_eq!(map.keyframe_pose(3), loaded.keyframe_pose(3));
        assert!(loaded.keyframe_pose(3).is_some());
        let bow = map.keyframe(4).expect("kf").bow().clone();
        assert_eq!(map.relocalization_candidates(&bow), loaded.relocalization_candidates(&bow));
        assert_eq!(loaded.maps(), map.maps());
        assert_eq!(loaded.maps().len(), 2);
    }

    #[test]
    fn truncated_flipped_and_foreign_files_are_refused() {
        let bytes = sample().to_file_bytes(&INFO);
        for len in (0..bytes.len()).step_by(97).chain([bytes.len() - 1]) {
            assert!(Map::from_file_bytes(&bytes[..len]).is_err(), "truncated to {len} bytes");
        }
        for at in (0..bytes.len()).step_by(89) {
            let mut flipped = bytes.clone();
            flipped[at] ^= 0x10;
            assert!(Map::from_file_bytes(&flipped).is_err(), "bit flipped at byte {at}");
        }
        assert_eq!(Map::from_file_bytes(b"DFORBVOC and more").err(), Some(MapFileError::BadMagic));
        let mut newer = bytes.clone();
        newer[8] = 3;
        assert_eq!(Map::from_file_bytes(&newer).err(), Some(MapFileError::Version(3)));
    }

    /// A point listing one keyframe twice (which a map cannot hold, so no writer makes it) is
    /// refused, not read as its last entry.
    #[test]
    fn a_point_seen_twice_by_one_keyframe_is_refused() {
        let map = sample();
        let bytes = map.to_file_bytes(&INFO);
        let p = map.point_ids().next().expect("a point");
        let mp = map.point(p).expect("the point");
        // The point's observation list as written: its count, then (keyframe, keypoint) pairs.
        let entry = |k: u64, i: usize| [k.to_le_bytes(), (i as u64).to_le_bytes()].concat();
        let mut list = (mp.observations().len() as u64).to_le_bytes().to_vec();
        let mut doubled = (mp.observations().len() as u64 + 1).to_le_bytes().to_vec();
        for (&k, &i) in mp.observations() {
            list.extend(entry(k, i));
            doubled.extend(entry(k, i));
        }
        let (&k, &i) = mp.observations().iter().next().expect("an observation");
        doubled.extend(entry(k, i));
        let payload = &bytes[HEADER_BYTES..];
        let at = payload.windows(list.len()).position(|w| w == list.as_slice()).expect("the list");
        let forged = [&payload[..at], &doubled[..], &payload[at + list.len()..]].concat();
        assert!(Map::from_file_bytes(&with_header(payload)).is_ok(), "the untouched payload loads");
        match Map::from_file_bytes(&with_header(&forged)) {
            Err(MapFileError::Inconsistent(why)) => assert!(why.contains("seen twice"), "{why}"),
            other => panic!("accepted a point seen twice by keyframe {k}: {:?}", other.map(|(_, i)| i)),
        }
    }

    /// A file whose checksum is right but whose map is not (a writer's bug, or a forged file) is
    /// refused by the consistency checks.
    #[test]
    fn an_inconsistent_map_is_refused_even_with_a_good_checksum() {
        let mut map = sample();
        // A point that claims an observation its keyframe does not have.
        let p = map.point_ids().next().expect("a point");
        map.points.get_mut(&p).expect("point").observations.insert(4, 49);
        let bytes = map.to_file_bytes(&INFO);
        match Map::from_file_bytes(&bytes) {
            Err(MapFileError::Inconsistent(why)) => assert!(why.contains("does not see it"), "{why}"),
            other => panic!("accepted an inconsistent map: {:?}", other.map(|(_, i)| i)),
        }
    }
}
