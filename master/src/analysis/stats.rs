//! The Mann–Whitney U test, two-sided, as the paper uses it to compare
//! conditions (12 seeds against 12).
//!
//! It follows the standard implementation (SciPy's `mannwhitneyu`, method
//! "auto"): U is the statistic of the first sample; the p-value is exact
//! (the null distribution of U counted by recurrence) when either sample
//! has at most 8 values and there are no ties, and otherwise the normal
//! approximation with the tie correction of the variance and a continuity
//! correction of 0.5. Written here because no maintained Rust crate offers
//! the test with these corrections; the normal tail comes from `statrs`.

use statrs::distribution::{ContinuousCDF, Normal};

/// How the p-value was found.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Method {
    Exact,
    Asymptotic,
}

/// One test's result.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct MannWhitney {
    /// U of the first sample: the number of pairs (x, y) with x > y, ties
    /// counting one half.
    pub u: f64,
    /// Two-sided p-value.
    pub p: f64,
    pub method: Method,
    /// U / (n1·n2) − 0.5 scaled to [−1, 1] (the rank-biserial correlation):
    /// positive when the first sample tends to be larger.
    pub effect: f64,
}

/// Why a test cannot be run.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum StatsError {
    #[error("a sample is empty")]
    Empty,
    #[error("a sample holds a value that is not a number")]
    NotANumber,
}

/// Average ranks (1-based) of `values`, and Σ(t³ − t) over tie groups.
fn ranks(values: &[f64]) -> (Vec<f64>, f64) {
    let mut order: Vec<usize> = (0..values.len()).collect();
    order.sort_by(|&a, &b| values[a].total_cmp(&values[b]));
    let mut ranks = vec![0.0; values.len()];
    let mut ties = 0.0;
    let mut i = 0;
    while i < order.len() {
        let mut j = i;
        while j + 1 < order.len() && values[order[j + 1]] == values[order[i]] {
            j += 1;
        }
        // Positions i..=j (0-based) share the mean of ranks i+1..=j+1.
        let rank = (i + j) as f64 / 2.0 + 1.0;
        for &k in &order[i..=j] {
            ranks[k] = rank;
        }
        let t = (j - i + 1) as f64;
        ties += t * t * t - t;
        i = j + 1;
    }
    (ranks, ties)
}

/// P(U ≥ u) under the null hypothesis for samples of sizes m and n without
/// ties: the number of arrangements with U = k, by the recurrence
/// f(m, n, k) = f(m − 1, n, k − n) + f(m, n − 1, k), over C(m + n, m).
fn exact_upper_tail(m: usize, n: usize, u: usize) -> f64 {
    let max = m * n;
    // previous[j][k]: arrangements of i − 1 x's and j y's with U = k; one
    // row of i at a time keeps memory at (n + 1)·(m·n + 1).
    let mut previous = vec![vec![0f64; max + 1]; n + 1];
    for row in previous.iter_mut() {
        row[0] = 1.0;
    }
    for i in 1..=m {
        let mut current = vec![vec![0f64; max + 1]; n + 1];
        current[0][0] = 1.0;
        for j in 1..=n {
            for k in 0..=i * j {
                let last_is_x = if k >= j { previous[j][k - j] } else { 0.0 };
                current[j][k] = last_is_x + current[j - 1][k];
            }
        }
        previous = current;
    }
    let counts = &previous[n];
    let total: f64 = counts.iter().sum();
    counts[u.min(max + 1)..].iter().sum::<f64>() / total
}

/// The two-sided Mann–Whitney U test of `x` against `y`.
pub fn mann_whitney(x: &[f64], y: &[f64]) -> Result<MannWhitney, StatsError> {
    if x.is_empty() || y.is_empty() {
        return Err(StatsError::Empty);
    }
    if x.iter().chain(y).any(|v| v.is_nan()) {
        return Err(StatsError::NotANumber);
    }
    let (n1, n2) = (x.len(), y.len());
    let all: Vec<f64> = x.iter().chain(y).copied().collect();
    let (ranks, ties) = ranks(&all);
    let rank_sum: f64 = ranks[..n1].iter().sum();
    let product = (n1 * n2) as f64;
    let u1 = rank_sum - (n1 * (n1 + 1)) as f64 / 2.0;
    let u_big = u1.max(product - u1);
    let effect = 2.0 * u1 / product - 1.0;
    let (p, method) = if (n1 <= 8 || n2 <= 8) && ties == 0.0 {
        // Without ties U is a whole number.
        let tail = exact_upper_tail(n1.min(n2), n1.max(n2), u_big.round() as usize);
        ((2.0 * tail).min(1.0), Method::Exact)
    } else {
        let n = (n1 + n2) as f64;
        let mean = product / 2.0;
        let variance = product / 12.0 * ((n + 1.0) - ties / (n * (n - 1.0)));
        let p = if variance <= 0.0 {
            // Every value equal: no evidence either way.
            1.0
        } else {
            let z = (u_big - mean - 0.5) / variance.sqrt();
            let normal = Normal::standard();
            (2.0 * normal.sf(z)).min(1.0)
        };
        (p, Method::Asymptotic)
    };
    Ok(MannWhitney {
        u: u1,
        p,
        method,
        effect,
    })
}

/// Holm's step-down adjustment of a family of p-values (Holm 1979), in
/// their order: the k-th smallest of m is multiplied by m − k + 1, the
/// results made non-decreasing in that order and capped at 1. It holds the
/// chance of any false rejection in the family at the level.
pub fn holm(p: &[f64]) -> Vec<f64> {
    let m = p.len();
    let mut order: Vec<usize> = (0..m).collect();
    order.sort_by(|&a, &b| p[a].total_cmp(&p[b]));
    let mut adjusted = vec![0.0; m];
    let mut running = 0.0f64;
    for (k, &i) in order.iter().enumerate() {
        running = running.max(((m - k) as f64 * p[i]).min(1.0));
        adjusted[i] = running;
    }
    adjusted
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() < 1e-9 * b.abs().max(1.0)
    }

    #[test]
    fn exact_p_by_hand() {
        // x entirely below y: U = 0; of the C(6, 3) = 20 equally likely
        // arrangements one gives U ≤ 0 and one U ≥ 9, so p = 2/20.
        let r = mann_whitney(&[1.0, 2.0, 3.0], &[4.0, 5.0, 6.0]).unwrap();
        assert_eq!((r.u, r.method), (0.0, Method::Exact));
        assert!(close(r.p, 0.1));
        assert_eq!(r.effect, -1.0);
        // One swap: U = 1; arrangements with U ≤ 1: 2 of 20, p = 4/20.
        let r = mann_whitney(&[1.0, 2.0, 4.0], &[3.0, 5.0, 6.0]).unwrap();
        assert_eq!(r.u, 1.0);
        assert!(close(r.p, 0.2));
        // Sizes 5 and 6 (SciPy gives 0.05194805194805195: 2·10/462·… ).
        let r = mann_whitney(&[0.1, 0.4, 0.2, 0.9, 0.3], &[0.5, 0.6, 0.7, 0.8, 1.0, 1.1]).unwrap();
        assert_eq!(r.u, 4.0);
        assert!(close(r.p, 0.05194805194805195), "{}", r.p);
    }

    #[test]
    fn ties_use_the_corrected_normal_approximation() {
        // x = 1 2 2 3, y = 2 3 4 5. Ranks: 1 → 1; 2, 2, 2 → 3; 3, 3 → 5.5;
        // 4 → 7; 5 → 8. R1 = 1 + 3 + 3 + 5.5 = 12.5, U1 = 12.5 − 10 = 2.5.
        // Ties Σ(t³ − t) = 24 + 6 = 30; σ² = 16/12 · (9 − 30/56) = 11.2857;
        // z = (13.5 − 8 − 0.5)/3.3594 = 1.4884; p = 2·(1 − Φ(z)) = 0.13666.
        let r = mann_whitney(&[1.0, 2.0, 2.0, 3.0], &[2.0, 3.0, 4.0, 5.0]).unwrap();
        assert_eq!((r.u, r.method), (2.5, Method::Asymptotic));
        assert!(close(r.p, 0.1366582477381475), "{}", r.p);
        // Larger, with ties (SciPy: U = 21.5, p = 0.019254406332042815).
        let x = [0.0, 0.0, 0.0, 1.0, 1.0, 2.0, 3.0, 3.0, 4.0, 5.0];
        let y = [1.0, 2.0, 2.0, 3.0, 4.0, 4.0, 5.0, 6.0, 6.0, 7.0, 8.0];
        let r = mann_whitney(&x, &y).unwrap();
        assert_eq!(r.u, 21.5);
        assert!(close(r.p, 0.019254406332042815), "{}", r.p);
        // All values equal: p = 1.
        let r = mann_whitney(&[5.0; 3], &[5.0; 3]).unwrap();
        assert_eq!((r.u, r.p), (4.5, 1.0));
    }

    #[test]
    fn large_samples_without_ties_are_asymptotic() {
        // n1 = 9, n2 = 10 (SciPy: U = 16, p = 0.019964453305216043).
        let x = [1.5, 2.5, 3.5, 4.5, 5.5, 6.5, 7.5, 8.5, 9.5];
        let y = [3.0, 4.0, 8.0, 9.0, 10.0, 11.0, 12.0, 13.0, 14.0, 15.0];
        let r = mann_whitney(&x, &y).unwrap();
        assert_eq!((r.u, r.method), (16.0, Method::Asymptotic));
        assert!(close(r.p, 0.019964453305216043), "{}", r.p);
        // 9 against 8 without ties is exact (SciPy: p = 0.9625668449197862).
        let x = [1.0, 3.0, 5.0, 7.0, 9.0, 11.0, 13.0, 15.0, 17.0];
        let y = [2.0, 4.0, 6.0, 8.0, 10.0, 12.0, 14.0, 20.0];
        let r = mann_whitney(&x, &y).unwrap();
        assert_eq!((r.u, r.method), (35.0, Method::Exact));
        assert!(close(r.p, 0.9625668449197862), "{}", r.p);
    }

    #[test]
    fn u_of_both_orders_add_up_and_p_is_symmetric() {
        let x = [0.3, 1.2, 0.7, 2.2, 0.1, 0.9, 1.5, 0.4, 0.8, 1.1, 0.2, 2.0];
        let y = [0.5, 0.6, 1.9, 2.5, 3.1, 1.4, 2.8, 1.0, 2.6, 1.7, 3.3, 2.9];
        let a = mann_whitney(&x, &y).unwrap();
        let b = mann_whitney(&y, &x).unwrap();
        assert_eq!(a.u + b.u, 144.0);
        assert!(close(a.p, b.p));
        assert!(close(a.effect, -b.effect));
    }

    #[test]
    fn bad_samples_are_named() {
        assert_eq!(mann_whitney(&[], &[1.0]), Err(StatsError::Empty));
        assert_eq!(
            mann_whitney(&[f64::NAN], &[1.0]),
            Err(StatsError::NotANumber)
        );
    }

    /// Worked by hand: p = 0.01, 0.04, 0.03, 0.005 (m = 4) in order of size
    /// 0.005·4 = 0.02, 0.01·3 = 0.03, 0.03·2 = 0.06, 0.04·1 = 0.04 → 0.06
    /// (never below the one before).
    #[test]
    fn holm_adjusts_as_worked_by_hand() {
        let got = holm(&[0.01, 0.04, 0.03, 0.005]);
        let want = [0.03, 0.06, 0.06, 0.02];
        for (g, w) in got.iter().zip(want) {
            assert!((g - w).abs() < 1e-12, "{got:?}");
        }
        assert_eq!(holm(&[0.6, 0.9]), vec![1.0, 1.0]);
        assert!(holm(&[]).is_empty());
    }
}
