//! The statistics of a sweep: the Wilson score interval of a pass rate, Spearman's rank
//! correlation, and histogram bins.

/// The two-sided 95 % normal quantile.
pub const Z95: f64 = 1.959_963_984_540_054;

/// The Wilson score interval of `k` successes in `n` trials at normal quantile `z`: `(low,
/// high)`. `(0, 1)` for no trials.
pub fn wilson(k: usize, n: usize, z: f64) -> (f64, f64) {
    if n == 0 {
        return (0.0, 1.0);
    }
    let n = n as f64;
    let p = k as f64 / n;
    let z2 = z * z;
    let denom = 1.0 + z2 / n;
    let centre = (p + z2 / (2.0 * n)) / denom;
    let half = z / denom * (p * (1.0 - p) / n + z2 / (4.0 * n * n)).sqrt();
    ((centre - half).max(0.0), (centre + half).min(1.0))
}

/// Ranks from 1, ties given the mean of the ranks they span.
pub fn ranks(x: &[f64]) -> Vec<f64> {
    let mut order: Vec<usize> = (0..x.len()).collect();
    order.sort_by(|&a, &b| x[a].total_cmp(&x[b]));
    let mut r = vec![0.0; x.len()];
    let mut i = 0;
    while i < order.len() {
        let mut j = i;
        while j + 1 < order.len() && x[order[j + 1]] == x[order[i]] {
            j += 1;
        }
        let mean = (i + j) as f64 / 2.0 + 1.0;
        for &k in &order[i..=j] {
            r[k] = mean;
        }
        i = j + 1;
    }
    r
}

/// Pearson's correlation; `None` when either side is constant or there are fewer than 3 pairs.
pub fn pearson(x: &[f64], y: &[f64]) -> Option<f64> {
    let n = x.len();
    if n != y.len() || n < 3 {
        return None;
    }
    let mx = x.iter().sum::<f64>() / n as f64;
    let my = y.iter().sum::<f64>() / n as f64;
    let (mut sxy, mut sxx, mut syy) = (0.0, 0.0, 0.0);
    for (a, b) in x.iter().zip(y) {
        sxy += (a - mx) * (b - my);
        sxx += (a - mx) * (a - mx);
        syy += (b - my) * (b - my);
    }
    if sxx <= 0.0 || syy <= 0.0 {
        return None;
    }
    Some((sxy / (sxx * syy).sqrt()).clamp(-1.0, 1.0))
}

/// Spearman's rank correlation of the pairs whose both values are finite; `None` when it is
/// undefined (a side constant, fewer than 3 pairs).
pub fn spearman(x: &[f64], y: &[f64]) -> Option<f64> {
    let (a, b): (Vec<f64>, Vec<f64>) = x
        .iter()
        .zip(y)
        .filter(|(a, b)| a.is_finite() && b.is_finite())
        .map(|(a, b)| (*a, *b))
        .unzip();
    pearson(&ranks(&a), &ranks(&b))
}

/// The |rho| above which a rank correlation of `n` pairs differs from none at about the 5 %
/// level (the large-sample test, `1.96 / sqrt(n - 1)`).
pub fn rho_threshold(n: usize) -> f64 {
    if n < 2 {
        return f64::INFINITY;
    }
    Z95 / ((n - 1) as f64).sqrt()
}

/// Histogram bins over the finite values: `(edges, counts)`, `edges.len() == counts.len() + 1`.
/// `bins` equal bins from the smallest to the largest value (a single value gets one bin of width
/// 1 around it); no values give no bins.
pub fn histogram(values: &[f64], bins: usize, range: Option<(f64, f64)>) -> (Vec<f64>, Vec<usize>) {
    let finite: Vec<f64> = values.iter().copied().filter(|v| v.is_finite()).collect();
    let Some((lo, hi)) = range.or_else(|| {
        finite.iter().fold(None, |acc, &v| match acc {
            None => Some((v, v)),
            Some((a, b)) => Some((f64::min(a, v), f64::max(b, v))),
        })
    }) else {
        return (Vec::new(), Vec::new());
    };
    let (lo, hi) = if hi > lo {
        (lo, hi)
    } else {
        (lo - 0.5, hi + 0.5)
    };
    let bins = bins.max(1);
    let width = (hi - lo) / bins as f64;
    let edges: Vec<f64> = (0..=bins).map(|i| lo + width * i as f64).collect();
    let mut counts = vec![0; bins];
    for v in finite {
        let i = (((v - lo) / width).floor() as isize).clamp(0, bins as isize - 1) as usize;
        counts[i] += 1;
    }
    (edges, counts)
}

/// How many bins for `n` values: about the square root, between 5 and 40.
pub fn bin_count(n: usize) -> usize {
    ((n as f64).sqrt().ceil() as usize).clamp(5, 40)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wilson_matches_worked_values() {
        // 8 of 10: (0.4902, 0.9433), the textbook example's figures.
        let (lo, hi) = wilson(8, 10, Z95);
        assert!(
            (lo - 0.4902).abs() < 1e-4 && (hi - 0.9433).abs() < 1e-4,
            "{lo} {hi}"
        );
        // All passes: the upper end is 1, the lower end n / (n + z^2).
        let (lo, hi) = wilson(20, 20, Z95);
        assert!((lo - 20.0 / (20.0 + Z95 * Z95)).abs() < 1e-12 && hi == 1.0);
        let (lo, hi) = wilson(0, 20, Z95);
        assert!(lo == 0.0 && (hi - Z95 * Z95 / (20.0 + Z95 * Z95)).abs() < 1e-12);
        assert_eq!(wilson(0, 0, Z95), (0.0, 1.0));
    }

    #[test]
    fn spearman_is_one_for_any_increasing_map_and_handles_ties() {
        let x = [1.0, 2.0, 3.0, 4.0, 5.0];
        let y: Vec<f64> = x.iter().map(|v: &f64| v.exp()).collect();
        assert!((spearman(&x, &y).unwrap() - 1.0).abs() < 1e-12);
        let down: Vec<f64> = x.iter().map(|v| -v * v).collect();
        assert!((spearman(&x, &down).unwrap() + 1.0).abs() < 1e-12);
        assert_eq!(ranks(&[3.0, 1.0, 3.0, 2.0]), vec![3.5, 1.0, 3.5, 2.0]);
        assert_eq!(spearman(&x, &[1.0; 5]), None);
        // A pass/fail column: perfectly separated by x.
        let pass = [1.0, 1.0, 1.0, 0.0, 0.0];
        let rho = spearman(&x, &pass).unwrap();
        assert!(rho < -0.8, "{rho}");
        // Non-finite pairs are left out.
        assert!(
            (spearman(&[1.0, f64::NAN, 2.0, 3.0], &[1.0, 0.0, 2.0, 3.0]).unwrap() - 1.0).abs()
                < 1e-12
        );
    }

    #[test]
    fn histogram_counts_every_finite_value_once() {
        let v = [0.0, 0.1, 0.5, 0.99, 1.0, f64::NAN];
        let (edges, counts) = histogram(&v, 4, None);
        assert_eq!(edges, vec![0.0, 0.25, 0.5, 0.75, 1.0]);
        assert_eq!(counts, vec![2, 0, 1, 2]);
        let (edges, counts) = histogram(&[2.0, 2.0], 3, None);
        assert_eq!((edges[0], edges[3]), (1.5, 2.5));
        assert_eq!(counts.iter().sum::<usize>(), 2);
        assert!(histogram(&[], 3, None).0.is_empty());
        assert_eq!(bin_count(1000), 32);
    }
}
