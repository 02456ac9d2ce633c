//! ORB-SLAM2's text format of a vocabulary (`ORBvoc.txt`): a `k L scoring weighting` line, then
//! `parent isLeaf d0 … d31 weight` per node in id order.

use std::fmt::Write as _;

use super::{NO_WORD, SCORING_L1, TreeTables, Vocabulary, VocabularyError, Weighting, pack, unpack};

impl Vocabulary {
    /// Parses ORB-SLAM2's text format.
    pub fn from_text(text: &str) -> Result<Self, VocabularyError> {
        Self::parse_text(text, "<text>")
    }

    pub(super) fn parse_text(text: &str, path: &str) -> Result<Self, VocabularyError> {
        let err = |line: usize, problem: String| VocabularyError::Text { path: path.into(), line, problem };
        let mut lines = text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty());
        let Some((h, header)) = lines.next() else { return Err(err(1, "the file is empty".into())) };
        let fields: Vec<&str> = header.split_whitespace().collect();
        let numbers: Vec<u32> = fields.iter().filter_map(|f| f.parse().ok()).collect();
        if fields.len() != 4 || numbers.len() != 4 {
            return Err(err(h + 1, format!("expected `k L scoring weighting`, found {header:?}")));
        }
        let (k, levels, scoring, weighting) = (numbers[0], numbers[1], numbers[2], numbers[3]);
        if k < 2 || levels < 1 {
            return Err(err(h + 1, format!("k = {k} and L = {levels}: need k ≥ 2 and L ≥ 1")));
        }
        if scoring != SCORING_L1 {
            return Err(err(h + 1, format!("scoring {scoring} is not supported, only L1 (0)")));
        }
        let weighting = Weighting::from_code(weighting).map_err(|p| err(h + 1, p))?;
        let mut parents = vec![u32::MAX];
        let mut descriptors = vec![[0u64; 4]];
        let mut weights = vec![0.0];
        let mut leaf = vec![false];
        for (i, line) in lines {
            let mut f = line.split_whitespace();
            let id = parents.len();
            let parent: u32 = f
                .next()
                .and_then(|s| s.parse().ok())
                .ok_or_else(|| err(i + 1, format!("node {id}: expected a parent id")))?;
            if parent as usize >= id {
                return Err(err(i + 1, format!("node {id}: parent {parent} does not come before it")));
            }
            if leaf[parent as usize] {
                return Err(err(i + 1, format!("node {id}: parent {parent} is a leaf")));
            }
            let is_leaf = match f.next() {
                Some("0") => false,
                Some("1") => true,
                other => return Err(err(i + 1, format!("node {id}: leaf flag {other:?}, expected 0 or 1"))),
            };
            let mut d = [0u8; 32];
            for (b, byte) in d.iter_mut().enumerate() {
                *byte = f.next().and_then(|s| s.parse().ok()).ok_or_else(|| {
                    err(i + 1, format!("node {id}: descriptor byte {b} missing or not in 0..=255"))
                })?;
            }
            let weight: f64 = f
                .next()
                .and_then(|s| s.parse().ok())
                .filter(|w: &f64| w.is_finite() && *w >= 0.0)
                .ok_or_else(|| err(i + 1, format!("node {id}: expected a finite weight ≥ 0")))?;
            if f.next().is_some() {
                return Err(err(i + 1, format!("node {id}: extra fields after the weight")));
            }
            parents.push(parent);
            descriptors.push(pack(&d));
            weights.push(weight);
            leaf.push(is_leaf);
        }
        let tables = TreeTables::new(&parents, |id| leaf[id]).map_err(|p| err(text.lines().count(), p))?;
        Ok(Self::assemble(k, levels, weighting, parents, descriptors, weights, tables))
    }

    /// ORB-SLAM2's text format (readable by ORB-SLAM2's `loadFromTextFile`).
    pub fn to_text(&self) -> String {
        let mut s = String::with_capacity(self.node_count() * 110);
        let _ = writeln!(s, "{} {} {} {}", self.k, self.levels, SCORING_L1, self.weighting.code());
        for id in 1..self.node_count() {
            let _ = write!(s, "{} {} ", self.parents[id], u8::from(self.word_of[id] != NO_WORD));
            for b in unpack(&self.packed[id]) {
                let _ = write!(s, "{b} ");
            }
            // Shortest text that reads back to the same f64.
            let _ = writeln!(s, "{}", self.weights[id]);
        }
        s
    }
}
