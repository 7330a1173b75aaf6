//! Small DSP kernels the wim stages need (moving averages, their difference, parabolic peak
//! refinement, cross-correlation lag, qualified maxima, Savitzky–Golay second derivative).
//!
//! The `signal` room owns the crate's DSP; these private kernels exist only because its first part
//! had not landed when the engine was written, and they are meant to be replaced by `crate::signal`
//! calls (same semantics) once it does.

/// Centred moving average of odd width `w` (the window shrinks at the edges).
pub fn moving_average(x: &[f64], w: usize) -> Vec<f64> {
    let n = x.len();
    let h = w / 2;
    let mut c = Vec::with_capacity(n + 1);
    c.push(0.0);
    for v in x {
        c.push(c.last().unwrap() + v);
    }
    (0..n)
        .map(|i| {
            let a = i.saturating_sub(h);
            let b = (i + h + 1).min(n);
            (c[b] - c[a]) / (b - a) as f64
        })
        .collect()
}

/// Difference of two centred moving averages (short − long): a band-pass that keeps sharp peaks.
pub fn dma(x: &[f64], short: usize, long: usize) -> Vec<f64> {
    let a = moving_average(x, short);
    let b = moving_average(x, long);
    a.iter().zip(&b).map(|(p, q)| p - q).collect()
}

/// Offset (−0.5..0.5) of the vertex of the parabola through (−1, a), (0, b), (1, c).
#[inline]
pub fn parabolic_offset(a: f64, b: f64, c: f64) -> f64 {
    let d = a - 2.0 * b + c;
    if d.abs() < 1e-300 {
        0.0
    } else {
        (0.5 * (a - c) / d).clamp(-0.5, 0.5)
    }
}

/// Lag (samples, fractional) maximising Σ a[i]·b[i + lag] over `lo..=hi`.
pub fn xcorr_lag(a: &[f64], b: &[f64], lo: usize, hi: usize) -> Option<f64> {
    let n = a.len().min(b.len());
    if lo >= hi || hi + 2 >= n {
        return None;
    }
    let r = |lag: usize| -> f64 { (0..n - lag).map(|i| a[i] * b[i + lag]).sum() };
    let lo = lo.max(1);
    let vals: Vec<f64> = (lo - 1..=hi + 1).map(r).collect();
    let (k, _) = vals[1..vals.len() - 1]
        .iter()
        .enumerate()
        .max_by(|x, y| x.1.total_cmp(y.1))?;
    let k = k + 1;
    Some((lo - 1 + k) as f64 + parabolic_offset(vals[k - 1], vals[k], vals[k + 1]))
}

/// A qualified maximum: fractional position and height.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Peak {
    pub pos: f64,
    pub height: f64,
}

/// Local maxima above `threshold`, at least `min_sep` samples apart, and separated from their
/// neighbour by a dip below `dip` × the lower of the two (otherwise the lower one is dropped).
pub fn qualified_peaks(x: &[f64], threshold: f64, min_sep: f64, dip: f64) -> Vec<Peak> {
    let mut out: Vec<(usize, Peak)> = Vec::new();
    for i in 1..x.len().saturating_sub(1) {
        if x[i] > threshold && x[i] >= x[i - 1] && x[i] > x[i + 1] {
            let p = Peak {
                pos: i as f64 + parabolic_offset(x[i - 1], x[i], x[i + 1]),
                height: x[i],
            };
            if let Some(&(j, last)) = out.last() {
                let valley = x[j..=i].iter().copied().fold(f64::INFINITY, f64::min);
                let low = last.height.min(p.height);
                if p.pos - last.pos < min_sep || valley > dip * low {
                    if p.height > last.height {
                        *out.last_mut().unwrap() = (i, p);
                    }
                    continue;
                }
            }
            out.push((i, p));
        }
    }
    out.into_iter().map(|(_, p)| p).collect()
}

/// Savitzky–Golay second derivative (quadratic fit over an odd window of `w` samples), per
/// sample² (multiply by fs² for per s²). Within w/2 of the ends the value is 0.
pub fn sg_second_derivative(x: &[f64], w: usize) -> Vec<f64> {
    let coef = sg2_coefficients(w);
    let m = w / 2;
    let n = x.len();
    let mut out = vec![0.0; n];
    if n < w {
        return out;
    }
    for i in m..n - m {
        out[i] = coef.iter().enumerate().map(|(k, c)| c * x[i + k - m]).sum();
    }
    out
}

/// Coefficients of the quadratic SG second derivative: 2·(k² − k̄²)/Σ(k² − k̄²)².
pub fn sg2_coefficients(w: usize) -> Vec<f64> {
    let m = (w / 2) as f64;
    let ks: Vec<f64> = (0..w).map(|k| k as f64 - m).collect();
    let mean2 = ks.iter().map(|k| k * k).sum::<f64>() / w as f64;
    let den: f64 = ks.iter().map(|k| (k * k - mean2).powi(2)).sum();
    ks.iter().map(|k| 2.0 * (k * k - mean2) / den).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sg2_is_exact_on_a_quadratic_and_matches_the_5_point_table() {
        // Savitzky & Golay (1964) 5-point quadratic second derivative: (2, −1, −2, −1, 2)/7.
        let c = sg2_coefficients(5);
        for (a, b) in c.iter().zip([2.0, -1.0, -2.0, -1.0, 2.0]) {
            assert!((a - b / 7.0).abs() < 1e-12);
        }
        let x: Vec<f64> = (0..50)
            .map(|i| 3.0 * (i as f64).powi(2) - 2.0 * i as f64 + 1.0)
            .collect();
        let d = sg_second_derivative(&x, 11);
        assert!((d[20] - 6.0).abs() < 1e-9);
    }

    #[test]
    fn xcorr_finds_a_fractional_delay_of_a_gaussian() {
        // b is a delayed by 37.3 samples; parabolic refinement on a smooth peak is good to 0.05.
        let g = |t: f64| (-(t - 100.0).powi(2) / (2.0 * 16.0)).exp();
        let a: Vec<f64> = (0..400).map(|i| g(i as f64)).collect();
        let b: Vec<f64> = (0..400).map(|i| g(i as f64 - 37.3)).collect();
        let lag = xcorr_lag(&a, &b, 5, 200).unwrap();
        assert!((lag - 37.3).abs() < 0.05, "{lag}");
    }

    #[test]
    fn qualified_peaks_separate_a_tandem_and_drop_ripples() {
        let g = |t: f64, c: f64| (-(t - c).powi(2) / 8.0).exp();
        let x: Vec<f64> = (0..200)
            .map(|i| g(i as f64, 60.0) + g(i as f64, 80.0) + 0.3 * g(i as f64, 140.0))
            .collect();
        let p = qualified_peaks(&x, 0.2, 5.0, 0.7);
        assert_eq!(p.len(), 3);
        assert!((p[0].pos - 60.0).abs() < 0.05 && (p[1].pos - 80.0).abs() < 0.05);
        // A threshold above the small peak drops it.
        assert_eq!(qualified_peaks(&x, 0.5, 5.0, 0.7).len(), 2);
    }
}
