//! Vocabulary loading and transform on a vocabulary of ORB-SLAM2's size: a full k = 10, L = 6
//! tree (1 111 111 nodes, 10⁶ words) of pseudo-random descriptors.
#![allow(missing_docs)] // criterion_group! generates undocumented items
#![allow(clippy::print_stderr)]

use std::fmt::Write as _;
use std::time::Instant;

use criterion::{Criterion, criterion_group, criterion_main};
use loop_closing::Vocabulary;

fn next(state: &mut u64) -> u64 {
    *state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
    *state >> 24
}

/// ORB-SLAM2's text format for a full tree, breadth first (as DBoW2 numbers a full tree's
/// children contiguously).
fn full_tree_text(k: usize, levels: usize) -> String {
    let mut state = 7u64;
    let mut text = format!("{k} {levels} 0 0\n");
    let (mut first, mut count) = (0usize, 1usize); // ids of the level above
    for level in 1..=levels {
        let leaf = u8::from(level == levels);
        for parent in first..first + count {
            for _ in 0..k {
                let _ = write!(text, "{parent} {leaf} ");
                for _ in 0..32 {
                    let _ = write!(text, "{} ", next(&mut state) as u8);
                }
                let _ = writeln!(
                    text,
                    "{}",
                    if leaf == 1 { 0.5 + (next(&mut state) % 1000) as f64 / 250.0 } else { 0.0 }
                );
            }
        }
        first += count;
        count *= k;
    }
    text
}

fn benches(c: &mut Criterion) {
    let text = full_tree_text(10, 6);
    let start = Instant::now();
    let vocabulary = Vocabulary::from_text(&text).unwrap_or_else(|e| panic!("{e}"));
    eprintln!(
        "{:?}: text ({} MB) parsed once in {:.2} s",
        vocabulary,
        text.len() / 1_000_000,
        start.elapsed().as_secs_f64()
    );
    let binary = vocabulary.to_binary();
    let dir = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
    let path = dir.path().join("voc.dfvoc");
    std::fs::write(&path, &binary).unwrap_or_else(|e| panic!("{e}"));

    let mut group = c.benchmark_group("vocabulary_1M_words");
    group.sample_size(10);
    group.bench_function("load_binary_file", |b| {
        b.iter(|| Vocabulary::load(&path).unwrap_or_else(|e| panic!("{e}")))
    });
    group.bench_function("from_binary_in_memory", |b| {
        b.iter(|| Vocabulary::from_binary(&binary).unwrap_or_else(|e| panic!("{e}")))
    });
    let mut state = 11u64;
    let descriptors: Vec<[u8; 32]> =
        (0..2000).map(|_| std::array::from_fn(|_| next(&mut state) as u8)).collect();
    group.bench_function("transform_2000_descriptors", |b| b.iter(|| vocabulary.transform(&descriptors)));
    group.finish();
}

criterion_group!(vocabulary_benches, benches);
criterion_main!(vocabulary_benches);
