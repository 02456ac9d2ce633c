//! Hash containers keyed by keyframe or map-point id.
//!
//! Ids are integers the map hands out in sequence, so they need no keyed hash (SipHash costs more
//! than the lookup it serves): [`IdHasher`] multiplies and mixes the high bits down, which spreads
//! consecutive ids over the buckets and keeps ids chosen to collide (a crafted map file) from
//! piling into one.
//! Iteration order of these containers follows the table, not the ids: whatever must be in
//! creation order sorts the ids first.

use std::collections::{HashMap, HashSet};
use std::hash::{BuildHasherDefault, Hasher};

/// A multiplicative hasher for integer ids (not for untrusted byte strings).
#[derive(Clone, Copy, Debug, Default)]
pub struct IdHasher(u64);

impl Hasher for IdHasher {
    fn write(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.write_u64(u64::from(b));
        }
    }

    fn write_u64(&mut self, n: u64) {
        self.0 = (self.0.rotate_left(5) ^ n).wrapping_mul(0x9e37_79b9_7f4a_7c15);
    }

    fn write_usize(&mut self, n: usize) {
        self.write_u64(n as u64);
    }

    fn finish(&self) -> u64 {
        // The product's low bits depend only on the id's low bits, and the table picks buckets by
        // the low bits: fold the high bits in (SplitMix64's finalizer).
        let z = (self.0 ^ (self.0 >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z ^ (z >> 31)
    }
}

/// Builds [`IdHasher`]s.
pub type BuildIdHasher = BuildHasherDefault<IdHasher>;

/// A set of keyframe or map-point ids.
pub type IdSet = HashSet<u64, BuildIdHasher>;

/// A map from keyframe or map-point ids.
pub type IdMap<V> = HashMap<u64, V, BuildIdHasher>;

/// The keys of `map`, ascending.
pub(crate) fn sorted_keys<V>(map: &IdMap<V>) -> Vec<u64> {
    let mut keys: Vec<u64> = map.keys().copied().collect();
    keys.sort_unstable();
    keys
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn consecutive_and_strided_ids_spread_over_buckets() {
        let bucket = |id: u64| {
            let mut h = IdHasher::default();
            h.write_u64(id);
            h.finish() & 1023
        };
        for stride in [1u64, 1 << 10, 1 << 20, 1 << 32] {
            let buckets: HashSet<u64> = (0..1024u64).map(|i| bucket(i * stride)).collect();
            assert!(buckets.len() > 600, "stride {stride}: {} of 1024 buckets", buckets.len());
        }
    }
}
