//! The keyframe database: the inverted file from words to the keyframes that hold them, and the
//! relocalization and loop candidates it scores (DBoW2's, as ORB-SLAM2's `KeyFrameDatabase`).

use std::collections::BTreeSet;

use crate::bow::{BowVector, FeatureVector};
use crate::{IdMap, KeyFrameId, Map, MapError};

impl Map {
    /// Sets a keyframe's bag of words and direct index, and re-indexes its words.
    pub fn set_bow(
        &mut self,
        id: KeyFrameId,
        bow: BowVector,
        feature_vector: FeatureVector,
    ) -> Result<(), MapError> {
        let kf = self.keyframes.get_mut(&id).ok_or(MapError::UnknownKeyFrame(id))?;
        let old = std::mem::replace(&mut kf.bow, bow);
        kf.feature_vector = feature_vector;
        let new = kf.bow.clone();
        self.unindex_words(id, &old);
        self.index_words(id, &new);
        Ok(())
    }

    pub(crate) fn index_words(&mut self, id: KeyFrameId, bow: &BowVector) {
        for &(word, _) in bow.entries() {
            self.inverted.entry(word).or_default().push(id);
        }
    }

    pub(crate) fn unindex_words(&mut self, id: KeyFrameId, bow: &BowVector) {
        for &(word, _) in bow.entries() {
            if let Some(list) = self.inverted.get_mut(&word) {
                list.retain(|&k| k != id);
                if list.is_empty() {
                    self.inverted.remove(&word);
                }
            }
        }
    }

    /// Keyframes that look like the place a lost frame sees (ORB-SLAM2's
    /// `DetectRelocalizationCandidates`): those sharing more than 80 % of the most words any
    /// keyframe shares with `bow`, each group of covisible keyframes scored together, and the best
    /// keyframe of every group scoring over 75 % of the best group.
    pub fn relocalization_candidates(&self, bow: &BowVector) -> Vec<KeyFrameId> {
        self.bow_candidates(bow, &BTreeSet::new(), None)
    }

    /// Keyframes that may close a loop with `keyframe` (ORB-SLAM2's `DetectLoopCandidates`): as
    /// [`Map::relocalization_candidates`], leaving out the keyframes connected to it and those
    /// scoring below `min_score` (the lowest score of its covisible neighbours, in ORB-SLAM2).
    pub fn loop_candidates(&self, keyframe: KeyFrameId, min_score: f64) -> Vec<KeyFrameId> {
        let Some(kf) = self.keyframes.get(&keyframe) else { return Vec::new() };
        let mut exclude: BTreeSet<KeyFrameId> = kf.connected().collect();
        exclude.insert(keyframe);
        self.bow_candidates(&kf.bow, &exclude, Some(min_score))
    }

    pub(crate) fn bow_candidates(
        &self,
        bow: &BowVector,
        exclude: &BTreeSet<KeyFrameId>,
        min_score: Option<f64>,
    ) -> Vec<KeyFrameId> {
        // Words shared with each keyframe, in the order keyframes are met (ties follow it).
        let mut order: Vec<KeyFrameId> = Vec::new();
        let mut common: IdMap<usize> = IdMap::default();
        for (word, _) in bow.entries() {
            for &k in self.inverted.get(word).map_or(&[][..], Vec::as_slice) {
                if exclude.contains(&k) {
                    continue;
                }
                let c = common.entry(k).or_insert_with(|| {
                    order.push(k);
                    0
                });
                *c += 1;
            }
        }
        let Some(&max_common) = common.values().max() else { return Vec::new() };
        let min_common = 0.8 * max_common as f64;
        // Scores of every keyframe with enough shared words; those under `min_score` still
        // count towards their neighbours' groups, as in ORB-SLAM2.
        let mut scores: IdMap<f64> = IdMap::default();
        let mut scored: Vec<(f64, KeyFrameId)> = Vec::new();
        for &k in &order {
            if common[&k] as f64 > min_common {
                let score = bow.score(&self.keyframes[&k].bow);
                scores.insert(k, score);
                if min_score.is_none_or(|m| score >= m) {
                    scored.push((score, k));
                }
            }
        }
        let mut groups: Vec<(f64, KeyFrameId)> = Vec::new();
        let mut best_group = 0.0f64;
        for &(score, k) in &scored {
            let (mut accumulated, mut best, mut best_kf) = (score, score, k);
            for n in self.covisible(k, 10) {
                if let Some(&s) = scores.get(&n) {
                    accumulated += s;
                    if s > best {
                        best = s;
                        best_kf = n;
                    }
                }
            }
            groups.push((accumulated, best_kf));
            best_group = best_group.max(accumulated);
        }
        let retain = 0.75 * best_group;
        let mut taken = BTreeSet::new();
        groups.into_iter().filter(|&(acc, k)| acc > retain && taken.insert(k)).map(|(_, k)| k).collect()
    }
}
