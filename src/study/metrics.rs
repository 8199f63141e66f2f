//! Error metrics between trajectories, and fitted convergence orders.

/// Euclidean distance of each node between two flat position vectors, m.
pub fn node_errors<'a>(a: &'a [f64], b: &'a [f64]) -> impl Iterator<Item = f64> + 'a {
    a.chunks_exact(3).zip(b.chunks_exact(3)).map(|(p, q)| {
        ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2)).sqrt()
    })
}

/// The three errors of a run against its reference, all in metres.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Errors {
    /// largest node distance at the final frame
    pub final_time: f64,
    /// root mean square node distance over all saved frames
    pub l2: f64,
    /// largest node distance over all saved frames
    pub linf: f64,
}

impl Errors {
    /// All NaN: a failed run keeps its row.
    pub const FAILED: Errors = Errors {
        final_time: f64::NAN,
        l2: f64::NAN,
        linf: f64::NAN,
    };

    /// Errors of `frames` against `reference` (same number of frames and nodes). A missing or
    /// non-finite frame makes every metric NaN.
    ///
    /// ```
    /// use optistep::study::metrics::Errors;
    /// let reference = vec![vec![0.0; 6], vec![1.0, 0.0, 0.0, 0.0, 0.0, 0.0]];
    /// let run = vec![vec![0.0, 0.0, 0.0, 0.0, 3.0, 4.0], vec![1.0; 6]];
    /// let e = Errors::between(&run, &reference);
    /// assert_eq!(e.final_time, 3f64.sqrt()); // node 1 of the last frame
    /// assert_eq!(e.linf, 5.0);
    /// ```
    pub fn between(frames: &[Vec<f64>], reference: &[Vec<f64>]) -> Errors {
        if frames.len() != reference.len() || frames.is_empty() {
            return Errors::FAILED;
        }
        let (mut sum, mut count, mut linf) = (0.0, 0usize, 0.0f64);
        for (f, r) in frames.iter().zip(reference) {
            if f.len() != r.len() || f.iter().any(|v| !v.is_finite()) {
                return Errors::FAILED;
            }
            for e in node_errors(f, r) {
                sum += e * e;
                count += 1;
                linf = linf.max(e);
            }
        }
        let last = frames.len() - 1;
        let final_time = node_errors(&frames[last], &reference[last]).fold(0.0, f64::max);
        Errors {
            final_time,
            l2: (sum / count.max(1) as f64).sqrt(),
            linf,
        }
    }
}

/// Least-squares slope of `log y` against `log x` over the points where both are finite and
/// positive; `None` with fewer than two such points or no spread in `x`.
///
/// ```
/// use optistep::study::metrics::fitted_slope;
/// let h = [0.1, 0.05, 0.025];
/// let e: Vec<f64> = h.iter().map(|h| 3.0 * h * h).collect();
/// assert!((fitted_slope(&h, &e).unwrap() - 2.0).abs() < 1e-12);
/// assert_eq!(fitted_slope(&[0.1, 0.05], &[f64::NAN, 1.0]), None);
/// ```
pub fn fitted_slope(x: &[f64], y: &[f64]) -> Option<f64> {
    let pts: Vec<(f64, f64)> = x
        .iter()
        .zip(y)
        .filter(|(a, b)| a.is_finite() && b.is_finite() && **a > 0.0 && **b > 0.0)
        .map(|(a, b)| (a.ln(), b.ln()))
        .collect();
    if pts.len() < 2 {
        return None;
    }
    let n = pts.len() as f64;
    let mx = pts.iter().map(|p| p.0).sum::<f64>() / n;
    let my = pts.iter().map(|p| p.1).sum::<f64>() / n;
    let sxx: f64 = pts.iter().map(|p| (p.0 - mx).powi(2)).sum();
    let sxy: f64 = pts.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    (sxx > 0.0).then(|| sxy / sxx)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn slope_ignores_failed_points() {
        let h = [0.1, 0.05, 0.025, 0.0125];
        let e = [f64::NAN, 0.05, 0.025, 0.0125];
        assert!((fitted_slope(&h, &e).unwrap() - 1.0).abs() < 1e-12);
        let e = [1.0, 0.0, -1.0, f64::INFINITY];
        assert_eq!(fitted_slope(&h, &e), None);
        assert_eq!(fitted_slope(&[1.0, 1.0], &[1.0, 2.0]), None);
    }

    #[test]
    fn non_finite_or_mismatched_frames_give_nan() {
        let r = vec![vec![0.0; 3]];
        assert!(Errors::between(&[vec![f64::NAN, 0.0, 0.0]], &r).l2.is_nan());
        assert!(Errors::between(&[], &r).linf.is_nan());
        assert!(Errors::between(&[vec![0.0; 3], vec![0.0; 3]], &r)
            .final_time
            .is_nan());
        let e = Errors::between(&[vec![3.0, 4.0, 0.0]], &r);
        assert_eq!((e.final_time, e.l2, e.linf), (5.0, 5.0, 5.0));
    }
}
