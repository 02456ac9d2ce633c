//! The vocabulary's tests: training, both file formats, the fingerprint.

use std::fmt::Write as _;

use geometry::SplitMix64;

use super::binary::{HEADER_BYTES, PIECE_BYTES};
use super::train::majority;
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
    let text = include_bytes!("../../../../fuzz/seeds/vocabulary/text");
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
        (&format!("2 1 0 0\n0 0 {} 0.5\n", ["1"; 32].join(" ")) as &str, "not a leaf but has no children"),
    ] {
        let e = Vocabulary::parse_text(text, "voc.txt").unwrap_err().to_string();
        assert!(e.starts_with("voc.txt:") && e.contains(needle), "{e:?} lacks {needle:?}");
    }
}
