//! Agreement between two signals: RMSE, largest error, Pearson correlation.

/// How closely `replayed` follows `reference` over the rows compared.
#[derive(Debug, Clone, PartialEq)]
pub struct Agreement {
    pub rows: usize,
    pub rmse: f64,
    pub max_abs_error: f64,
    /// `None` when either signal is constant over the rows.
    pub correlation: Option<f64>,
}

/// Compares the rows `rows` of two signals; `error` turns a pair into a difference (e.g.
/// wrapped for angles).
pub fn agreement(
    replayed: &[f32],
    reference: &[f32],
    rows: impl Iterator<Item = usize>,
    error: impl Fn(f32, f32) -> f32,
) -> Option<Agreement> {
    let (mut n, mut sum_sq, mut max_abs) = (0usize, 0.0_f64, 0.0_f64);
    let (mut sx, mut sy, mut sxx, mut syy, mut sxy) = (0.0_f64, 0.0, 0.0, 0.0, 0.0);
    for k in rows {
        let e = f64::from(error(replayed[k], reference[k]));
        n += 1;
        sum_sq += e * e;
        max_abs = max_abs.max(e.abs());
        let (x, y) = (f64::from(replayed[k]), f64::from(reference[k]));
        sx += x;
        sy += y;
        sxx += x * x;
        syy += y * y;
        sxy += x * y;
    }
    if n == 0 {
        return None;
    }
    let nf = n as f64;
    let cov = sxy - sx * sy / nf;
    let (vx, vy) = (sxx - sx * sx / nf, syy - sy * sy / nf);
    let correlation = (vx > 1e-12 && vy > 1e-12).then(|| cov / (vx * vy).sqrt());
    Some(Agreement { rows: n, rmse: (sum_sq / nf).sqrt(), max_abs_error: max_abs, correlation })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hand_computed_agreement() {
        let replayed = [1.0, 2.0, 3.0, 4.0];
        let reference = [1.0, 2.0, 3.0, 6.0];
        let a = agreement(&replayed, &reference, 0..4, |a, b| a - b).unwrap();
        assert_eq!(a.rows, 4);
        assert!((a.rmse - 1.0).abs() < 1e-12); // sqrt(4/4)
        assert_eq!(a.max_abs_error, 2.0);
        // Pearson of [1,2,3,4] and [1,2,3,6]: Sxy / sqrt(Sxx·Syy) = 8 / sqrt(5 · 14).
        assert!((a.correlation.unwrap() - 8.0 / 70.0_f64.sqrt()).abs() < 1e-12);
        let constant = agreement(&[1.0, 1.0], &[1.0, 2.0], 0..2, |a, b| a - b).unwrap();
        assert_eq!(constant.correlation, None);
        assert!(agreement(&replayed, &reference, 0..0, |a, b| a - b).is_none());
    }
}
