//! One solver against a reference on the seeds both completed (docs/spec.md §5: common random
//! numbers make the seeds pairs): how often it was better per metric, and an exact two-sided sign
//! test on it.

use std::cmp::Ordering;

use crate::score::{Metric, SeedOutcome, SeedScore};

/// One solver against a reference solver on one metric.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PairedComparison {
    /// Seeds that both solvers completed.
    pub common: usize,
    /// Seeds where the solver did better than the reference.
    pub better: usize,
    /// Seeds where it did worse; the others tie.
    pub worse: usize,
    /// Exact two-sided sign test on the untied pairs; `None` if every pair ties.
    pub p_value: Option<f64>,
}

impl PairedComparison {
    /// `solver` against `reference`, their seeds paired by index; a value that does not compare
    /// (NaN) is a tie.
    pub fn of(solver: &[SeedScore], reference: &[SeedScore], metric: Metric) -> Self {
        let completed = |s: &SeedScore| match &s.outcome {
            SeedOutcome::Completed(m) => metric.value(m),
            SeedOutcome::Failed(_) => None,
        };
        let (mut common, mut better, mut worse) = (0, 0, 0);
        for (s, r) in solver.iter().zip(reference) {
            debug_assert_eq!(s.seed, r.seed);
            let (Some(s), Some(r)) = (completed(s), completed(r)) else {
                continue;
            };
            common += 1;
            let order = s.partial_cmp(&r).unwrap_or(Ordering::Equal);
            let order = if metric.higher_is_better() {
                order
            } else {
                order.reverse()
            };
            match order {
                Ordering::Greater => better += 1,
                Ordering::Less => worse += 1,
                Ordering::Equal => {}
            }
        }
        Self {
            common,
            better,
            worse,
            p_value: sign_test(better, worse),
        }
    }
}

impl PairedComparison {
    /// `better–worse of common, p = …`, as the tables and summaries print it.
    pub fn markdown(&self) -> String {
        format!(
            "{}–{} of {}, p = {}",
            self.better,
            self.worse,
            self.common,
            p_value(self.p_value)
        )
    }
}

/// `p` with three decimals, or two significant digits below 1e-3; "–" when every pair tied.
pub fn p_value(p: Option<f64>) -> String {
    match p {
        None => "–".to_owned(),
        Some(p) if p >= 1e-3 => format!("{p:.3}"),
        Some(p) => format!("{p:.1e}"),
    }
}

/// Two-sided exact sign test: `min(1, 2 P(X ≤ min(k, n − k)))` for `X ~ Binomial(n, 1/2)`, with
/// `n = better + worse` (ties dropped). Summed in log space, as `2⁻ⁿ` underflows past n = 1074.
pub fn sign_test(better: usize, worse: usize) -> Option<f64> {
    let n = better + worse;
    if n == 0 {
        return None;
    }
    let tail = better.min(worse);
    // ln C(n, i) built up from ln C(n, 0) = 0.
    let mut ln_choose = 0.0;
    let mut ln_terms = Vec::with_capacity(tail + 1);
    for i in 0..=tail {
        if i > 0 {
            ln_choose += ((n - i + 1) as f64).ln() - (i as f64).ln();
        }
        ln_terms.push(ln_choose - n as f64 * std::f64::consts::LN_2);
    }
    let largest = ln_terms.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let sum: f64 = ln_terms.iter().map(|t| (t - largest).exp()).sum();
    Some((2.0 * (largest + sum.ln()).exp()).min(1.0))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn p_values_print_with_three_decimals_or_two_digits() {
        assert_eq!(p_value(Some(1.234e-9)), "1.2e-9");
        assert_eq!(p_value(Some(0.04567)), "0.046");
        assert_eq!(p_value(None), "–");
    }

    #[test]
    fn sign_test_matches_hand_computed_binomial_tails() {
        // n = 10, k = 2: 2 (1 + 10 + 45) / 1024.
        assert!((sign_test(2, 8).unwrap() - 112.0 / 1024.0).abs() < 1e-15);
        assert!((sign_test(8, 2).unwrap() - 112.0 / 1024.0).abs() < 1e-15);
        assert_eq!(sign_test(5, 5), Some(1.0));
        assert_eq!(sign_test(0, 0), None);
        // n = 20, k = 0: 2 / 2^20.
        assert!((sign_test(20, 0).unwrap() - 2f64.powi(-19)).abs() < 1e-20);
        // Far past the underflow of 2^-n.
        let p = sign_test(1000, 1000).unwrap();
        assert!((0.9..=1.0).contains(&p), "{p}");
        assert!(sign_test(1500, 0).unwrap() == 0.0 || sign_test(1500, 0).unwrap() < 1e-300);
    }
}
