//! Symmetric block-sparse systems of `D × D` blocks (6 for SE(3) poses, 7 for Sim(3)), solved
//! by faer's sparse Cholesky: the reduced camera system of bundle adjustment and the normal
//! equations of pose graphs.
//!
//! The pattern (which blocks can be nonzero) is fixed for a problem, so the symbolic
//! factorization is made once and every Levenberg–Marquardt try only refactors the values.

use std::collections::HashMap;
use std::hash::{BuildHasherDefault, Hasher};

use faer::Side;
use faer::linalg::solvers::Solve as _;
use faer::sparse::linalg::solvers::{Llt, SymbolicLlt};
use faer::sparse::{SparseColMat, SymbolicSparseColMat, Triplet};
use geometry::nalgebra::SMatrix;

/// The lower-triangle block pattern of a `D·n × D·n` symmetric system and its symbolic
/// Cholesky factorization.
pub(crate) struct BlockPattern<const D: usize> {
    dim: usize,
    symbolic: SymbolicSparseColMat<usize>,
    llt: SymbolicLlt<usize>,
    /// `(row block, column block)` of each stored block, row ≥ column; block `b < n` is `(b, b)`.
    blocks: Vec<(usize, usize)>,
    index: HashMap<(usize, usize), usize, BuildHasherDefault<PairHasher>>,
    /// For stored block `b` and its column `c`, the value index of the block's first row.
    starts: Vec<[usize; D]>,
}

/// A multiply-rotate hash of block indices (as rustc's `FxHasher`): the pattern is looked up
/// once per pair of observations of a point, tens of thousands of times a solve, where the
/// standard SipHash would take a good part of the setup.
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct PairHasher(u64);

impl PairHasher {
    fn add(&mut self, x: u64) {
        self.0 = (self.0.rotate_left(5) ^ x).wrapping_mul(0x51_7c_c1_b7_27_22_0a_95);
    }
}

impl Hasher for PairHasher {
    fn write(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.add(u64::from(b));
        }
    }

    fn write_usize(&mut self, n: usize) {
        self.add(n as u64);
    }

    fn finish(&self) -> u64 {
        self.0
    }
}

/// Why a system could not be set up or solved.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct NotPositiveDefinite;

impl<const D: usize> BlockPattern<D> {
    /// The pattern of `n` diagonal blocks and the off-diagonal `pairs` (either order, repeats
    /// allowed; pairs of equal blocks are ignored).
    pub(crate) fn new(
        n: usize,
        pairs: impl IntoIterator<Item = (usize, usize)>,
    ) -> Result<Self, NotPositiveDefinite> {
        let mut index: HashMap<_, _, BuildHasherDefault<PairHasher>> = (0..n).map(|b| ((b, b), b)).collect();
        let mut blocks: Vec<(usize, usize)> = (0..n).map(|b| (b, b)).collect();
        for (a, b) in pairs {
            if a == b {
                continue;
            }
            let key = (a.max(b), a.min(b));
            index.entry(key).or_insert_with(|| {
                blocks.push(key);
                blocks.len() - 1
            });
        }
        let mut triplets = Vec::with_capacity(blocks.len() * D * D);
        for &(rb, cb) in &blocks {
            for r in 0..D {
                for c in 0..D {
                    if rb != cb || r >= c {
                        triplets.push(Triplet { row: D * rb + r, col: D * cb + c, val: 0.0 });
                    }
                }
            }
        }
        let dim = D * n;
        let matrix = SparseColMat::<usize, f64>::try_new_from_triplets(dim, dim, &triplets)
            .map_err(|_| NotPositiveDefinite)?;
        let symbolic = matrix.symbolic().to_owned().map_err(|_| NotPositiveDefinite)?;
        let llt = SymbolicLlt::try_new(symbolic.as_ref(), Side::Lower).map_err(|_| NotPositiveDefinite)?;
        let (col_ptr, row_idx) = (symbolic.col_ptr(), symbolic.row_idx());
        let starts = blocks
            .iter()
            .map(|&(rb, cb)| {
                std::array::from_fn(|c| {
                    let col = D * cb + c;
                    let rows = &row_idx[col_ptr[col]..col_ptr[col + 1]];
                    col_ptr[col] + rows.partition_point(|&r| r < D * rb)
                })
            })
            .collect();
        Ok(Self { dim, symbolic, llt, blocks, index, starts })
    }

    /// Number of stored blocks (the diagonal ones first).
    pub(crate) fn len(&self) -> usize {
        self.blocks.len()
    }

    /// The stored block `(max(a, b), min(a, b))`, if in the pattern.
    pub(crate) fn block(&self, a: usize, b: usize) -> Option<usize> {
        self.index.get(&(a.max(b), a.min(b))).copied()
    }

    /// Whether stored block `b` lies on the diagonal.
    pub(crate) fn is_diagonal(&self, b: usize) -> bool {
        self.blocks[b].0 == self.blocks[b].1
    }

    /// Solves `M x = rhs` where `M`'s stored blocks are `values` (block `b` holds rows
    /// `blocks[b].0`, columns `blocks[b].1`) and `damp(v)` replaces each diagonal entry `v`.
    pub(crate) fn solve(
        &self,
        values: &[SMatrix<f64, D, D>],
        damp: impl Fn(f64) -> f64,
        rhs: &[f64],
    ) -> Result<Vec<f64>, NotPositiveDefinite> {
        let mut val = vec![0.0; self.symbolic.row_idx().len()];
        for (b, (m, starts)) in values.iter().zip(&self.starts).enumerate() {
            let diagonal = self.is_diagonal(b);
            for c in 0..D {
                // A diagonal block stores its lower triangle only, from row c down.
                let first = if diagonal { c } else { 0 };
                for r in first..D {
                    let v = m[(r, c)];
                    val[starts[c] + r - first] = if diagonal && r == c { damp(v) } else { v };
                }
            }
        }
        let matrix = SparseColMat::new(self.symbolic.clone(), val);
        let llt = Llt::try_new_with_symbolic(self.llt.clone(), matrix.as_ref(), Side::Lower)
            .map_err(|_| NotPositiveDefinite)?;
        let mut x = faer::Mat::<f64>::from_fn(self.dim, 1, |r, _| rhs[r]);
        llt.solve_in_place(x.as_mut());
        Ok((0..self.dim).map(|r| x[(r, 0)]).collect())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use geometry::nalgebra::{DMatrix, DVector, Matrix6};

    #[test]
    fn solves_what_a_dense_cholesky_solves() {
        // A chain of 4 blocks with one extra coupling (0, 3); diagonally dominant.
        let pairs = [(1, 0), (2, 1), (3, 2), (0, 3)];
        let pattern = BlockPattern::<6>::new(4, pairs).unwrap_or_else(|_| panic!("pattern"));
        assert_eq!(pattern.len(), 8);
        let entry = |i: usize, j: usize| ((i * 7 + j * 3) % 11) as f64 / 11.0 - 0.5;
        let mut dense = DMatrix::<f64>::zeros(24, 24);
        let mut values = vec![Matrix6::<f64>::zeros(); pattern.len()];
        for (b, v) in values.iter_mut().enumerate() {
            let (rb, cb) = pattern.blocks[b];
            for r in 0..6 {
                for c in 0..6 {
                    let (i, j) = (6 * rb + r, 6 * cb + c);
                    let x = if i == j { 40.0 } else { entry(i.max(j), i.min(j)) };
                    v[(r, c)] = x;
                    dense[(i, j)] = x;
                    dense[(j, i)] = x;
                }
            }
        }
        let rhs: Vec<f64> = (0..24).map(|i| (i as f64).sin()).collect();
        let x = pattern.solve(&values, |v| v + 1.0, &rhs).unwrap_or_else(|_| panic!("solve"));
        for i in 0..24 {
            dense[(i, i)] += 1.0;
        }
        let expected = dense.cholesky().unwrap_or_else(|| panic!("dense")).solve(&DVector::from_vec(rhs));
        for (a, b) in x.iter().zip(expected.iter()) {
            assert!((a - b).abs() < 1e-12, "{a} vs {b}");
        }
    }
}
