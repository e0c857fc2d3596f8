//! Power laws y = A·x^b fitted by least squares on ln y against ln x: the form of the paper's
//! evacuation-time scalings T_evac ∝ (d/D)^0.827 and T_evac ∝ Ca^−0.108 (paper.tex,
//! "Dynamics of the particle passage"; SPEC.md §6).

/// A fitted power law y = A·x^b.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PowerLaw {
    /// b: the exponent (the slope on log–log axes).
    pub exponent: f64,
    /// A: the prefactor, y at x = 1.
    pub prefactor: f64,
    /// Coefficient of determination of the log–log line, 1 − SS_res/SS_tot; `None` for two
    /// distinct x (the line goes through both points, so it says nothing) or when every ln y is
    /// the same.
    pub r_squared: Option<f64>,
    /// Number of points fitted.
    pub points: usize,
    /// Number of distinct x among them.
    pub distinct_x: usize,
}

impl PowerLaw {
    /// y of the law at `x`.
    pub fn at(&self, x: f64) -> f64 {
        self.prefactor * x.powf(self.exponent)
    }
}

/// Least-squares fit of ln y = ln A + b·ln x over `points` (x, y).
///
/// `None` when fewer than two distinct x remain, or when any x or y is not finite and positive
/// (a power law has no logarithm to fit there). Repeated x (several seeds at one point) are
/// fitted as separate points.
pub fn fit_power_law(points: &[(f64, f64)]) -> Option<PowerLaw> {
    if points
        .iter()
        .any(|&(x, y)| !(x.is_finite() && y.is_finite() && x > 0.0 && y > 0.0))
    {
        return None;
    }
    let logs: Vec<(f64, f64)> = points.iter().map(|&(x, y)| (x.ln(), y.ln())).collect();
    let mut xs: Vec<f64> = logs.iter().map(|p| p.0).collect();
    xs.sort_by(f64::total_cmp);
    xs.dedup_by(|a, b| (*a - *b).abs() <= 1e-12 * b.abs().max(1.0));
    let distinct_x = xs.len();
    if distinct_x < 2 {
        return None;
    }
    let n = logs.len() as f64;
    let mean_x = logs.iter().map(|p| p.0).sum::<f64>() / n;
    let mean_y = logs.iter().map(|p| p.1).sum::<f64>() / n;
    let sxx: f64 = logs.iter().map(|p| (p.0 - mean_x).powi(2)).sum();
    let sxy: f64 = logs.iter().map(|p| (p.0 - mean_x) * (p.1 - mean_y)).sum();
    let exponent = sxy / sxx;
    let intercept = mean_y - exponent * mean_x;
    let ss_tot: f64 = logs.iter().map(|p| (p.1 - mean_y).powi(2)).sum();
    let ss_res: f64 = logs
        .iter()
        .map(|p| (p.1 - intercept - exponent * p.0).powi(2))
        .sum();
    let r_squared = (distinct_x > 2 && ss_tot > 0.0).then(|| 1.0 - ss_res / ss_tot);
    Some(PowerLaw {
        exponent,
        prefactor: intercept.exp(),
        r_squared,
        points: points.len(),
        distinct_x,
    })
}

#[cfg(test)]
mod tests {
    use super::fit_power_law;

    #[test]
    fn recovers_an_exact_power_law() {
        // T = 3·10⁶ · (D/d)^−0.827: the paper's exponent on D/d.
        let points: Vec<(f64, f64)> = [1.25, 2.0, 2.25, 3.25]
            .iter()
            .map(|&x: &f64| (x, 3.0e6 * x.powf(-0.827)))
            .collect();
        let fit = fit_power_law(&points).expect("fit");
        assert!((fit.exponent + 0.827).abs() < 1e-12, "{fit:?}");
        assert!((fit.prefactor / 3.0e6 - 1.0).abs() < 1e-12, "{fit:?}");
        assert!((fit.r_squared.expect("r²") - 1.0).abs() < 1e-12);
        assert_eq!((fit.points, fit.distinct_x), (4, 4));
        assert!((fit.at(2.0) / points[1].1 - 1.0).abs() < 1e-12);
    }

    #[test]
    fn two_points_give_the_slope_between_them_and_no_r_squared() {
        // The two Ca = 0.1 points of this project would fit this way: slope ln(y₂/y₁)/ln(x₂/x₁).
        let fit = fit_power_law(&[(2.25, 1.4e6), (3.25, 1.0e6)]).expect("fit");
        let slope = (1.0e6f64 / 1.4e6).ln() / (3.25f64 / 2.25).ln();
        assert!((fit.exponent - slope).abs() < 1e-12);
        assert_eq!(fit.r_squared, None);
    }

    #[test]
    fn seeds_at_one_point_are_averaged_in_log_space() {
        // Two seeds at x = 1 (y = 1 and 4: geometric mean 2) and one at x = 2 (y = 8): the line
        // through (ln 1, ln 2) and (ln 2, ln 8) has slope ln 4 / ln 2 = 2, prefactor 2.
        let fit = fit_power_law(&[(1.0, 1.0), (1.0, 4.0), (2.0, 8.0)]).expect("fit");
        assert!((fit.exponent - 2.0).abs() < 1e-12, "{fit:?}");
        assert!((fit.prefactor - 2.0).abs() < 1e-12, "{fit:?}");
        assert_eq!((fit.points, fit.distinct_x), (3, 2));
        assert_eq!(fit.r_squared, None);
    }

    #[test]
    fn noisy_points_fit_with_r_squared_below_one() {
        // y = x² with ±10 % alternating noise: the slope stays near 2, r² < 1.
        let points: Vec<(f64, f64)> = (1..=6)
            .map(|i| {
                let x = i as f64;
                (x, x * x * if i % 2 == 0 { 1.1 } else { 0.9 })
            })
            .collect();
        let fit = fit_power_law(&points).expect("fit");
        assert!((fit.exponent - 2.0).abs() < 0.1, "{fit:?}");
        let r2 = fit.r_squared.expect("r²");
        assert!(r2 < 1.0 && r2 > 0.98, "{r2}");
    }

    #[test]
    fn refuses_what_has_no_power_law() {
        assert_eq!(fit_power_law(&[]), None);
        assert_eq!(fit_power_law(&[(2.0, 5.0)]), None);
        // One distinct x, however many points.
        assert_eq!(fit_power_law(&[(2.0, 5.0), (2.0, 6.0)]), None);
        assert_eq!(fit_power_law(&[(0.0, 5.0), (2.0, 6.0)]), None);
        assert_eq!(fit_power_law(&[(1.0, -5.0), (2.0, 6.0)]), None);
        assert_eq!(fit_power_law(&[(1.0, f64::NAN), (2.0, 6.0)]), None);
    }
}
