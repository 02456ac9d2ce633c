//! The visual vocabulary: DBoW2's tree of binary words over ORB descriptors.
//!
//! A [`Vocabulary`] is a tree of `k`-way clusters `L` levels deep (ORB-SLAM2: k = 10, L = 6);
//! its leaves are the words, each with an inverse-document-frequency weight. A descriptor
//! descends from the root to the nearest child (Hamming distance, the first of equals) until a
//! leaf; an image becomes the L1-normalized sum of its words' weights ([`map::bow::BowVector`])
//! and, for matching, the list of its keypoints under each node `levels_up` above the leaves
//! ([`map::bow::FeatureVector`]).
//!
//! Three ways to get one: [`Vocabulary::train`] (hierarchical k-medians with k-means++ seeding,
//! deterministic from a seed), [`Vocabulary::from_text`] (ORB-SLAM2's `ORBvoc.txt` format:
//! a `k L scoring weighting` line, then `parent isLeaf d0 … d31 weight` per node in id order)
//! and [`Vocabulary::from_binary`] (this crate's compact form, written by
//! [`Vocabulary::to_binary`]: fixed-size arrays and a checksum, loaded with one read and no
//! parsing). Only DBoW2's L1 scoring with TF-IDF or TF weighting is supported, which is what
//! ORB-SLAM2 uses.
//!
//! This module holds the tree and the lookups (a word, an image's bag of words); `train`,
//! `text` and `binary` each hold one way in (and out).

use std::io::Read;
use std::path::Path;

use map::bow::{BowEncoder, BowVector, FeatureVector, NodeId, WordId};

mod binary;
#[cfg(test)]
mod tests;
mod text;
mod train;

use binary::MAGIC;
pub use binary::{READ_THREADS, binary_checksum};
pub use train::TrainParams;

/// A 256-bit ORB descriptor.
pub type Descriptor = [u8; 32];

const NO_WORD: u32 = u32::MAX;

/// Why a vocabulary could not be read or built.
#[derive(Debug, thiserror::Error)]
pub enum VocabularyError {
    /// The file could not be read.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The OS error.
        source: std::io::Error,
    },
    /// A text vocabulary is malformed.
    #[error("{path}:{line}: {problem}")]
    Text {
        /// The file (or `<text>`).
        path: String,
        /// 1-based line.
        line: usize,
        /// What is wrong.
        problem: String,
    },
    /// A binary vocabulary is malformed.
    #[error("{path}: {problem}")]
    Binary {
        /// The file (or `<bytes>`).
        path: String,
        /// What is wrong.
        problem: String,
    },
    /// Training was asked for something it cannot do.
    #[error("vocabulary training: {0}")]
    Training(String),
}

/// DBoW2's weighting of words.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Weighting {
    /// Term frequency × inverse document frequency (DBoW2 code 0, ORB-SLAM2's).
    TfIdf,
    /// Term frequency only (DBoW2 code 1; every word weighs 1).
    Tf,
}

impl Weighting {
    fn code(self) -> u32 {
        match self {
            Weighting::TfIdf => 0,
            Weighting::Tf => 1,
        }
    }

    fn from_code(code: u32) -> Result<Self, String> {
        match code {
            0 => Ok(Weighting::TfIdf),
            1 => Ok(Weighting::Tf),
            2 | 3 => {
                Err(format!("weighting {code} (IDF/binary) is not supported, only TF-IDF (0) and TF (1)"))
            }
            _ => Err(format!("unknown weighting {code}")),
        }
    }
}

/// DBoW2's L1 scoring, the only one supported (code 0).
const SCORING_L1: u32 = 0;

/// The vocabulary tree. Node 0 is the root; word `w` is the `w`-th leaf in node order.
#[derive(Clone, PartialEq)]
pub struct Vocabulary {
    k: u32,
    levels: u32,
    weighting: Weighting,
    /// Parent of each node (`u32::MAX` for the root).
    parents: Vec<u32>,
    /// Node descriptors as four little-endian words each (the distances of [`Vocabulary::word`]
    /// need no conversion).
    packed: Vec<[u64; 4]>,
    /// Word weight of each node (0 for inner nodes).
    weights: Vec<f64>,
    /// Word of each node (`NO_WORD` for inner nodes).
    word_of: Vec<u32>,
    /// Children of node `n`: `children[child_start[n]..child_start[n + 1]]`, in id order.
    child_start: Vec<u32>,
    children: Vec<u32>,
    /// Levels above the leaves of the direct index (ORB-SLAM2: 4).
    levels_up: u32,
}

impl std::fmt::Debug for Vocabulary {
    /// Its shape, not its million nodes.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Vocabulary")
            .field("k", &self.k)
            .field("levels", &self.levels)
            .field("weighting", &self.weighting)
            .field("nodes", &self.node_count())
            .field("words", &self.word_count())
            .field("levels_up", &self.levels_up)
            .finish()
    }
}

fn unpack(p: &[u64; 4]) -> Descriptor {
    let mut d = [0u8; 32];
    for (chunk, w) in d.chunks_exact_mut(8).zip(p) {
        chunk.copy_from_slice(&w.to_le_bytes());
    }
    d
}

fn pack(d: &Descriptor) -> [u64; 4] {
    std::array::from_fn(|k| u64::from_le_bytes(d[8 * k..8 * k + 8].try_into().unwrap_or([0; 8])))
}

fn distance64(a: &[u64; 4], b: &[u64; 4]) -> u32 {
    (a[0] ^ b[0]).count_ones()
        + (a[1] ^ b[1]).count_ones()
        + (a[2] ^ b[2]).count_ones()
        + (a[3] ^ b[3]).count_ones()
}

/// What a vocabulary derives from its parents and leaf flags: each node's word and children.
struct TreeTables {
    word_of: Vec<u32>,
    child_start: Vec<u32>,
    children: Vec<u32>,
}

impl TreeTables {
    /// The tables of the tree whose node `id` has parent `parents[id]` (node 0 the root, every
    /// parent before its children) and is a leaf when `is_leaf(id)`; an error if it is not a
    /// well-formed tree.
    fn new(parents: &[u32], is_leaf: impl Fn(usize) -> bool) -> Result<Self, String> {
        let n = parents.len();
        if n == 0 || parents[0] != u32::MAX {
            return Err("the tree has no root".into());
        }
        // Children counts, then (prefix sums) each node's first child slot: `child_start[p + 1]`
        // is first used as the cursor filling node p's slots, which leaves it at node p + 1's
        // first slot, so no second array is needed.
        let mut child_start = vec![0u32; n + 1];
        for (id, &p) in parents.iter().enumerate().skip(1) {
            if p as usize >= id {
                return Err(format!("node {id} has parent {p}, which does not come before it"));
            }
            if is_leaf(p as usize) {
                return Err(format!("node {id} has parent {p}, which is a leaf"));
            }
            child_start[p as usize + 2] += 1;
        }
        for i in 2..=n {
            child_start[i] += child_start[i - 1];
        }
        let mut children = vec![0u32; n - 1];
        for (id, &p) in parents.iter().enumerate().skip(1) {
            let slot = &mut child_start[p as usize + 1];
            children[*slot as usize] = id as u32;
            *slot += 1;
        }
        let mut word_of = vec![NO_WORD; n];
        let mut words = 0u32;
        for (id, word) in word_of.iter_mut().enumerate() {
            if is_leaf(id) {
                *word = words;
                words += 1;
            } else if child_start[id + 1] == child_start[id] {
                return Err(format!("node {id} is not a leaf but has no children"));
            }
        }
        if words == 0 {
            return Err("the tree has no words".into());
        }
        Ok(Self { word_of, child_start, children })
    }
}

impl Vocabulary {
    /// A vocabulary of the given nodes (`parents`, `packed` descriptors, `weights`) and the
    /// tables derived from them.
    fn assemble(
        k: u32,
        levels: u32,
        weighting: Weighting,
        parents: Vec<u32>,
        packed: Vec<[u64; 4]>,
        weights: Vec<f64>,
        tables: TreeTables,
    ) -> Self {
        let TreeTables { word_of, child_start, children } = tables;
        Self { k, levels, weighting, parents, packed, weights, word_of, child_start, children, levels_up: 4 }
    }

    /// The same vocabulary with the direct index `levels_up` levels above the leaves (ORB-SLAM2
    /// uses 4; a level at or above the root indexes everything under the root).
    pub fn with_levels_up(mut self, levels_up: u32) -> Self {
        self.levels_up = levels_up;
        self
    }

    /// Branching factor.
    pub fn k(&self) -> u32 {
        self.k
    }

    /// Depth.
    pub fn levels(&self) -> u32 {
        self.levels
    }

    /// Word weighting.
    pub fn weighting(&self) -> Weighting {
        self.weighting
    }

    /// Number of nodes, the root included.
    pub fn node_count(&self) -> usize {
        self.parents.len()
    }

    /// Number of words (leaves).
    pub fn word_count(&self) -> usize {
        self.word_of.iter().filter(|&&w| w != NO_WORD).count()
    }

    fn node_children(&self, node: usize) -> &[u32] {
        &self.children[self.child_start[node] as usize..self.child_start[node + 1] as usize]
    }

    /// The word of a descriptor with its weight, and the node of the direct index it falls
    /// under (DBoW2's `transform` of one feature).
    pub fn word(&self, descriptor: &Descriptor) -> (WordId, f64, NodeId) {
        let (node, index_node) = self.descend(descriptor);
        (self.word_of[node], self.weights[node], index_node)
    }

    /// The leaf a descriptor descends to (the nearest child at every level, the first of equals)
    /// and the node it passed at the direct index's level — the deepest node at or above that
    /// level (DBoW2 leaves it unset on a branch that ends higher; the node reached is the natural
    /// choice).
    fn descend(&self, descriptor: &Descriptor) -> (usize, NodeId) {
        let query = pack(descriptor);
        let index_level = self.levels as i64 - i64::from(self.levels_up);
        let mut node = 0usize;
        let mut index_node = 0u32;
        let mut level = 0i64;
        loop {
            let children = self.node_children(node);
            let Some((&first, rest)) = children.split_first() else { return (node, index_node) };
            level += 1;
            let mut best = first as usize;
            let mut best_d = distance64(&query, &self.packed[best]);
            for &c in rest {
                let d = distance64(&query, &self.packed[c as usize]);
                if d < best_d {
                    best_d = d;
                    best = c as usize;
                }
            }
            node = best;
            if level <= index_level {
                index_node = node as u32;
            }
        }
    }

    /// The bag of words and the direct index of an image's descriptors (DBoW2's `transform`
    /// with `levelsup`): words of zero weight are left out.
    pub fn transform(&self, descriptors: &[Descriptor]) -> (BowVector, FeatureVector) {
        let mut weights = Vec::with_capacity(descriptors.len());
        let mut index = Vec::with_capacity(descriptors.len());
        for (i, d) in descriptors.iter().enumerate() {
            let (word, w, node) = self.word(d);
            if w > 0.0 {
                weights.push((word, w));
                index.push((node, i as u32));
            }
        }
        (BowVector::from_weights(weights), FeatureVector::from_assignments(index))
    }

    /// Reads a vocabulary file: this crate's binary form when it starts with its magic bytes,
    /// else ORB-SLAM2's text format.
    pub fn load(path: &Path) -> Result<Self, VocabularyError> {
        let name = path.display().to_string();
        let io = |source| VocabularyError::Io { path: name.clone(), source };
        let mut file = std::fs::File::open(path).map_err(io)?;
        let len = file.metadata().map_err(io)?.len();
        let mut magic = [0u8; 8];
        let head = file.read(&mut magic).map_err(io)?;
        if head == 8 && &magic == MAGIC {
            // Straight from the file into the vocabulary's arrays.
            #[cfg(unix)]
            return Self::read_binary(&file, len, &name);
            #[cfg(not(unix))]
            return Self::read_binary(std::fs::read(path).map_err(io)?.as_slice(), len, &name);
        } else {
            let mut bytes = magic[..head].to_vec();
            file.read_to_end(&mut bytes).map_err(io)?;
            let text = String::from_utf8(bytes).map_err(|e| VocabularyError::Text {
                path: name.clone(),
                line: 0,
                problem: format!("neither a binary vocabulary nor text: {e}"),
            })?;
            Self::parse_text(&text, &name)
        }
    }
}

impl BowEncoder for Vocabulary {
    fn encode(&self, descriptors: &[[u8; 32]]) -> (BowVector, FeatureVector) {
        self.transform(descriptors)
    }
}
