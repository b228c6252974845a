//! The resonance watch: moves the loop shaping's notch onto an oscillation it does not cover
//! (`[resonance_watch]` of `launch/control.toml`; shared/docs/model.md, section 9.8).
//!
//! The notch of [`super::shaping`] sits at 6 Hz, on the falling side of the rod's second
//! bending modes (4.4 Hz), and moves down with the elastic scale ([`super::elastic`]). An arm
//! whose modes are lower still (a heavier arm: the scale measures the modulus, not the mass),
//! or whose camera and valves are slower than the controller's settings, can lose its upper
//! crossover there: the loop then oscillates at the frequency where its phase reaches
//! -180 deg, below the notch, and the oscillation grows from the first hold on. Measured on
//! the robustness sweep's failing draws: 4-5 Hz, already several millimetres at the end of the
//! pre-roll; the same draws hold with the notch at 4.5-5 Hz.
//!
//! The watch band-passes the tip's error (the estimate at the tick less the setpoint; a
//! second-order band-pass at [`BAND_HZ`], quality [`BAND_Q`], per axis) and keeps the means
//! of its square `P` and of its derivative's square `D`, summed over the axes (two exponential
//! means in cascade, time constant [`AVERAGE_S`] each: one alone leaves a ripple at twice the
//! oscillation's frequency of +-7 % on `P` at 4 Hz, two 0.5 %). For a band dominated by one oscillation its amplitude is
//! `sqrt(2 P)` and its frequency `sqrt(D / P) / (2 pi)` (the mean-square frequency, Rice).
//! An oscillation above the trigger for [`SUSTAIN_S`] that has not decayed over the last
//! [`GROWTH_WINDOW_S`], at a frequency between `min_hz` and the notch's own, is one the notch
//! does not cover: the watch moves the notch to [`NOTCH_BELOW`] of it (it never moves it up,
//! nor below `min_hz`). The trigger is `trigger_m` while the setpoint holds still and
//! `moving_trigger_m` while it moves: during a move a healthy loop's tracking error has
//! content in the band of its own (the sweep's passing `swing` runs: up to 7.6 mm), while the
//! draws whose loop lost its margin in motion oscillate at 4.5-5.5 Hz above 10 mm for seconds.
//! The ringing that follows a move on a healthy arm lies above the notch (6.5-14 Hz, at most
//! 2.9 mm, measured on the sweep's passing draws).

use biquad::{Biquad, Coefficients, DirectForm2Transposed, ToHertz, Type};
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use crate::config::{RangeResult, Validator};

/// Centre of the watch's band-pass, Hz: between the loop's crossover (about 2 Hz) and the
/// rod's second bending modes (4-5 Hz) and the notch (6 Hz).
pub const BAND_HZ: f64 = 5.0;

/// Quality of the band-pass (-3 dB from about 2.5 to 9.5 Hz).
pub const BAND_Q: f64 = 0.7;

/// Time constant of each of the two cascaded means of the band's power, s: together about
/// two periods of a 5 Hz oscillation.
pub const AVERAGE_S: f64 = 0.2;

/// How long, s, an oscillation must stay above the trigger in a hold before the watch acts:
/// the ringing after a push on the nominal rod (`reach-disturbed`) stays above 2 mm at 5.9 Hz
/// for up to 1.2 s of the band's smoothed amplitude, but decays; see [`GROWTH_WINDOW_S`].
pub const SUSTAIN_S: f64 = 1.0;

/// The window, s, over which a sustained oscillation must not have decayed: its amplitude now
/// at least [`NOT_DECAYED`] of what it was this long ago (a ringing that decays is the loop
/// damping a disturbance, not a loop that has lost its margin).
pub const GROWTH_WINDOW_S: f64 = 0.5;

/// See [`GROWTH_WINDOW_S`].
pub const NOT_DECAYED: f64 = 0.9;

/// How often the amplitude is kept for the growth test, s.
const HISTORY_STEP_S: f64 = 0.05;

/// Where the watch puts the notch's centre, as a fraction of the oscillation's frequency: 10 %
/// below it the notch (`[loop_shaping]` depth 0.375, width 0.8) still takes 8.1 dB off the
/// loop's gain at the oscillation (8.5 at its centre) and adds 12 deg of phase lead there.
pub const NOTCH_BELOW: f64 = 0.9;

/// `[resonance_watch]` of `launch/control.toml`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ResonanceWatchParams {
    /// Amplitude of the band-passed tip error, m, from which an oscillation in a hold moves
    /// the notch, in (0, 0.1].
    pub trigger_m: f64,
    /// The same while the setpoint moves, m, in [`trigger_m`](Self::trigger_m), 0.1]: a
    /// healthy loop's tracking error has content in the band of its own then.
    pub moving_trigger_m: f64,
    /// Lowest frequency, Hz, the notch is moved to; slower oscillations are not the notch's
    /// to cover. In [1, 50].
    pub min_hz: f64,
}

impl ResonanceWatchParams {
    /// Checks the ranges.
    pub fn validate(&self) -> RangeResult<()> {
        let v = Validator::new("resonance_watch");
        v.within("trigger_m", self.trigger_m, 0.0, 0.1)?;
        v.require("trigger_m", self.trigger_m > 0.0, self.trigger_m, "> 0")?;
        v.within(
            "moving_trigger_m",
            self.moving_trigger_m,
            self.trigger_m,
            0.1,
        )?;
        v.within("min_hz", self.min_hz, 1.0, 50.0)?;
        Ok(())
    }
}

/// The watch (see the module docs).
#[derive(Debug, Clone)]
pub struct ResonanceWatch {
    params: ResonanceWatchParams,
    dt_s: f64,
    band: [DirectForm2Transposed<f64>; 3],
    previous: Vector3<f64>,
    /// The cascaded means of the band's power: first stage, second stage.
    power: [f64; 2],
    /// The same of its derivative's.
    derivative_power: [f64; 2],
    /// The lowest frequency the watch moved the notch to, Hz.
    moved_to_hz: Option<f64>,
    /// Ticks in a row with the amplitude above the trigger (of a hold or of a move).
    above_ticks: u64,
    /// The amplitude every [`HISTORY_STEP_S`] over the last [`GROWTH_WINDOW_S`], oldest
    /// first, and the ticks since the last entry.
    history: std::collections::VecDeque<f64>,
    since_history: u64,
}

impl ResonanceWatch {
    /// A watch for a controller that ticks every `dt_s`; `None` if the band-pass cannot be
    /// sampled at that rate (its centre above a quarter of the rate).
    pub fn new(params: ResonanceWatchParams, dt_s: f64) -> Option<Self> {
        let fs = 1.0 / dt_s;
        if !(fs.is_finite() && fs > 4.0 * BAND_HZ) {
            return None;
        }
        let c =
            Coefficients::<f64>::from_params(Type::BandPass, fs.hz(), BAND_HZ.hz(), BAND_Q).ok()?;
        let f = DirectForm2Transposed::<f64>::new(c);
        Some(Self {
            params,
            dt_s,
            band: [f, f, f],
            previous: Vector3::zeros(),
            power: [0.0; 2],
            derivative_power: [0.0; 2],
            moved_to_hz: None,
            above_ticks: 0,
            history: std::collections::VecDeque::new(),
            since_history: 0,
        })
    }

    /// The band's amplitude, m: `sqrt(2 P)`.
    pub fn amplitude_m(&self) -> f64 {
        (2.0 * self.power[1]).sqrt()
    }

    /// The band's mean-square frequency, Hz (`None` while the band is empty).
    pub fn frequency_hz(&self) -> Option<f64> {
        let [_, p] = self.power;
        let [_, d] = self.derivative_power;
        (p > 0.0)
            .then(|| (d / p).sqrt() / std::f64::consts::TAU)
            .filter(|f| f.is_finite())
    }

    /// The notch's centre the watch asks for, Hz (`None`: it has not moved it).
    pub fn notch_hz(&self) -> Option<f64> {
        self.moved_to_hz
    }

    /// Whether the band holds an oscillation above `moving_trigger_m` now: the arm moves
    /// back and forth, whatever the setpoint does (an arm pinned on an obstacle does not).
    pub fn oscillating(&self) -> bool {
        self.amplitude_m() >= self.params.moving_trigger_m
    }

    /// Takes one tick's tip error `error_m` (estimate less setpoint, m) for the measurement
    /// alone: the notch is not moved (another preset's gains are on).
    pub fn measure(&mut self, error_m: &Vector3<f64>) {
        if error_m.iter().all(|x| x.is_finite()) {
            self.update(error_m);
            self.above_ticks = 0;
        }
    }

    /// Takes one tick's tip error `error_m` (estimate less setpoint, m); `holding`: the
    /// setpoint holds still; `notch_hz`: where the notch is now. Returns the notch's new
    /// centre when the watch moves it. A non-finite error is skipped.
    pub fn observe(&mut self, error_m: &Vector3<f64>, holding: bool, notch_hz: f64) -> Option<f64> {
        if !error_m.iter().all(|x| x.is_finite()) {
            return None;
        }
        let amplitude = self.update(error_m);
        let trigger = if holding {
            self.params.trigger_m
        } else {
            self.params.moving_trigger_m
        };
        if amplitude < trigger {
            self.above_ticks = 0;
            return None;
        }
        self.above_ticks += 1;
        let sustained = self.above_ticks as f64 * self.dt_s >= SUSTAIN_S;
        let decayed = self
            .history
            .front()
            .is_some_and(|&then| amplitude < NOT_DECAYED * then);
        if !sustained || decayed {
            return None;
        }
        let f = self.frequency_hz()?;
        let target = (NOTCH_BELOW * f).max(self.params.min_hz);
        if f < notch_hz && f >= self.params.min_hz && target < notch_hz * (1.0 - 1e-3) {
            self.moved_to_hz = Some(target);
            return Some(target);
        }
        None
    }

    /// The band, its means and the amplitude's history after `error_m`; the amplitude.
    fn update(&mut self, error_m: &Vector3<f64>) -> f64 {
        let mut band = Vector3::zeros();
        for (axis, f) in self.band.iter_mut().enumerate() {
            band[axis] = f.run(error_m[axis]);
        }
        let derivative = (band - self.previous) / self.dt_s;
        self.previous = band;
        let a = (self.dt_s / AVERAGE_S).min(1.0);
        let mean = |m: &mut [f64; 2], x: f64| {
            m[0] += a * (x - m[0]);
            m[1] += a * (m[0] - m[1]);
        };
        mean(&mut self.power, band.norm_squared());
        mean(&mut self.derivative_power, derivative.norm_squared());
        let amplitude = self.amplitude_m();
        self.since_history += 1;
        if self.since_history as f64 * self.dt_s >= HISTORY_STEP_S - 1e-9 {
            self.since_history = 0;
            self.history.push_back(amplitude);
            let keep = (GROWTH_WINDOW_S / HISTORY_STEP_S).round() as usize + 1;
            while self.history.len() > keep {
                self.history.pop_front();
            }
        }
        amplitude
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::TAU;

    const DT: f64 = 1e-3;

    fn params() -> ResonanceWatchParams {
        ResonanceWatchParams {
            trigger_m: 0.002,
            moving_trigger_m: 0.010,
            min_hz: 3.5,
        }
    }

    /// Feeds `seconds` of `x(t)` along x and y; returns the last centre asked for.
    fn feed(
        w: &mut ResonanceWatch,
        seconds: f64,
        holding: bool,
        x: impl Fn(f64) -> f64,
    ) -> Option<f64> {
        let mut asked = None;
        let n = (seconds / DT) as usize;
        for k in 0..n {
            let t = k as f64 * DT;
            let e = Vector3::new(x(t), -x(t), 0.0);
            if let Some(f) = w.observe(&e, holding, asked.unwrap_or(6.0)) {
                asked = Some(f);
            }
        }
        asked
    }

    /// The amplitude and frequency of a sustained sinusoid in the band are measured to a few
    /// per cent (the band-pass's gain is 1 at its centre, and near it for 4-6 Hz).
    #[test]
    fn a_sinusoid_in_the_band_is_measured() {
        for f in [4.0, 4.5, 5.0, 6.0] {
            let mut w = ResonanceWatch::new(params(), DT).expect("watch");
            // 1 mm per axis on x and y: sqrt(2) mm of amplitude over the axes.
            feed(&mut w, 3.0, false, |t| 1e-3 * (TAU * f * t).sin());
            let amp = w.amplitude_m();
            let gain = {
                let c = Coefficients::<f64>::from_params(
                    Type::BandPass,
                    (1.0 / DT).hz(),
                    BAND_HZ.hz(),
                    BAND_Q,
                )
                .expect("band");
                let z = nalgebra::Complex::from_polar(1.0, -TAU * f * DT);
                ((z * c.b1 + z * z * c.b2 + c.b0) / (z * c.a1 + z * z * c.a2 + 1.0)).norm()
            };
            let expected = 2f64.sqrt() * 1e-3 * gain;
            assert!(
                (amp / expected - 1.0).abs() < 0.05,
                "{f} Hz: amplitude {amp} against {expected}"
            );
            let measured = w.frequency_hz().expect("a frequency");
            assert!(
                (measured / f - 1.0).abs() < 0.03,
                "{f} Hz: measured {measured}"
            );
        }
    }

    /// A sustained 4.5 Hz oscillation of 3 mm in a hold moves the notch to 0.9 of it, after
    /// [`SUSTAIN_S`], and one of 12 mm in a move; a decaying ringing, 6 mm in a move, one above
    /// the notch (the ringing of a healthy arm), one below `min_hz` or one under the trigger
    /// leaves it.
    #[test]
    fn only_an_uncovered_oscillation_in_a_hold_moves_the_notch() {
        let osc = |f: f64, a: f64| move |t: f64| a * (TAU * f * t).sin();
        let mut w = ResonanceWatch::new(params(), DT).expect("watch");
        assert_eq!(
            feed(&mut w, 0.9, true, osc(4.5, 3e-3)),
            None,
            "not yet sustained"
        );
        let asked = feed(&mut w, 2.0, true, osc(4.5, 3e-3)).expect("moved");
        assert!((asked / (NOTCH_BELOW * 4.5) - 1.0).abs() < 0.03, "{asked}");
        assert_eq!(w.notch_hz(), Some(asked));

        // A ringing that decays (a push damped by the loop): 12 mm at 5.5 Hz falling with a
        // time constant of 1 s, above the trigger for well over SUSTAIN_S.
        let mut w = ResonanceWatch::new(params(), DT).expect("watch");
        let ring = |t: f64| 12e-3 * (-t).exp() * (TAU * 5.5 * t).sin();
        assert_eq!(feed(&mut w, 4.0, true, ring), None, "a decaying ringing");
        // In a move only above `moving_trigger_m`: 12 mm at 4.5 Hz, sustained.
        let mut w = ResonanceWatch::new(params(), DT).expect("watch");
        let asked = feed(&mut w, 3.0, false, osc(4.5, 12e-3)).expect("moved in a move");
        assert!((asked / (NOTCH_BELOW * 4.5) - 1.0).abs() < 0.03, "{asked}");
        for (what, holding, f, a) in [
            ("during a move, under the moving trigger", false, 4.5, 6e-3),
            ("above the notch", true, 8.0, 3e-3),
            ("below min_hz", true, 2.0, 10e-3),
            ("under the trigger", true, 4.5, 0.8e-3),
        ] {
            let mut w = ResonanceWatch::new(params(), DT).expect("watch");
            assert_eq!(feed(&mut w, 3.0, holding, osc(f, a)), None, "{what}");
            assert_eq!(w.notch_hz(), None, "{what}");
        }
    }

    /// `measure` (another preset's gains on) tracks the band without ever moving the notch,
    /// and `oscillating` says whether it holds more than the moving trigger.
    #[test]
    fn measuring_alone_never_moves_the_notch() {
        let mut w = ResonanceWatch::new(params(), DT).expect("watch");
        assert!(!w.oscillating());
        for k in 0..3000 {
            let x = 12e-3 * (TAU * 4.5 * k as f64 * DT).sin();
            w.measure(&Vector3::new(x, -x, 0.0));
        }
        assert!(w.oscillating(), "amplitude {}", w.amplitude_m());
        assert_eq!(w.notch_hz(), None);
        for _ in 0..3000 {
            w.measure(&Vector3::zeros());
        }
        assert!(!w.oscillating(), "amplitude {}", w.amplitude_m());
    }

    /// White noise of the camera's size (1 mm per axis, the sweep's worst) through the watch
    /// in a hold never moves the notch: its band lies mostly above it.
    #[test]
    fn the_cameras_noise_does_not_move_the_notch() {
        use rand::{RngExt, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let mut w = ResonanceWatch::new(params(), DT).expect("watch");
        let mut moved = None;
        for _ in 0..20_000 {
            let e = Vector3::from_fn(|_, _| 1e-3 * (rng.random::<f64>() * 2.0 - 1.0) * 3f64.sqrt());
            if let Some(f) = w.observe(&e, true, 6.0) {
                moved = Some(f);
            }
        }
        assert_eq!(moved, None, "amplitude {}", w.amplitude_m());
    }

    #[test]
    fn bad_settings_and_rates_are_refused() {
        assert!(
            ResonanceWatchParams {
                trigger_m: 0.0,
                ..params()
            }
            .validate()
            .is_err()
        );
        assert!(
            ResonanceWatchParams {
                moving_trigger_m: 0.001,
                ..params()
            }
            .validate()
            .is_err(),
            "a moving trigger below the hold's"
        );
        assert!(
            ResonanceWatchParams {
                min_hz: 0.5,
                ..params()
            }
            .validate()
            .is_err()
        );
        params().validate().expect("valid");
        assert!(ResonanceWatch::new(params(), 0.1).is_none());
        // Non-finite errors are skipped.
        let mut w = ResonanceWatch::new(params(), DT).expect("watch");
        assert_eq!(w.observe(&Vector3::repeat(f64::NAN), true, 6.0), None);
        assert_eq!(w.amplitude_m(), 0.0);
    }
}
