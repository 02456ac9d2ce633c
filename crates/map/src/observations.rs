//! The keyframes that observe a map point.

use crate::KeyFrameId;

/// The keyframes that observe a map point, each with the index of its keypoint there, in
/// keyframe order. A point has a few to a few dozen: a sorted vector, searched by bisection,
/// with the read API of an ordered map.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Observations(Vec<(KeyFrameId, usize)>);

impl Observations {
    /// Number of observing keyframes.
    pub fn len(&self) -> usize {
        self.0.len()
    }

    /// Whether no keyframe observes the point.
    pub fn is_empty(&self) -> bool {
        self.0.is_empty()
    }

    /// The keypoint index of the point in `keyframe`.
    pub fn get(&self, keyframe: &KeyFrameId) -> Option<&usize> {
        self.0.binary_search_by_key(keyframe, |e| e.0).ok().map(|i| &self.0[i].1)
    }

    /// Whether `keyframe` observes the point.
    pub fn contains_key(&self, keyframe: &KeyFrameId) -> bool {
        self.get(keyframe).is_some()
    }

    /// The observing keyframes, ascending.
    pub fn keys(&self) -> impl Iterator<Item = &KeyFrameId> + '_ {
        self.0.iter().map(|e| &e.0)
    }

    /// `(keyframe, keypoint index)` pairs, by keyframe.
    pub fn iter(&self) -> impl Iterator<Item = (&KeyFrameId, &usize)> + '_ {
        self.0.iter().map(|e| (&e.0, &e.1))
    }

    /// Records that `keyframe` sees the point at keypoint `index`; returns the index it had.
    pub(crate) fn insert(&mut self, keyframe: KeyFrameId, index: usize) -> Option<usize> {
        match self.0.binary_search_by_key(&keyframe, |e| e.0) {
            Ok(i) => Some(std::mem::replace(&mut self.0[i].1, index)),
            Err(i) => {
                self.0.insert(i, (keyframe, index));
                None
            }
        }
    }

    /// Forgets `keyframe`'s observation; returns its keypoint index.
    pub(crate) fn remove(&mut self, keyframe: &KeyFrameId) -> Option<usize> {
        let i = self.0.binary_search_by_key(keyframe, |e| e.0).ok()?;
        Some(self.0.remove(i).1)
    }
}

impl<'a> IntoIterator for &'a Observations {
    type Item = (&'a KeyFrameId, &'a usize);
    type IntoIter = std::iter::Map<
        std::slice::Iter<'a, (KeyFrameId, usize)>,
        fn(&'a (KeyFrameId, usize)) -> (&'a KeyFrameId, &'a usize),
    >;

    fn into_iter(self) -> Self::IntoIter {
        self.0.iter().map(|e| (&e.0, &e.1))
    }
}

impl IntoIterator for Observations {
    type Item = (KeyFrameId, usize);
    type IntoIter = std::vec::IntoIter<(KeyFrameId, usize)>;

    fn into_iter(self) -> Self::IntoIter {
        self.0.into_iter()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn behaves_as_an_ordered_map() {
        let mut o = Observations::default();
        assert_eq!(o.insert(7, 1), None);
        assert_eq!(o.insert(3, 2), None);
        assert_eq!(o.insert(9, 3), None);
        assert_eq!(o.insert(3, 4), Some(2));
        assert_eq!(o.keys().copied().collect::<Vec<_>>(), vec![3, 7, 9]);
        assert_eq!(o.get(&3), Some(&4));
        assert!(!o.contains_key(&8));
        assert_eq!(o.remove(&7), Some(1));
        assert_eq!(o.remove(&7), None);
        assert_eq!(o.into_iter().collect::<Vec<_>>(), vec![(3, 4), (9, 3)]);
    }
}
