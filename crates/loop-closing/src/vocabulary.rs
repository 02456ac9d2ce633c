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

use map::checksum::Checksum;
use std::fmt::Write as _;
use std::io::Read;
use std::path::Path;

use geometry::SplitMix64;
use map::bow::{BowEncoder, BowVector, FeatureVector, NodeId, WordId};

/// A 256-bit ORB descriptor.
pub type Descriptor = [u8; 32];

const NO_WORD: u32 = u32::MAX;
const MAGIC: &[u8; 8] = b"DFORBVOC";
/// Version 3: sections padded to 32 bytes, a checksum of the checksums of each section's 1 MiB
/// pieces, so that pieces load on several threads (version 2 had one checksum over 8-byte sections, version 1 was
/// read byte by byte).
const BINARY_VERSION: u32 = 3;
/// Magic, then version, k, L, weighting, node count (u32 each), padded to 32 bytes.
const HEADER_BYTES: usize = 32;
/// Every section of the binary form starts and ends at a multiple of this.
const SECTION_ALIGN: usize = 32;
/// The binary form's payload is checksummed in pieces of this size.
const PIECE_BYTES: usize = 1 << 20;
/// At most this many threads read a binary vocabulary.
pub const READ_THREADS: usize = 4;

/// The checksum a binary vocabulary ends with, of the `bytes` before it: the header's words, then
/// the checksum of each 1 MiB piece of each section, in order.
pub fn binary_checksum(bytes: &[u8]) -> u64 {
    let (header, payload) = bytes.split_at(HEADER_BYTES.min(bytes.len()));
    let n = header.get(24..28).map_or(0, |w| u32::from_le_bytes([w[0], w[1], w[2], w[3]]) as usize);
    let mut hash = Checksum::default();
    hash.add(header);
    let mut rest = payload;
    for size in section_bytes(n) {
        let (section, after) = rest.split_at(size.min(rest.len()));
        for piece in section.chunks(PIECE_BYTES) {
            let mut inner = Checksum::default();
            inner.add(piece);
            hash.add(&inner.finish().to_le_bytes());
        }
        rest = after;
    }
    hash.finish()
}

/// Bytes of the binary form's sections for `n` nodes: parents, leaf flags, descriptors,
/// weights, each padded to [`SECTION_ALIGN`].
fn section_bytes(n: usize) -> [usize; 4] {
    let align = |bytes: usize| bytes.saturating_add(SECTION_ALIGN - 1) / SECTION_ALIGN * SECTION_ALIGN;
    [align(n.saturating_mul(4)), align(n), n.saturating_mul(32), align(n.saturating_mul(8))]
}

/// One piece of a section to read: its index in the checksum, its offset in the file, and where
/// it goes.
type Piece<'a> = (usize, u64, &'a mut [u8]);

/// `sections` (laid out one after the other from `offset`) cut into checksum pieces, numbered
/// from `index`; both are advanced past them.
fn pieces<'a, const N: usize>(
    offset: &mut u64,
    index: &mut usize,
    sections: [&'a mut [u8]; N],
) -> Vec<Piece<'a>> {
    let mut out = Vec::new();
    for section in sections {
        for piece in section.chunks_mut(PIECE_BYTES) {
            let len = piece.len() as u64;
            out.push((*index, *offset, piece));
            *index += 1;
            *offset += len;
        }
    }
    out
}

/// Where a binary vocabulary is read from: exact reads at an offset, from any thread.
trait Source: Sync {
    fn read_at(&self, offset: u64, buf: &mut [u8]) -> std::io::Result<()>;
}

impl Source for [u8] {
    fn read_at(&self, offset: u64, buf: &mut [u8]) -> std::io::Result<()> {
        let start = usize::try_from(offset).unwrap_or(usize::MAX);
        let bytes = start.checked_add(buf.len()).and_then(|end| self.get(start..end));
        let bytes = bytes.ok_or(std::io::ErrorKind::UnexpectedEof)?;
        buf.copy_from_slice(bytes);
        Ok(())
    }
}

#[cfg(unix)]
impl Source for std::fs::File {
    fn read_at(&self, offset: u64, buf: &mut [u8]) -> std::io::Result<()> {
        std::os::unix::fs::FileExt::read_exact_at(self, buf, offset)
    }
}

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

    /// Parses ORB-SLAM2's text format.
    pub fn from_text(text: &str) -> Result<Self, VocabularyError> {
        Self::parse_text(text, "<text>")
    }

    fn parse_text(text: &str, path: &str) -> Result<Self, VocabularyError> {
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

    /// The compact binary form, little-endian, every section padded to a multiple of 32 bytes:
    /// magic `DFORBVOC`, version, k, L, weighting and node count (u32), then the parents (u32),
    /// leaf flags (u8), descriptors (32 B) and weights (f64) of every node, and the 64-bit
    /// [`binary_checksum`] of everything before it.
    pub fn to_binary(&self) -> Vec<u8> {
        let n = self.node_count();
        let mut out = Vec::with_capacity(HEADER_BYTES + n * 45 + 4 * SECTION_ALIGN + 8);
        out.extend_from_slice(MAGIC);
        for v in [BINARY_VERSION, self.k, self.levels, self.weighting.code(), n as u32] {
            out.extend_from_slice(&v.to_le_bytes());
        }
        out.resize(HEADER_BYTES, 0);
        let end_section = |out: &mut Vec<u8>| out.resize(out.len().next_multiple_of(SECTION_ALIGN), 0);
        for &p in &self.parents {
            out.extend_from_slice(&p.to_le_bytes());
        }
        end_section(&mut out);
        out.extend(self.word_of.iter().map(|&w| u8::from(w != NO_WORD)));
        end_section(&mut out);
        for d in &self.packed {
            for w in d {
                out.extend_from_slice(&w.to_le_bytes());
            }
        }
        end_section(&mut out);
        for w in &self.weights {
            out.extend_from_slice(&w.to_le_bytes());
        }
        end_section(&mut out);
        let checksum = binary_checksum(&out);
        out.extend_from_slice(&checksum.to_le_bytes());
        out
    }

    /// A 64-bit fingerprint of the whole tree, which map files name their vocabulary by: the
    /// checksum its binary form had in format version 2 (header, then parents, leaf flags,
    /// descriptors and weights, each padded to 8 bytes, one [`Checksum`] over all), kept as the
    /// definition when the format moved on so that maps saved before still load.
    pub fn fingerprint(&self) -> u64 {
        let n = self.node_count();
        let mut hash = Checksum::default();
        let mut section = Vec::with_capacity(32 * n + 8);
        let mut add = |section: &mut Vec<u8>| {
            section.resize(section.len().next_multiple_of(8), 0);
            hash.add(section);
            section.clear();
        };
        section.extend_from_slice(MAGIC);
        for v in [2, self.k, self.levels, self.weighting.code(), n as u32] {
            section.extend_from_slice(&v.to_le_bytes());
        }
        add(&mut section);
        section.extend(self.parents.iter().flat_map(|p| p.to_le_bytes()));
        add(&mut section);
        section.extend(self.word_of.iter().map(|&w| u8::from(w != NO_WORD)));
        add(&mut section);
        section.extend(self.packed.iter().flatten().flat_map(|w| w.to_le_bytes()));
        add(&mut section);
        section.extend(self.weights.iter().flat_map(|w| w.to_le_bytes()));
        add(&mut section);
        hash.finish()
    }

    /// Reads the binary form of [`Vocabulary::to_binary`].
    pub fn from_binary(bytes: &[u8]) -> Result<Self, VocabularyError> {
        if !bytes.starts_with(MAGIC) {
            let problem = "not a binary vocabulary (bad magic bytes)".to_string();
            return Err(VocabularyError::Binary { path: "<bytes>".into(), problem });
        }
        Self::read_binary(bytes, bytes.len() as u64, "<bytes>")
    }

    /// Reads a binary vocabulary of `len` bytes (magic included) from `source`, each section
    /// straight into its array, on up to [`READ_THREADS`] threads: while the others read the
    /// descriptors and weights piece by piece, the calling thread reads the parents and leaf
    /// flags, builds the tree's tables, then joins them. Most of a load is the kernel faulting in
    /// the fresh arrays, which threads do side by side.
    fn read_binary<S: Source + ?Sized>(source: &S, len: u64, path: &str) -> Result<Self, VocabularyError> {
        let err = |problem: String| VocabularyError::Binary { path: path.into(), problem };
        let mut header = [0u8; HEADER_BYTES];
        source.read_at(0, &mut header).map_err(|_| err("truncated header".into()))?;
        if &header[..8] != MAGIC {
            return Err(err("not a binary vocabulary (bad magic bytes)".into()));
        }
        let word =
            |at: usize| u32::from_le_bytes([header[at], header[at + 1], header[at + 2], header[at + 3]]);
        let (version, k, levels, weighting, n) = (word(8), word(12), word(16), word(20), word(24) as usize);
        if version != BINARY_VERSION {
            return Err(err(format!("version {version}, this build reads version {BINARY_VERSION}")));
        }
        let weighting = Weighting::from_code(weighting).map_err(err)?;
        let sections = section_bytes(n);
        let expected = (HEADER_BYTES + sections.iter().sum::<usize>() + 8) as u64;
        if len != expected {
            return Err(err(format!("{len} bytes, {n} nodes need {expected} (truncated or corrupt)")));
        }
        let mut parents = vec![0u32; sections[0] / 4];
        let mut leaf = vec![0u8; sections[1]];
        let mut packed = vec![[0u64; 4]; n];
        let mut weights = vec![0f64; sections[3] / 8];
        // The parents and leaf flags come first in the file, then the descriptors and weights.
        let structure_pieces = sections[0].div_ceil(PIECE_BYTES) + sections[1].div_ceil(PIECE_BYTES);
        let (mut offset, mut index) = ((HEADER_BYTES + sections[0] + sections[1]) as u64, structure_pieces);
        let data = pieces(
            &mut offset,
            &mut index,
            [bytemuck::cast_slice_mut(&mut packed), bytemuck::cast_slice_mut(&mut weights)],
        );
        let read = |(i, at, buf): Piece<'_>| -> std::io::Result<(usize, u64)> {
            source.read_at(at, buf)?;
            let mut hash = Checksum::default();
            hash.add(buf);
            Ok((i, hash.finish()))
        };
        let queue = std::sync::Mutex::new(data.into_iter());
        let drain = || -> std::io::Result<Vec<(usize, u64)>> {
            let mut sums = Vec::new();
            loop {
                let next = queue.lock().unwrap_or_else(std::sync::PoisonError::into_inner).next();
                let Some(piece) = next else { return Ok(sums) };
                sums.push(read(piece)?);
            }
        };
        let threads = std::thread::available_parallelism().map_or(1, |t| t.get()).min(READ_THREADS);
        let (sums, tables) = std::thread::scope(|scope| -> std::io::Result<_> {
            let workers: Vec<_> = (1..threads).map(|_| scope.spawn(drain)).collect();
            let structure = pieces(
                &mut (HEADER_BYTES as u64),
                &mut 0,
                [bytemuck::cast_slice_mut(&mut parents), &mut leaf],
            );
            let mut sums = structure.into_iter().map(read).collect::<std::io::Result<Vec<_>>>()?;
            // The file is little-endian; on a little-endian machine these are no-ops.
            parents.iter_mut().for_each(|p| *p = u32::from_le(*p));
            let tables = TreeTables::new(&parents[..n], |id| leaf[id] != 0);
            sums.extend(drain()?);
            for worker in workers {
                sums.extend(worker.join().unwrap_or_else(|e| std::panic::resume_unwind(e))?);
            }
            Ok((sums, tables))
        })
        .map_err(|e| err(format!("read failed: {e}")))?;
        let mut by_piece = vec![0u64; index];
        for (i, sum) in sums {
            by_piece[i] = sum;
        }
        let mut hash = Checksum::default();
        hash.add(&header);
        for sum in by_piece {
            hash.add(&sum.to_le_bytes());
        }
        let mut stored = [0u8; 8];
        source.read_at(len - 8, &mut stored).map_err(|e| err(format!("read failed: {e}")))?;
        if hash.finish() != u64::from_le_bytes(stored) {
            return Err(err("checksum mismatch (corrupt file)".into()));
        }
        let tables = tables.map_err(err)?;
        parents.truncate(n);
        weights.truncate(n);
        if cfg!(target_endian = "big") {
            packed.iter_mut().flatten().for_each(|w| *w = u64::from_le(*w));
            weights.iter_mut().for_each(|w| *w = f64::from_bits(u64::from_le(w.to_bits())));
        }
        Ok(Self::assemble(k, levels, weighting, parents, packed, weights, tables))
    }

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

impl BowEncoder for Vocabulary {
    fn encode(&self, descriptors: &[[u8; 32]]) -> (BowVector, FeatureVector) {
        self.transform(descriptors)
    }
}

/// The tree while it is trained.
struct Tree {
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
    fn split(&mut self, parent: usize, all: &[Descriptor], members: Vec<u32>, level: usize) {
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

    fn k_medians(&mut self, all: &[Descriptor], members: &[u32]) -> (Vec<Descriptor>, Vec<Vec<u32>>) {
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
    fn seed_centres(&mut self, all: &[Descriptor], members: &[u32]) -> Vec<Descriptor> {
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
fn majority(all: &[Descriptor], group: &[u32]) -> Descriptor {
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

#[cfg(test)]
mod tests {
    use super::*;

    /// Descriptors around `centres`, each with a few bits flipped (deterministic).
    fn clustered(centres: &[Descriptor], per: usize, seed: u64) -> Vec<Descriptor> {
        let mut rng = SplitMix64::new(seed);
        let mut out = Vec::new();
        for c in centres {
            for _ in 0..per {
                let mut d = *c;
                for _ in 0..8 {
                    let bit = (rng.next_u64() % 256) as usize;
                    d[bit / 8] ^= 1 << (bit % 8);
                }
                out.push(d);
            }
        }
        out
    }

    fn random_descriptors(n: usize, seed: u64) -> Vec<Descriptor> {
        let mut rng = SplitMix64::new(seed);
        (0..n)
            .map(|_| {
                let mut d = [0u8; 32];
                for chunk in d.chunks_exact_mut(8) {
                    chunk.copy_from_slice(&rng.next_u64().to_le_bytes());
                }
                d
            })
            .collect()
    }

    #[test]
    fn majority_rounds_half_up() {
        let all = [[0b0000_0011u8; 32], [0b0000_0001; 32], [0b0000_0000; 32], [0b0000_0010; 32]];
        // Bit 0: 2 of 4, bit 1: 2 of 4 — both reach ⌈4/2⌉ = 2.
        assert_eq!(majority(&all, &[0, 1, 2, 3])[0], 0b11);
        assert_eq!(majority(&all, &[0, 1, 2])[0], 0b01);
        // The large-group path agrees with the small-group one.
        let many: Vec<Descriptor> =
            (0..600u32).map(|i| std::array::from_fn(|b| (i * 31 + b as u32 * 7) as u8)).collect();
        let idx: Vec<u32> = (0..600).collect();
        let small: Vec<Descriptor> = many.iter().take(255).copied().collect();
        let direct = majority(&small, &idx[..255]);
        assert_eq!(majority(&many, &idx[..255]), direct);
        let mut twice = small.clone();
        twice.extend_from_slice(&small);
        assert_eq!(majority(&twice, &(0..510).collect::<Vec<u32>>()), direct, "doubling keeps the majority");
    }

    #[test]
    fn training_separates_clusters_and_is_deterministic() {
        // Three well separated clusters, k = 3: level 1 finds them, level 2 splits each.
        let centres = random_descriptors(3, 7);
        let images: Vec<Vec<Descriptor>> =
            (0..3).map(|i| clustered(&centres[i..(i + 2).min(3)], 40, i as u64)).collect();
        let params = TrainParams { k: 3, levels: 2, seed: 3, max_iterations: 100 };
        let voc = Vocabulary::train(&images, params).unwrap().with_levels_up(1);
        assert_eq!(
            voc,
            Vocabulary::train(&images, params).unwrap().with_levels_up(1),
            "same seed, same vocabulary"
        );
        let node = |d: &Descriptor| voc.word(d).2;
        for (c, centre) in centres.iter().enumerate() {
            let fresh = clustered(std::slice::from_ref(centre), 10, 100 + c as u64);
            assert!(fresh.iter().all(|d| node(d) == node(centre)), "cluster {c} split at level 1");
        }
        assert_ne!(node(&centres[0]), node(&centres[1]));
        assert_ne!(node(&centres[1]), node(&centres[2]));
        assert_ne!(node(&centres[0]), node(&centres[2]));
        // Image 2 has only cluster 2, which images 1 and 2 share: its words have weight ln(3/2).
        let (bow, fv) = voc.transform(&images[2]);
        assert!(!bow.is_empty());
        assert!((bow.entries().iter().map(|e| e.1).sum::<f64>() - 1.0).abs() < 1e-12);
        assert!(images[2].iter().all(|d| voc.word(d).1 == 0.0
            || (voc.word(d).1 - 1.5f64.ln()).abs() < 1e-12
            || voc.word(d).1 == 3f64.ln()));
        assert_eq!(fv.entries().len(), 1, "one level-1 node: cluster 2");
        // Images sharing a cluster score higher than images sharing none.
        let (b0, _) = voc.transform(&images[0]);
        let (b1, _) = voc.transform(&images[1]);
        assert!(b1.score(&bow) > b0.score(&bow), "{} vs {}", b1.score(&bow), b0.score(&bow));
        assert_eq!(b0.score(&bow), 0.0);
        assert!((bow.score(&bow) - 1.0).abs() < 1e-12);
    }

    #[test]
    fn text_and_binary_round_trip() {
        let images: Vec<Vec<Descriptor>> = (0..4).map(|i| random_descriptors(300, i)).collect();
        let voc = Vocabulary::train(&images, TrainParams { levels: 3, ..TrainParams::default() }).unwrap();
        assert!(voc.node_count() > 100);
        let text = voc.to_text();
        assert!(text.starts_with("10 3 0 0\n"));
        let from_text = Vocabulary::from_text(&text).unwrap();
        assert_eq!(from_text, voc);
        let bin = voc.to_binary();
        assert_eq!(Vocabulary::from_binary(&bin).unwrap(), voc);
        let mut corrupt = bin.clone();
        corrupt[100] ^= 1;
        let e = Vocabulary::from_binary(&corrupt).unwrap_err().to_string();
        assert!(e.contains("checksum"), "{e}");
        let e = Vocabulary::from_binary(&bin[..bin.len() - 3]).unwrap_err().to_string();
        assert!(e.contains("truncated"), "{e}");
    }

    /// A vocabulary of several checksum pieces (a full k = 10, L = 5 tree: 111 111 nodes, 5 MB),
    /// read on several threads from memory and from a file: the same tree, and a flipped bit in
    /// any piece is caught.
    #[test]
    fn binary_of_many_pieces_reads_on_threads() {
        let mut rng = SplitMix64::new(5);
        let mut text = String::from("10 5 0 0\n");
        let (mut first, mut count) = (0usize, 1usize);
        for level in 1..=5 {
            for parent in first..first + count {
                for _ in 0..10 {
                    let leaf = u8::from(level == 5);
                    let d: Vec<String> = (0..32).map(|_| (rng.next_u64() as u8).to_string()).collect();
                    let weight = if leaf == 1 { 0.5 + (rng.next_u64() % 100) as f64 / 64.0 } else { 0.0 };
                    let _ = writeln!(text, "{parent} {leaf} {} {weight}", d.join(" "));
                }
            }
            first += count;
            count *= 10;
        }
        let voc = Vocabulary::from_text(&text).unwrap();
        assert_eq!((voc.node_count(), voc.word_count()), (111_111, 100_000));
        let bin = voc.to_binary();
        assert!(bin.len() > 4 * PIECE_BYTES, "{} bytes", bin.len());
        assert_eq!(Vocabulary::from_binary(&bin).unwrap(), voc);
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("voc.dfvoc");
        std::fs::write(&path, &bin).unwrap();
        assert_eq!(Vocabulary::load(&path).unwrap(), voc);
        for at in [HEADER_BYTES + 3, HEADER_BYTES + 2 * PIECE_BYTES + 17, bin.len() - 9] {
            let mut corrupt = bin.clone();
            corrupt[at] ^= 0x10;
            let e = Vocabulary::from_binary(&corrupt).unwrap_err().to_string();
            assert!(e.contains("checksum"), "byte {at}: {e}");
        }
    }

    /// The fingerprint is the checksum of the format-2 binary form: that of the fuzz seed's
    /// vocabulary (k = 4, L = 2) as the format-2 writer stamped it.
    #[test]
    fn fingerprint_outlives_the_binary_format() {
        let text = include_bytes!("../../../fuzz/seeds/vocabulary/text");
        let voc = Vocabulary::from_text(std::str::from_utf8(&text[1..]).unwrap()).unwrap();
        assert_eq!(voc.node_count(), 21);
        assert_eq!(voc.fingerprint(), 0xd70d_b3d5_989f_6c47);
        assert_eq!(Vocabulary::from_binary(&voc.to_binary()).unwrap().fingerprint(), voc.fingerprint());
    }

    #[test]
    fn text_format_errors_name_the_line() {
        let ok = format!("2 1 0 0\n0 1 {} 0.5\n0 1 {} 0.25\n", ["1"; 32].join(" "), ["2"; 32].join(" "));
        let voc = Vocabulary::from_text(&ok).unwrap();
        assert_eq!((voc.node_count(), voc.word_count()), (3, 2));
        // DBoW2's transform: the nearest child, then its weight.
        let (word, weight, _) = voc.word(&[2; 32]);
        assert_eq!((word, weight), (1, 0.25));
        for (text, needle) in [
            ("", ":1: the file is empty"),
            ("10 6 0\n", ":1: expected `k L scoring weighting`"),
            ("10 6 2 0\n", "scoring 2 is not supported"),
            ("10 6 0 3\n", "weighting 3"),
            (&ok.replace("0.25", "x") as &str, ":3: node 2: expected a finite weight"),
            (&ok.replace("0 1 2 2", "0 1 2 256") as &str, ":3: node 2: descriptor byte 1"),
            (&format!("2 1 0 0\n5 1 {} 0.5\n", ["1"; 32].join(" ")) as &str, ":2: node 1: parent 5"),
            (
                &format!("2 1 0 0\n0 0 {} 0.5\n", ["1"; 32].join(" ")) as &str,
                "not a leaf but has no children",
            ),
        ] {
            let e = Vocabulary::parse_text(text, "voc.txt").unwrap_err().to_string();
            assert!(e.starts_with("voc.txt:") && e.contains(needle), "{e:?} lacks {needle:?}");
        }
    }
}
