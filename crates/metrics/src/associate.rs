use geometry::Trajectory;

use crate::MetricsError;

/// Pairs the poses of two trajectories.
///
/// Stamped trajectories are paired by nearest timestamp exactly as evo 1.38 does it: every pose of
/// the shorter trajectory takes the nearest pose of the longer one within `max_difference_s`
/// (inclusive), poses without a partner are dropped. Two unstamped (KITTI) trajectories pair frame by
/// frame and must have the same length. Returns the paired `(reference, estimate)`.
pub fn associate(
    reference: &Trajectory,
    estimate: &Trajectory,
    max_difference_s: f64,
) -> Result<(Trajectory, Trajectory), MetricsError> {
    let (Some(ref_times), Some(est_times)) = (reference.timestamps_s(), estimate.timestamps_s()) else {
        if reference.timestamps_s().is_some() != estimate.timestamps_s().is_some() {
            return Err(MetricsError::MixedStamps);
        }
        if reference.len() != estimate.len() {
            return Err(MetricsError::LengthMismatch {
                reference: reference.len(),
                estimate: estimate.len(),
            });
        }
        return Ok((reference.clone(), estimate.clone()));
    };
    let estimate_is_longer = estimate.len() > reference.len();
    let (short, long) = if estimate_is_longer { (ref_times, est_times) } else { (est_times, ref_times) };
    let pairs = nearest_time_pairs(short, long, max_difference_s);
    if pairs.is_empty() {
        return Err(MetricsError::NoMatches { max_difference_s });
    }
    let (short_ids, long_ids): (Vec<usize>, Vec<usize>) = pairs.into_iter().unzip();
    let (ref_ids, est_ids) = if estimate_is_longer { (short_ids, long_ids) } else { (long_ids, short_ids) };
    Ok((reference.select(&ref_ids), estimate.select(&est_ids)))
}

/// For every stamp of `short`, the index of the nearest stamp of `long` within `max_difference_s`.
fn nearest_time_pairs(short: &[f64], long: &[f64], max_difference_s: f64) -> Vec<(usize, usize)> {
    if long.is_empty() {
        return Vec::new();
    }
    let sorted = long.windows(2).all(|w| w[0] <= w[1]);
    let mut pairs = Vec::new();
    for (i, &t) in short.iter().enumerate() {
        let best = if sorted {
            if t < long[0] - max_difference_s || t > long[long.len() - 1] + max_difference_s {
                continue;
            }
            // evo: insertion point to the right, then the closer neighbour (ties go to the lower one).
            let upper = long.partition_point(|&s| s <= t).min(long.len() - 1);
            let diff_upper = long[upper] - t;
            let diff_lower = if upper > 0 { t - long[upper - 1] } else { f64::INFINITY };
            if diff_upper <= max_difference_s && diff_upper < diff_lower {
                upper
            } else if diff_lower <= max_difference_s && diff_lower <= diff_upper {
                upper - 1
            } else {
                continue;
            }
        } else {
            let (j, d) = long
                .iter()
                .map(|&s| (s - t).abs())
                .enumerate()
                .fold((0, f64::INFINITY), |best, (j, d)| if d < best.1 { (j, d) } else { best });
            if d > max_difference_s {
                continue;
            }
            j
        };
        pairs.push((i, best));
    }
    pairs
}

/// The fraction of `frame_times_s` (seconds) that have an estimate within `max_difference_s`, in
/// `[0, 1]`: the "% of frames reconstructed" of the paper.
pub fn coverage(frame_times_s: &[f64], estimate_times_s: &[f64], max_difference_s: f64) -> f64 {
    if frame_times_s.is_empty() {
        return 0.0;
    }
    let mut sorted = estimate_times_s.to_vec();
    sorted.sort_by(f64::total_cmp);
    let covered = frame_times_s
        .iter()
        .filter(|&&t| {
            let i = sorted.partition_point(|&s| s < t);
            let near = |j: usize| sorted.get(j).is_some_and(|&s| (s - t).abs() <= max_difference_s);
            near(i) || (i > 0 && near(i - 1))
        })
        .count();
    covered as f64 / frame_times_s.len() as f64
}

#[cfg(test)]
mod tests {
    use super::*;
    use geometry::Se3;

    fn stamped(times: &[f64]) -> Trajectory {
        let poses = times.iter().map(|&t| Se3::translation(t, 0.0, 0.0)).collect();
        Trajectory::from_stamped(times.to_vec(), poses).unwrap()
    }

    #[test]
    fn pairs_like_evo() {
        let reference = stamped(&[0.0, 0.1, 0.2, 0.3, 0.4, 0.5]);
        let estimate = stamped(&[0.005, 0.2, 0.33, 0.41]);
        let (r, e) = associate(&reference, &estimate, 0.01).unwrap();
        assert_eq!(r.timestamps_s().unwrap(), &[0.0, 0.2, 0.4]);
        assert_eq!(e.timestamps_s().unwrap(), &[0.005, 0.2, 0.41]);
        // Pairs come in the order of the shorter trajectory.
        let shuffled = stamped(&[0.41, 0.005, 0.33, 0.2]);
        let (r2, _) = associate(&reference, &shuffled, 0.01).unwrap();
        assert_eq!(r2.timestamps_s().unwrap(), &[0.4, 0.0, 0.2]);
        assert!(matches!(associate(&reference, &stamped(&[9.0]), 0.01), Err(MetricsError::NoMatches { .. })));
    }

    #[test]
    fn unstamped_pairs_by_index() {
        let a = Trajectory::from_poses(vec![Se3::identity(); 3]);
        assert!(associate(&a, &a, 0.01).is_ok());
        let b = Trajectory::from_poses(vec![Se3::identity(); 2]);
        assert!(matches!(
            associate(&a, &b, 0.01),
            Err(MetricsError::LengthMismatch { reference: 3, estimate: 2 })
        ));
        assert!(matches!(associate(&a, &stamped(&[0.0, 1.0, 2.0]), 0.01), Err(MetricsError::MixedStamps)));
    }

    #[test]
    fn coverage_counts_frames_with_an_estimate() {
        let frames = [0.0, 0.1, 0.2, 0.3];
        assert_eq!(coverage(&frames, &[0.3, 0.001, 0.2], 0.01), 0.75);
        assert_eq!(coverage(&frames, &[], 0.01), 0.0);
    }
}
