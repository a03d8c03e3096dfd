//! Means and 95% intervals across seeds: Student's t, since a sweep has few
//! seeds (with 3 seeds the half-width is 4.30 standard errors, not 1.96).

/// The two-sided 95% quantile `t_{0.975}` of Student's t with `df` degrees of
/// freedom: the standard table for 1..=30, the Cornish-Fisher expansion
/// (within 1e-4 of the exact value) beyond.
pub fn t975(df: usize) -> f64 {
    const TABLE: [f64; 30] = [
        12.7062, 4.3027, 3.1824, 2.7764, 2.5706, 2.4469, 2.3646, 2.3060, 2.2622, 2.2281, 2.2010,
        2.1788, 2.1604, 2.1448, 2.1314, 2.1199, 2.1098, 2.1009, 2.0930, 2.0860, 2.0796, 2.0739,
        2.0687, 2.0639, 2.0595, 2.0555, 2.0518, 2.0484, 2.0452, 2.0423,
    ];
    assert!(df > 0, "Student's t needs at least one degree of freedom");
    if df <= TABLE.len() {
        return TABLE[df - 1];
    }
    let (z, n) = (1.959_963_985f64, df as f64);
    z + (z.powi(3) + z) / (4.0 * n)
        + (5.0 * z.powi(5) + 16.0 * z.powi(3) + 3.0 * z) / (96.0 * n * n)
}

/// A mean across seeds with its 95% t interval.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SeedStat {
    /// The mean.
    pub mean: f64,
    /// Half-width of the 95% interval; `None` with a single value.
    pub half_width: Option<f64>,
    /// Number of values (seeds).
    pub n: usize,
}

impl SeedStat {
    /// The mean and t interval of `values`; `None` when there are none.
    pub fn of(values: &[f64]) -> Option<SeedStat> {
        let n = values.len();
        if n == 0 {
            return None;
        }
        let mean = values.iter().sum::<f64>() / n as f64;
        let half_width = (n > 1).then(|| {
            let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
            t975(n - 1) * (var / n as f64).sqrt()
        });
        Some(SeedStat { mean, half_width, n })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn intervals_match_hand_computed_values() {
        // 0.02, 0.03, 0.04: mean 0.03, sd 0.01, se 0.01 / sqrt(3) = 0.005774, t(2) = 4.3027.
        let s = SeedStat::of(&[0.02, 0.03, 0.04]).unwrap();
        assert!((s.mean - 0.03).abs() < 1e-12);
        assert!((s.half_width.unwrap() - 4.3027 * 0.01 / 3f64.sqrt()).abs() < 1e-12);
        assert_eq!(s.n, 3);
        // Two values 1 and 3: sd sqrt(2), se 1, t(1) = 12.7062.
        assert!((SeedStat::of(&[1.0, 3.0]).unwrap().half_width.unwrap() - 12.7062).abs() < 1e-9);
        assert_eq!(SeedStat::of(&[0.5]).unwrap(), SeedStat { mean: 0.5, half_width: None, n: 1 });
        assert!(SeedStat::of(&[]).is_none());
    }

    #[test]
    fn the_expansion_continues_the_table() {
        // Exact values: t(31) = 2.0395, t(40) = 2.0211, t(120) = 1.9799.
        for (df, exact) in [(31, 2.0395), (40, 2.0211), (120, 1.9799)] {
            assert!((t975(df) - exact).abs() < 2e-4, "t({df}) = {}", t975(df));
        }
        assert!((t975(30) - 2.0423).abs() < 1e-9);
        assert!(t975(100_000) > 1.9599 && t975(100_000) < 1.9601);
    }
}
