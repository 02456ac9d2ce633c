//! Bag-of-words vectors, as DBoW2 represents an image for place recognition.
//!
//! A vocabulary (in `loop-closing`) turns descriptors into a [`BowVector`] (visual word → weight,
//! L1-normalized) and a [`FeatureVector`] (the direct index: vocabulary node at a fixed level →
//! the keypoints under it, which restricts descriptor matching between two images to keypoints
//! under the same node). The map stores both per keyframe and keeps an inverted file over the
//! words (see [`crate::Map::relocalization_candidates`]); it depends on no vocabulary, only on
//! [`BowEncoder`], which a vocabulary implements.

/// Index of a visual word (a leaf of the vocabulary tree), numbered as DBoW2 numbers them.
pub type WordId = u32;
/// Index of a vocabulary tree node (the root is 0).
pub type NodeId = u32;

/// Word weights of an image: sorted by word, each word once, weights summing to 1 (DBoW2's
/// TF-IDF with L1 normalization).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct BowVector {
    entries: Vec<(WordId, f64)>,
}

impl BowVector {
    /// Sums the weights of each word in the order given (as DBoW2's `addWeight` does), then
    /// divides by their sum. Non-positive weights are left out.
    pub fn from_weights(weights: impl IntoIterator<Item = (WordId, f64)>) -> Self {
        let mut raw: Vec<(WordId, f64)> = weights.into_iter().filter(|&(_, w)| w > 0.0).collect();
        // Stable: the weights of one word keep their order, so the sums are DBoW2's.
        raw.sort_by_key(|&(word, _)| word);
        let mut entries: Vec<(WordId, f64)> = Vec::with_capacity(raw.len());
        for (word, w) in raw {
            match entries.last_mut() {
                Some((last, sum)) if *last == word => *sum += w,
                _ => entries.push((word, w)),
            }
        }
        let norm: f64 = entries.iter().map(|(_, w)| w.abs()).sum();
        if norm > 0.0 {
            for (_, w) in &mut entries {
                *w /= norm;
            }
        }
        Self { entries }
    }

    /// The vector of these entries as they are (a map file's); `None` unless the words
    /// strictly increase.
    pub(crate) fn from_entries(entries: Vec<(WordId, f64)>) -> Option<Self> {
        entries.windows(2).all(|w| w[0].0 < w[1].0).then_some(Self { entries })
    }

    /// `(word, weight)` by increasing word.
    pub fn entries(&self) -> &[(WordId, f64)] {
        &self.entries
    }

    /// Number of distinct words.
    pub fn len(&self) -> usize {
        self.entries.len()
    }

    /// Whether it has no word.
    pub fn is_empty(&self) -> bool {
        self.entries.is_empty()
    }

    /// DBoW2's L1 score, in `[0, 1]` (1: the same distribution of words):
    /// `1 − ½‖a − b‖₁`, computed over the shared words only.
    pub fn score(&self, other: &BowVector) -> f64 {
        let (mut i, mut j) = (0, 0);
        let mut sum = 0.0;
        while i < self.entries.len() && j < other.entries.len() {
            let (wa, va) = self.entries[i];
            let (wb, vb) = other.entries[j];
            match wa.cmp(&wb) {
                std::cmp::Ordering::Equal => {
                    sum += (va - vb).abs() - va.abs() - vb.abs();
                    i += 1;
                    j += 1;
                }
                std::cmp::Ordering::Less => i += 1,
                std::cmp::Ordering::Greater => j += 1,
            }
        }
        -sum / 2.0
    }
}

/// The direct index of an image: for each vocabulary node at one level (DBoW2's `levelsup`
/// above the leaves), the keypoints whose descriptors fall under it; sorted by node, keypoint
/// indices increasing.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct FeatureVector {
    entries: Vec<(NodeId, Vec<u32>)>,
}

impl FeatureVector {
    /// Groups `(node, keypoint index)` pairs by node.
    pub fn from_assignments(assignments: impl IntoIterator<Item = (NodeId, u32)>) -> Self {
        let mut raw: Vec<(NodeId, u32)> = assignments.into_iter().collect();
        raw.sort_unstable();
        let mut entries: Vec<(NodeId, Vec<u32>)> = Vec::new();
        for (node, feature) in raw {
            match entries.last_mut() {
                Some((last, list)) if *last == node => list.push(feature),
                _ => entries.push((node, vec![feature])),
            }
        }
        Self { entries }
    }

    /// The direct index of these entries as they are (a map file's); `None` unless the nodes
    /// strictly increase and so do the keypoints of each.
    pub(crate) fn from_entries(entries: Vec<(NodeId, Vec<u32>)>) -> Option<Self> {
        let sorted = entries.windows(2).all(|w| w[0].0 < w[1].0)
            && entries.iter().all(|(_, f)| f.windows(2).all(|w| w[0] < w[1]));
        sorted.then_some(Self { entries })
    }

    /// `(node, keypoint indices)` by increasing node.
    pub fn entries(&self) -> &[(NodeId, Vec<u32>)] {
        &self.entries
    }

    /// The nodes two images share, with their keypoints in each: `(mine, theirs)` per node.
    pub fn common<'a>(&'a self, other: &'a FeatureVector) -> impl Iterator<Item = (&'a [u32], &'a [u32])> {
        let (mut i, mut j) = (0, 0);
        std::iter::from_fn(move || {
            while i < self.entries.len() && j < other.entries.len() {
                let (na, a) = &self.entries[i];
                let (nb, b) = &other.entries[j];
                match na.cmp(nb) {
                    std::cmp::Ordering::Equal => {
                        i += 1;
                        j += 1;
                        return Some((a.as_slice(), b.as_slice()));
                    }
                    std::cmp::Ordering::Less => i += 1,
                    std::cmp::Ordering::Greater => j += 1,
                }
            }
            None
        })
    }
}

/// Turns the descriptors of an image into its bag of words and direct index (a vocabulary).
pub trait BowEncoder: Send + Sync {
    /// The BoW vector and the direct index of `descriptors` (keypoint `i` has descriptor `i`).
    fn encode(&self, descriptors: &[[u8; 32]]) -> (BowVector, FeatureVector);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn weights_are_summed_per_word_and_normalized() {
        let v = BowVector::from_weights([(7, 1.0), (2, 0.5), (7, 1.5), (3, 0.0)]);
        assert_eq!(v.entries(), &[(2, 0.5 / 3.0), (7, 2.5 / 3.0)]);
        assert_eq!(v.score(&v), 1.0);
        let w = BowVector::from_weights([(2, 1.0), (9, 1.0)]);
        // Shared word 2: 1 − ½(|1/6 − 1/2| + 5/6 + 1/2) = 1/6.
        assert!((v.score(&w) - 1.0 / 6.0).abs() < 1e-12);
        assert_eq!(v.score(&BowVector::default()), 0.0);
    }

    #[test]
    fn feature_vectors_meet_on_shared_nodes() {
        let a = FeatureVector::from_assignments([(5, 3), (1, 0), (5, 1), (8, 2)]);
        assert_eq!(a.entries(), &[(1, vec![0]), (5, vec![1, 3]), (8, vec![2])]);
        let b = FeatureVector::from_assignments([(5, 0), (8, 4), (9, 1)]);
        let common: Vec<_> = a.common(&b).collect();
        assert_eq!(common, vec![(&[1u32, 3][..], &[0u32][..]), (&[2u32][..], &[4u32][..])]);
    }
}
