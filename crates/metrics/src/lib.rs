//! Trajectory accuracy: the numbers evo and the KITTI devkit report, computed the same way.
//!
//! - [`associate`] pairs an estimate with the ground truth (nearest timestamp, or frame by frame).
//! - [`evaluate`] aligns (Umeyama SE(3), Sim(3) or none) and computes APE (ATE) and RPE in
//!   translation and rotation, the KITTI `t_rel` / `r_rel`, and coverage.
//! - [`plot`] draws the aligned estimate over the ground truth as an SVG top view.
//!
//! Parity with evo 1.38 is pinned by tests on files evo scored.

mod associate;
mod errors;
pub mod plot;
mod stats;

use geometry::{Alignment, Trajectory, umeyama};

pub use associate::{associate, coverage};
pub use errors::{
    Delta, KITTI_SEGMENT_LENGTHS_M, KittiSegmentErrors, PoseRelation, ape, kitti_segment_errors, rpe,
    rpe_pairs,
};
pub use stats::Stats;

/// evo's default largest timestamp difference for pairing poses, seconds.
pub const DEFAULT_MAX_DIFFERENCE_S: f64 = 0.01;

/// Why two trajectories cannot be compared.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum MetricsError {
    /// Frame-by-frame pairing needs equal lengths.
    #[error(
        "the ground truth has {reference} poses and the estimate {estimate}: without timestamps they must match"
    )]
    LengthMismatch {
        /// Ground-truth poses.
        reference: usize,
        /// Estimated poses.
        estimate: usize,
    },
    /// One trajectory has timestamps and the other does not.
    #[error("one trajectory has timestamps and the other does not (give KITTI files their times.txt)")]
    MixedStamps,
    /// No pose of the estimate is near a ground-truth timestamp.
    #[error("no estimated pose is within {max_difference_s} s of a ground-truth pose")]
    NoMatches {
        /// The pairing window, seconds.
        max_difference_s: f64,
    },
    /// The alignment failed.
    #[error("cannot align the trajectories: {0}")]
    Align(#[from] geometry::AlignError),
}

/// Which alignment is applied to the estimate before errors are measured.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum AlignMode {
    /// Compare as they are.
    None,
    /// Rigid Umeyama alignment (evo `-a`).
    Se3,
    /// Similarity Umeyama alignment, for monocular estimates (evo `-as`).
    Sim3,
}

impl std::str::FromStr for AlignMode {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        match s.to_ascii_lowercase().as_str() {
            "none" => Ok(Self::None),
            "se3" => Ok(Self::Se3),
            "sim3" => Ok(Self::Sim3),
            other => Err(format!("unknown alignment `{other}` (expected se3, sim3 or none)")),
        }
    }
}

/// What [`evaluate`] computes and how.
#[derive(Clone, Debug, PartialEq)]
pub struct EvalOptions {
    /// Alignment of the estimate onto the ground truth.
    pub align: AlignMode,
    /// Pair spacing of the RPE.
    pub delta: Delta,
    /// Choose RPE pairs on the ground truth instead of the aligned estimate (evo's default).
    pub pairs_from_reference: bool,
    /// Largest timestamp difference when pairing poses, seconds.
    pub max_difference_s: f64,
    /// The frames of the sequence (seconds) for coverage; the ground-truth stamps when `None`.
    pub frame_times_s: Option<Vec<f64>>,
}

impl Default for EvalOptions {
    fn default() -> Self {
        Self {
            align: AlignMode::Se3,
            delta: Delta::Frames(1),
            pairs_from_reference: false,
            max_difference_s: DEFAULT_MAX_DIFFERENCE_S,
            frame_times_s: None,
        }
    }
}

/// Every number of one evaluation.
#[derive(Clone, Debug)]
pub struct Evaluation {
    /// The alignment applied to the estimate (identity for [`AlignMode::None`]).
    pub alignment: Alignment,
    /// The paired ground truth.
    pub reference: Trajectory,
    /// The paired estimate after alignment.
    pub aligned_estimate: Trajectory,
    /// APE translation, metres.
    pub ape_translation: Stats,
    /// APE rotation, degrees.
    pub ape_rotation_deg: Stats,
    /// RPE translation, metres, when there is at least one pair.
    pub rpe_translation: Option<Stats>,
    /// RPE rotation, degrees, when there is at least one pair.
    pub rpe_rotation_deg: Option<Stats>,
    /// The KITTI devkit measure, when the path is at least 100 m long.
    pub kitti: Option<KittiSegmentErrors>,
    /// Fraction of frames with an estimate, `[0, 1]`.
    pub coverage: f64,
    /// Length of the paired ground-truth path, metres.
    pub path_length_m: f64,
}

/// Pairs, aligns and scores an estimate against the ground truth.
pub fn evaluate(
    reference: &Trajectory,
    estimate: &Trajectory,
    options: &EvalOptions,
) -> Result<Evaluation, MetricsError> {
    let (reference_paired, estimate_paired) = associate(reference, estimate, options.max_difference_s)?;
    let alignment = match options.align {
        AlignMode::None => Alignment::identity(),
        AlignMode::Se3 | AlignMode::Sim3 => umeyama(
            &estimate_paired.positions(),
            &reference_paired.positions(),
            options.align == AlignMode::Sim3,
        )?,
    };
    let aligned = estimate_paired.transformed(&alignment);
    let stats = |v: Vec<f64>| Stats::of(&v);
    let pairs =
        rpe_pairs(if options.pairs_from_reference { &reference_paired } else { &aligned }, options.delta);
    let coverage = match (&options.frame_times_s, reference.timestamps_s(), estimate.timestamps_s()) {
        (Some(frames), _, Some(est)) => coverage(frames, est, options.max_difference_s),
        (None, Some(frames), Some(est)) => coverage(frames, est, options.max_difference_s),
        _ => estimate_paired.len() as f64 / reference.len().max(1) as f64,
    };
    let ape_translation = ape(&reference_paired, &aligned, PoseRelation::Translation);
    let ape_rotation = ape(&reference_paired, &aligned, PoseRelation::RotationDeg);
    Ok(Evaluation {
        alignment,
        ape_translation: Stats::of(&ape_translation)
            .ok_or(MetricsError::NoMatches { max_difference_s: options.max_difference_s })?,
        ape_rotation_deg: Stats::of(&ape_rotation)
            .ok_or(MetricsError::NoMatches { max_difference_s: options.max_difference_s })?,
        rpe_translation: stats(rpe(&reference_paired, &aligned, &pairs, PoseRelation::Translation)),
        rpe_rotation_deg: stats(rpe(&reference_paired, &aligned, &pairs, PoseRelation::RotationDeg)),
        kitti: kitti_segment_errors(&reference_paired, &aligned),
        coverage,
        path_length_m: reference_paired.path_length(),
        reference: reference_paired,
        aligned_estimate: aligned,
    })
}

/// The README's example, compiled and run as a doctest.
#[cfg(doctest)]
#[doc = include_str!("../README.md")]
pub struct ReadmeDoctests;
