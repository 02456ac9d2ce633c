//! Training a vocabulary as DBoW2's `create` does: hierarchical k-medians with k-means++ seeding
//! and bitwise-majority centres, deterministic from a seed.

use geometry::SplitMix64;

use super::{Descriptor, NO_WORD, TreeTables, Vocabulary, VocabularyError, Weighting, distance64, pack};

/// How [`Vocabulary::train`] builds the tree.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct TrainParams {
    /// Branching factor (ORB-SLAM2: 10).
    pub k: usize,
    /// Depth (ORB-SLAM2: 6).
    pub levels: usize,
    /// Seed of the k-means++ draws; the same seed and images give the same vocabulary.
    pub seed: u64,
    /// Cap on the k-medians iterations of one node (DBoW2 iterates until no assignment changes,
    /// which this reaches first on all but pathological inputs).
    pub max_iterations: usize,
}

impl Default for TrainParams {
    fn default() -> Self {
        Self { k: 10, levels: 6, seed: 1, max_iterations: 100 }
    }
}

impl Vocabulary {
    /// Trains a vocabulary on the descriptors of `images` as DBoW2's `create` does:
    /// hierarchical k-medians (k-means++ seeding, bitwise-majority centres, iterated until no
    /// assignment changes), nodes numbered depth-first by creation, then word weights
    /// `ln(N / Nᵢ)` from the number of images `Nᵢ` (of `N`) in which each word appears.
    pub fn train(images: &[Vec<Descriptor>], params: TrainParams) -> Result<Self, VocabularyError> {
        let TrainParams { k, levels, seed, max_iterations } = params;
        if k < 2 || !(1..=16).contains(&levels) {
            return Err(VocabularyError::Training(format!(
                "k = {k}, L = {levels}: need k ≥ 2 and 1 ≤ L ≤ 16"
            )));
        }
        let all: Vec<Descriptor> = images.iter().flatten().copied().collect();
        if all.is_empty() {
            return Err(VocabularyError::Training("no descriptors to train on".into()));
        }
        let mut tree = Tree {
            k,
            levels,
            max_iterations,
            rng: SplitMix64::new(seed),
            packed: all.iter().map(pack).collect(),
            parents: vec![u32::MAX],
            descriptors: vec![[0; 32]],
            has_children: vec![false],
        };
        let indices: Vec<u32> = (0..all.len() as u32).collect();
        tree.split(0, &all, indices, 1);
        let leaf: Vec<bool> = tree.has_children.iter().map(|&c| !c).collect();
        let n = tree.parents.len();
        let tables = TreeTables::new(&tree.parents, |id| leaf[id]).map_err(VocabularyError::Training)?;
        let packed = tree.descriptors.iter().map(pack).collect();
        let mut vocabulary = Self::assemble(
            k as u32,
            levels as u32,
            Weighting::TfIdf,
            tree.parents,
            packed,
            vec![1.0; n],
            tables,
        );
        // Inverse document frequency of every word over the training images.
        let mut images_with = vec![0u32; n];
        let mut last_image = vec![usize::MAX; n];
        for (i, image) in images.iter().enumerate() {
            for d in image {
                let node = vocabulary.descend(d).0;
                if last_image[node] != i {
                    last_image[node] = i;
                    images_with[node] += 1;
                }
            }
        }
        let total = images.len() as f64;
        for (id, w) in vocabulary.weights.iter_mut().enumerate() {
            *w = if vocabulary.word_of[id] != NO_WORD && images_with[id] > 0 {
                (total / f64::from(images_with[id])).ln()
            } else {
                0.0
            };
        }
        Ok(vocabulary)
    }
}

/// The tree while it is trained.
pub(super) struct Tree {
    k: usize,
    levels: usize,
    max_iterations: usize,
    rng: SplitMix64,
    /// Every training descriptor as four words.
    packed: Vec<[u64; 4]>,
    parents: Vec<u32>,
    descriptors: Vec<Descriptor>,
    has_children: Vec<bool>,
}

impl Tree {
    /// DBoW2's `HKmeansStep`: clusters `members` into the children of `parent` (at `level`),
    /// then recurses into every child with more than one member while `level < L`.
    pub(super) fn split(&mut self, parent: usize, all: &[Descriptor], members: Vec<u32>, level: usize) {
        if members.is_empty() {
            return;
        }
        let (centres, groups) = if members.len() <= self.k {
            // Trivial case: one cluster per descriptor.
            let centres = members.iter().map(|&m| all[m as usize]).collect();
            let groups = members.iter().map(|&m| vec![m]).collect();
            (centres, groups)
        } else {
            self.k_medians(all, &members)
        };
        let first_child = self.parents.len();
        for centre in &centres {
            self.parents.push(parent as u32);
            self.descriptors.push(*centre);
            self.has_children.push(false);
        }
        self.has_children[parent] = true;
        if level < self.levels {
            for (c, group) in groups.into_iter().enumerate() {
                if group.len() > 1 {
                    self.split(first_child + c, all, group, level + 1);
                }
            }
        }
    }

    pub(super) fn k_medians(
        &mut self,
        all: &[Descriptor],
        members: &[u32],
    ) -> (Vec<Descriptor>, Vec<Vec<u32>>) {
        let mut centres = self.seed_centres(all, members);
        let mut assignment: Vec<u32> = Vec::new();
        let mut groups: Vec<Vec<u32>> = Vec::new();
        for iteration in 0..self.max_iterations.max(1) {
            if iteration > 0 {
                for (c, group) in groups.iter().enumerate() {
                    // An emptied cluster keeps its centre.
                    if !group.is_empty() {
                        centres[c] = majority(all, group);
                    }
                }
            }
            let packed_centres: Vec<[u64; 4]> = centres.iter().map(pack).collect();
            let next: Vec<u32> = members
                .iter()
                .map(|&m| {
                    let d = &self.packed[m as usize];
                    let mut best = 0;
                    let mut best_d = distance64(d, &packed_centres[0]);
                    for (c, centre) in packed_centres.iter().enumerate().skip(1) {
                        let dist = distance64(d, centre);
                        if dist < best_d {
                            best_d = dist;
                            best = c;
                        }
                    }
                    best as u32
                })
                .collect();
            let changed = next != assignment;
            assignment = next;
            groups = vec![Vec::new(); centres.len()];
            for (&m, &c) in members.iter().zip(&assignment) {
                groups[c as usize].push(m);
            }
            if !changed {
                break;
            }
        }
        (centres, groups)
    }

    /// k-means++ seeding (DBoW2's `initiateClustersKMpp`): the first centre uniformly, each next
    /// one with probability proportional to the distance to the nearest centre so far.
    pub(super) fn seed_centres(&mut self, all: &[Descriptor], members: &[u32]) -> Vec<Descriptor> {
        let first = members[(self.rng.next_u64() % members.len() as u64) as usize];
        let mut centres = vec![all[first as usize]];
        let packed_first = self.packed[first as usize];
        let mut nearest: Vec<u32> =
            members.iter().map(|&m| distance64(&self.packed[m as usize], &packed_first)).collect();
        while centres.len() < self.k {
            let total: f64 = nearest.iter().map(|&d| f64::from(d)).sum();
            if total == 0.0 {
                // Every member equals a centre already: no more distinct centres to draw.
                break;
            }
            let cut = self.rng.next_unit() * total;
            let mut running = 0.0;
            let mut pick = members.len() - 1;
            for (i, &d) in nearest.iter().enumerate() {
                running += f64::from(d);
                if d > 0 && running >= cut {
                    pick = i;
                    break;
                }
            }
            let centre = all[members[pick] as usize];
            let packed_centre = self.packed[members[pick] as usize];
            for (n, &m) in nearest.iter_mut().zip(members) {
                *n = (*n).min(distance64(&self.packed[m as usize], &packed_centre));
            }
            centres.push(centre);
        }
        centres
    }
}

/// Bitwise majority of a group (DBoW2's `FORB::meanValue`: a bit is set when at least half the
/// descriptors, rounded up, have it). Small groups count bits directly; large ones count byte
/// values first, then bits per value.
pub(super) fn majority(all: &[Descriptor], group: &[u32]) -> Descriptor {
    let mut ones = [0u32; 256];
    if group.len() < 256 {
        for &m in group {
            for (byte, &b) in all[m as usize].iter().enumerate() {
                let mut bits = b;
                while bits != 0 {
                    ones[8 * byte + bits.trailing_zeros() as usize] += 1;
                    bits &= bits - 1;
                }
            }
        }
    } else {
        let mut histogram = vec![[0u32; 256]; 32];
        for &m in group {
            for (h, &b) in histogram.iter_mut().zip(&all[m as usize]) {
                h[b as usize] += 1;
            }
        }
        for (byte, h) in histogram.iter().enumerate() {
            for (value, &count) in h.iter().enumerate().filter(|(_, c)| **c > 0) {
                for bit in 0..8 {
                    if value >> bit & 1 == 1 {
                        ones[8 * byte + bit] += count;
                    }
                }
            }
        }
    }
    let half = group.len().div_ceil(2) as u32;
    let mut out = [0u8; 32];
    for (i, &n) in ones.iter().enumerate() {
        if n >= half {
            out[i / 8] |= 1 << (i % 8);
        }
    }
    out
}
