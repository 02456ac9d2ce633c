//! A fast 64-bit checksum for the project's binary files (vocabularies, maps): a corrupt or
//! truncated file is refused on load instead of read as garbage.

/// A 64-bit checksum over little-endian 8-byte words (binary files lay their sections out in
/// whole words): four FNV-style multiply-and-rotate lanes over consecutive words, so the load is not
/// held up by one long dependency chain; any flipped bit changes it.
#[derive(Clone, Copy, Debug)]
pub struct Checksum {
    lanes: [u64; 4],
}

impl Default for Checksum {
    fn default() -> Self {
        Self {
            lanes: [
                0xcbf2_9ce4_8422_2325,
                0x9e37_79b9_7f4a_7c15,
                0xc2b2_ae3d_27d4_eb4f,
                0x1656_67b1_9e37_79f9,
            ],
        }
    }
}

impl Checksum {
    fn mix(h: u64, w: u64) -> u64 {
        (h ^ w).wrapping_mul(0x0000_0100_0000_01b3).rotate_left(23)
    }

    /// Adds `bytes`, whose length must be a multiple of 8 (a tail is mixed in byte by byte).
    /// Adding a section in pieces whose lengths are multiples of 32 gives the same state as
    /// adding it whole.
    pub fn add(&mut self, bytes: &[u8]) {
        let (blocks, rest) = bytes.as_chunks::<32>();
        for block in blocks {
            for (k, lane) in self.lanes.iter_mut().enumerate() {
                let w = u64::from_le_bytes(std::array::from_fn(|i| block[8 * k + i]));
                *lane = Self::mix(*lane, w);
            }
        }
        let (words, tail) = rest.as_chunks::<8>();
        for w in words {
            self.lanes[0] = Self::mix(self.lanes[0], u64::from_le_bytes(*w));
        }
        for &b in tail {
            self.lanes[0] = Self::mix(self.lanes[0], u64::from(b));
        }
    }

    /// The checksum of everything added so far.
    pub fn finish(&self) -> u64 {
        self.lanes.iter().fold(0x8422_2325_cbf2_9ce4, |h, &lane| Self::mix(h, lane))
    }
}
