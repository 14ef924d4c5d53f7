//! How finely each keyframe's cloud is held on the GPU, so that hours of keyframes fit in a
//! bounded share of its memory. A 640 × 480 keyframe is 0.3 M points, 4.9 MB at 16 bytes a
//! point; a robot takes one every 8 m or 90 s and at each victim, so a two-hour mission would
//! hold 100 or more (half a gigabyte, more than many laptops' GPUs give a window). Past the
//! budget the oldest clouds are held at every second pixel of every second row, then every
//! fourth, then every eighth (1/64 of the points), the newest last: what the robot sees now
//! stays whole, and old rooms keep their shape at coarser grain.

/// Keyframe points the GPU holds at most, while thinning can still make room (8 M points,
/// 128 MB: a fifth of a 640 MB integrated GPU's share, and well within what `bench-render`
/// draws at a usable frame rate).
pub const POINT_BUDGET: u64 = 8_000_000;

/// The coarsest a cloud is held: every eighth pixel of every eighth row.
pub const MAX_STRIDE: u32 = 8;

/// The points a cloud of `full` points (at stride 1) holds at `stride` (about: rows and
/// columns both thinned).
pub fn points_at(full: u64, stride: u32) -> u64 {
    let s = u64::from(stride.max(1));
    full.div_ceil(s * s)
}

/// Newest clouds kept whole while older ones can still be thinned: what the robot sees now.
pub const KEEP_WHOLE: usize = 4;

/// The stride for each cloud, given each one's points at stride 1, oldest first: 1 for all
/// while they fit `budget`; else the oldest of the finest are halved in each direction, one at
/// a time, until they fit, the [`KEEP_WHOLE`] newest last, and at most to [`MAX_STRIDE`].
/// Strides never fall with age, and are powers of two.
pub fn strides(full_points_oldest_first: &[u64], budget: u64) -> Vec<u32> {
    let n = full_points_oldest_first.len();
    let mut strides = vec![1u32; n];
    let mut total: u64 = full_points_oldest_first.iter().sum();
    for thinnable in [n.saturating_sub(KEEP_WHOLE), n] {
        let mut level = 1;
        while total > budget && level < MAX_STRIDE {
            for (stride, &full) in strides[..thinnable]
                .iter_mut()
                .zip(full_points_oldest_first)
            {
                if total <= budget {
                    break;
                }
                if *stride == level {
                    total -= points_at(full, level) - points_at(full, level * 2);
                    *stride = level * 2;
                }
            }
            level *= 2;
        }
    }
    strides
}

#[cfg(test)]
mod tests {
    use super::*;

    const FRAME: u64 = 640 * 480;

    #[test]
    fn clouds_that_fit_are_whole() {
        assert_eq!(strides(&[FRAME; 20], POINT_BUDGET), vec![1; 20]);
        assert!(strides(&[], POINT_BUDGET).is_empty());
    }

    #[test]
    fn past_the_budget_the_oldest_thin_first_and_the_total_fits() {
        for n in [30, 60, 120, 400, 1000] {
            let full = vec![FRAME; n];
            let s = strides(&full, POINT_BUDGET);
            let held: u64 = full.iter().zip(&s).map(|(f, s)| points_at(*f, *s)).sum();
            assert!(held <= POINT_BUDGET, "{n} keyframes: {held} points");
            assert!(
                s[n - KEEP_WHOLE..].iter().all(|s| *s == 1),
                "{n}: the newest are whole"
            );
            assert!(s.windows(2).all(|w| w[0] >= w[1]), "{n}: {s:?}");
            assert!(s.iter().all(|s| s.is_power_of_two() && *s <= MAX_STRIDE));
            assert!(s[0] > 1, "{n}: the oldest was thinned");
        }
        assert_eq!(strides(&[FRAME; 30], POINT_BUDGET)[0], 2);
    }

    #[test]
    fn beyond_what_thinning_can_hold_every_cloud_is_at_the_coarsest_and_none_is_dropped() {
        let n = 2000;
        let s = strides(&vec![FRAME; n], POINT_BUDGET);
        assert_eq!(s.len(), n);
        assert!(s.iter().all(|s| *s == MAX_STRIDE));
    }
}
