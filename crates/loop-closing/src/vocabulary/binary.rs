//! This crate's binary form of a vocabulary: fixed-size little-endian arrays in 32-byte-aligned
//! sections, checksummed in 1 MiB pieces so that a load reads them on several threads; and the
//! fingerprint map files name a vocabulary by.

use map::checksum::Checksum;

use super::{NO_WORD, TreeTables, Vocabulary, VocabularyError, Weighting};

pub(super) const MAGIC: &[u8; 8] = b"DFORBVOC";
/// Version 3: sections padded to 32 bytes, a checksum of the checksums of each section's 1 MiB
/// pieces, so that pieces load on several threads (version 2 had one checksum over 8-byte sections, version 1 was
/// read byte by byte).
pub(super) const BINARY_VERSION: u32 = 3;
/// Magic, then version, k, L, weighting, node count (u32 each), padded to 32 bytes.
pub(super) const HEADER_BYTES: usize = 32;
/// Every section of the binary form starts and ends at a multiple of this.
pub(super) const SECTION_ALIGN: usize = 32;
/// The binary form's payload is checksummed in pieces of this size.
pub(super) const PIECE_BYTES: usize = 1 << 20;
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
pub(super) fn section_bytes(n: usize) -> [usize; 4] {
    let align = |bytes: usize| bytes.saturating_add(SECTION_ALIGN - 1) / SECTION_ALIGN * SECTION_ALIGN;
    [align(n.saturating_mul(4)), align(n), n.saturating_mul(32), align(n.saturating_mul(8))]
}

/// One piece of a section to read: its index in the checksum, its offset in the file, and where
/// it goes.
pub(super) type Piece<'a> = (usize, u64, &'a mut [u8]);

/// `sections` (laid out one after the other from `offset`) cut into checksum pieces, numbered
/// from `index`; both are advanced past them.
pub(super) fn pieces<'a, const N: usize>(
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
pub(super) trait Source: Sync {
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

impl Vocabulary {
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
    pub(super) fn read_binary<S: Source + ?Sized>(
        source: &S,
        len: u64,
        path: &str,
    ) -> Result<Self, VocabularyError> {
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
}
