//! Percentiles of histograms, without allocation: the node's real-time
//! thread keeps its step periods and work per step in µs histograms
//! allocated before the loop, and `freeplay monitor` its latencies; both
//! read percentiles here. A percentile is the first bin whose cumulative
//! count reaches that share of `count` (exact integer comparison).

/// The first non-empty bin at which `num/den` of `count` samples have been
/// seen, or None if the histogram holds none.
pub fn quantile_bin<T: Copy + Into<u64>>(histogram: &[T], count: u64, num: u64, den: u64) -> Option<usize> {
    let mut seen = 0u64;
    for (bin, &n) in histogram.iter().enumerate() {
        let n: u64 = n.into();
        if n == 0 {
            continue;
        }
        seen += n;
        if seen * den >= count * num {
            return Some(bin);
        }
    }
    None
}

/// The last non-empty bin.
pub fn max_bin<T: Copy + Into<u64>>(histogram: &[T]) -> Option<usize> {
    histogram.iter().rposition(|&n| n.into() > 0)
}

/// (p50, p99, max) bins of a histogram holding `count` samples; zeros for an
/// empty one.
pub fn p50_p99_max<T: Copy + Into<u64>>(histogram: &[T], count: u64) -> (u64, u64, u64) {
    let bin = |b: Option<usize>| b.map_or(0, |b| b as u64);
    (bin(quantile_bin(histogram, count, 50, 100)), bin(quantile_bin(histogram, count, 99, 100)), bin(max_bin(histogram)))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_of_a_known_histogram() {
        // 100 samples: 50 at bin 3, 49 at bin 7, one at bin 900.
        let mut h = vec![0u32; 1000];
        h[3] = 50;
        h[7] = 49;
        h[900] = 1;
        assert_eq!(p50_p99_max(&h, 100), (3, 7, 900));
        // One more at bin 900: the 99th percentile moves there only when
        // fewer than 99 % of the samples are below it.
        h[900] = 2;
        assert_eq!(p50_p99_max(&h, 101), (7, 900, 900));
    }

    #[test]
    fn empty_and_single_sample_histograms() {
        let h = vec![0u64; 10];
        assert_eq!(p50_p99_max(&h, 0), (0, 0, 0));
        assert_eq!(quantile_bin(&h, 0, 1, 2), None);
        let mut h = vec![0u64; 10];
        h[4] = 1;
        assert_eq!(p50_p99_max(&h, 1), (4, 4, 4));
    }

    #[test]
    fn agrees_with_sorting_on_random_data() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        for n in [1usize, 2, 3, 10, 99, 100, 101, 1000, 4321] {
            let mut values: Vec<usize> = (0..n).map(|_| rng.gen_range(0..500)).collect();
            let mut h = vec![0u32; 500];
            for &v in &values {
                h[v] += 1;
            }
            values.sort_unstable();
            let nearest_rank = |p: f64| values[((p * n as f64).ceil() as usize).max(1) - 1] as u64;
            assert_eq!(p50_p99_max(&h, n as u64), (nearest_rank(0.5), nearest_rank(0.99), *values.last().unwrap() as u64), "n = {n}");
        }
    }
}
