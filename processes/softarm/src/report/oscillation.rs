//! The strongest oscillation of one tip error component over a window: its frequency and
//! amplitude, from the discrete Fourier transform of the error with its mean and trend
//! removed.

use softarm::sim::TickRecord;

/// An oscillation of a tip error component.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Oscillation {
    /// Frequency of the strongest component, Hz.
    pub frequency_hz: f64,
    /// Its amplitude, m.
    pub amplitude_m: f64,
    /// Peak-to-peak of the detrended error over the window, m.
    pub peak_to_peak_m: f64,
    /// Length of the window analysed, s.
    pub window_s: f64,
}

/// Lowest and highest frequency looked at, Hz, and the step, Hz.
const BAND_HZ: (f64, f64, f64) = (0.5, 50.0, 0.05);

/// The strongest oscillation of the error component `axis` (true - desired) in the ticks
/// within `window` (s), or None with fewer than 1 s or 200 ticks of finite samples there.
///
/// The error's least-squares line is removed first; then for each frequency f of
/// [`BAND_HZ`] the amplitude `2 |sum_k e_k exp(-2 pi i f t_k)| / N` is computed (exact for a
/// sine of f over whole periods, with irregular tick times allowed), and the largest wins.
pub fn strongest(ticks: &[TickRecord], axis: usize, window: (f64, f64)) -> Option<Oscillation> {
    let pts: Vec<(f64, f64)> = ticks
        .iter()
        .filter(|t| t.t_s >= window.0 - 1e-9 && t.t_s <= window.1 + 1e-9)
        .map(|t| (t.t_s, t.tip_m[axis] - t.desired_m[axis]))
        .filter(|p| p.0.is_finite() && p.1.is_finite())
        .collect();
    let n = pts.len();
    let span = pts.last()?.0 - pts.first()?.0;
    if n < 200 || span < 1.0 {
        return None;
    }
    let detrended = detrend(&pts);
    let (lo, hi) = detrended
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| {
            (lo.min(p.1), hi.max(p.1))
        });
    let (f_lo, f_hi, step) = BAND_HZ;
    let steps = ((f_hi - f_lo) / step).round() as usize;
    let (frequency_hz, amplitude_m) = (0..=steps)
        .map(|k| {
            let f = f_lo + step * k as f64;
            (f, amplitude(&detrended, f))
        })
        .max_by(|a, b| a.1.total_cmp(&b.1))?;
    Some(Oscillation {
        frequency_hz,
        amplitude_m,
        peak_to_peak_m: hi - lo,
        window_s: span,
    })
}

/// `pts` less their least-squares line.
fn detrend(pts: &[(f64, f64)]) -> Vec<(f64, f64)> {
    let n = pts.len() as f64;
    let (mt, me) = pts
        .iter()
        .fold((0.0, 0.0), |(a, b), p| (a + p.0 / n, b + p.1 / n));
    let (sxy, sxx) = pts.iter().fold((0.0, 0.0), |(a, b), p| {
        (a + (p.0 - mt) * (p.1 - me), b + (p.0 - mt).powi(2))
    });
    let slope = if sxx > 0.0 { sxy / sxx } else { 0.0 };
    pts.iter()
        .map(|p| (p.0, p.1 - me - slope * (p.0 - mt)))
        .collect()
}

/// The amplitude of the component of frequency `f` (Hz) in `pts`.
fn amplitude(pts: &[(f64, f64)], f: f64) -> f64 {
    let w = 2.0 * std::f64::consts::PI * f;
    let (re, im) = pts.iter().fold((0.0, 0.0), |(re, im), (t, e)| {
        (re + e * (w * t).cos(), im - e * (w * t).sin())
    });
    2.0 * re.hypot(im) / pts.len() as f64
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ticks(f: impl Fn(f64) -> f64) -> Vec<TickRecord> {
        (0..=4000)
            .map(|k| {
                let t = k as f64 * 1e-3;
                TickRecord {
                    t_s: t,
                    desired_m: [0.0, 0.01, 0.5],
                    tip_m: [0.0, 0.01 + f(t), 0.5],
                    estimate_m: [0.0; 3],
                    command_pa: [0.0; 6],
                    feedforward_pa: [0.0; 6],
                    chamber_pa: [0.0; 6],
                    q_plant: vec![],
                    saturated: false,
                    contact: false,
                    contact_force_n: [0.0; 3],
                }
            })
            .collect()
    }

    /// A 5.2 Hz, 1 mm sine on a drift is found at its frequency and amplitude.
    #[test]
    fn a_sine_on_a_drift_is_found() {
        let w = 2.0 * std::f64::consts::PI * 5.2;
        let t = ticks(|t| 1e-3 * (w * t).sin() + 2e-4 * t);
        let o = strongest(&t, 1, (0.0, 4.0)).expect("oscillation");
        assert!((o.frequency_hz - 5.2).abs() < 0.051, "{o:?}");
        assert!((o.amplitude_m - 1e-3).abs() < 5e-5, "{o:?}");
        // The fitted line takes a little of the sine: peak-to-peak within 5 %.
        assert!((o.peak_to_peak_m - 2e-3).abs() < 1e-4, "{o:?}");
    }

    #[test]
    fn short_windows_are_not_analysed() {
        let t = ticks(|_| 0.0);
        assert!(strongest(&t, 1, (0.0, 0.5)).is_none());
        assert!(strongest(&t[..100], 1, (0.0, 4.0)).is_none());
    }
}
