//! Loop shaping of the feedback pressures (shared/docs/model.md, section 9.5): a lead on the
//! valves' lag and a notch between the loop's crossover and the arm's second bending modes.
//!
//! Both act on the sliding mode law's feedback pressures `p_fb`, chamber by chamber, after its
//! low-pass and before the allocation; the feedforward is not filtered. Per chamber:
//!
//! ```text
//! D(s) = (tau s + 1) / (tau/a s + 1)                                   (lead, tau the lag)
//!      * (s^2 + 2 z_0 w_n s + w_n^2) / (s^2 + 2 z_p w_n s + w_n^2)    (notch, z_0 < z_p)
//! ```
//!
//! - The lead cancels the first-order lag `tau` of the valves (`[actuator] lag_s` of the
//!   controller's parameters) up to the ratio `a`: it returns up to `arcsin((a-1)/(a+1))` of
//!   phase (30 deg for a = 3, at `sqrt(a) / (2 pi tau)`: 9.2 Hz for a 30 ms lag), and multiplies the
//!   high-frequency noise by `a`.
//! - The notch lowers |D| to `z_0 / z_p` at `w_n` and is flat (1) far from it: it keeps the
//!   loop's gain off the arm's lightly damped second bending modes above the crossover.
//! - Both have a gain of 1 at DC, so the integral actions and the statics pass unchanged.
//!
//! Each factor is one second-order section from the bilinear transform (the notch prewarped to
//! `w_n`), run in the transposed direct form II of the `biquad` crate. A section starts at the
//! steady state of its first input, so switching the shaping on, or starting a run with a
//! feedback already non-zero, gives no step.

use std::f64::consts::PI;

use biquad::{Biquad, Coefficients, DirectForm2Transposed};
use nalgebra::{Complex, DVector};
use serde::{Deserialize, Serialize};

use crate::config::{RangeResult, Validator};

/// `[loop_shaping]` of `launch/control.toml`. Never applied with the `paper` preset.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LoopShapingParams {
    /// Ratio `a` of the lead on the valves' lag (its high-frequency gain), in [1, 10]; 1
    /// disables the lead.
    pub lag_lead_ratio: f64,
    /// Centre frequency of the notch, Hz, in [0.5, 50]; 0 disables the notch.
    pub notch_hz: f64,
    /// Damping ratio of the notch's zeros, in [0, 2] and at most `notch_zeta_pole`: the depth
    /// is `notch_zeta_zero / notch_zeta_pole`.
    pub notch_zeta_zero: f64,
    /// Damping ratio of the notch's poles (its width), in (0, 2].
    pub notch_zeta_pole: f64,
}

impl LoopShapingParams {
    /// Validates the settings; `path` names the file in errors.
    pub fn validate(&self) -> RangeResult<()> {
        let v = Validator::new("loop_shaping");
        v.within("lag_lead_ratio", self.lag_lead_ratio, 1.0, 10.0)?;
        if self.notch_hz != 0.0 {
            v.within("notch_hz", self.notch_hz, 0.5, 50.0)?;
        }
        v.within("notch_zeta_pole", self.notch_zeta_pole, 0.0, 2.0)?;
        v.require(
            "notch_zeta_pole",
            self.notch_zeta_pole > 0.0,
            self.notch_zeta_pole,
            "> 0",
        )?;
        v.within("notch_zeta_zero", self.notch_zeta_zero, 0.0, 2.0)?;
        v.require(
            "notch_zeta_zero",
            self.notch_zeta_zero <= self.notch_zeta_pole,
            self.notch_zeta_zero,
            "at most notch_zeta_pole (a notch, not a peak)",
        )?;
        Ok(())
    }
}

/// A second-order section `(n2 s^2 + n1 s + n0) / (d2 s^2 + d1 s + d0)` discretised by the
/// bilinear transform `s = k (1 - z^-1) / (1 + z^-1)`.
fn bilinear(n: [f64; 3], d: [f64; 3], k: f64) -> Coefficients<f64> {
    let [n2, n1, n0] = n;
    let [d2, d1, d0] = d;
    let k2 = k * k;
    let a0 = d2 * k2 + d1 * k + d0;
    Coefficients {
        b0: (n2 * k2 + n1 * k + n0) / a0,
        b1: 2.0 * (n0 - n2 * k2) / a0,
        b2: (n2 * k2 - n1 * k + n0) / a0,
        a1: 2.0 * (d0 - d2 * k2) / a0,
        a2: (d2 * k2 - d1 * k + d0) / a0,
    }
}

/// The frequency response of a section at `f_hz` sampled every `dt_s`.
fn section_response(c: &Coefficients<f64>, f_hz: f64, dt_s: f64) -> Complex<f64> {
    let zi = Complex::from_polar(1.0, -2.0 * PI * f_hz * dt_s);
    let zi2 = zi * zi;
    (zi * c.b1 + zi2 * c.b2 + c.b0) / (zi * c.a1 + zi2 * c.a2 + 1.0)
}

/// The shaping filter of every chamber's feedback pressure.
#[derive(Debug, Clone)]
pub struct LoopShaping {
    dt_s: f64,
    sections: Vec<Coefficients<f64>>,
    /// Per chamber, one filter per section; empty until the first input.
    filters: Vec<Vec<DirectForm2Transposed<f64>>>,
    /// The notch's place among the sections, its design and the scale on its frequency.
    notch: Option<NotchDesign>,
}

/// The notch of `[loop_shaping]` and the factor its centre is moved by.
#[derive(Debug, Clone, Copy)]
struct NotchDesign {
    index: usize,
    hz: f64,
    zeta_zero: f64,
    zeta_pole: f64,
    scale: f64,
}

impl NotchDesign {
    /// The discrete section at `scale * hz`, prewarped so that it is centred there exactly.
    fn coefficients(&self, dt_s: f64) -> Coefficients<f64> {
        let w = 2.0 * PI * self.hz * self.scale;
        let kw = w / (w * dt_s / 2.0).tan();
        bilinear(
            [1.0, 2.0 * self.zeta_zero * w, w * w],
            [1.0, 2.0 * self.zeta_pole * w, w * w],
            kw,
        )
    }
}

impl LoopShaping {
    /// The shaping of `params` for valves of lag `lag_s` (s), run every `dt_s` (s, > 0).
    /// A lag of 0 or a ratio of 1 gives no lead; `notch_hz` 0 no notch.
    pub fn new(params: &LoopShapingParams, lag_s: f64, dt_s: f64) -> Self {
        let mut sections = Vec::new();
        let k = 2.0 / dt_s;
        if params.lag_lead_ratio > 1.0 && lag_s > 0.0 {
            let tau = lag_s;
            sections.push(bilinear(
                [0.0, tau, 1.0],
                [0.0, tau / params.lag_lead_ratio, 1.0],
                k,
            ));
        }
        let notch = (params.notch_hz > 0.0).then_some(NotchDesign {
            index: sections.len(),
            hz: params.notch_hz,
            zeta_zero: params.notch_zeta_zero,
            zeta_pole: params.notch_zeta_pole,
            scale: 1.0,
        });
        if let Some(n) = &notch {
            sections.push(n.coefficients(dt_s));
        }
        Self {
            dt_s,
            sections,
            filters: Vec::new(),
            notch,
        }
    }

    /// The notch's centre, Hz (None without a notch).
    pub fn notch_hz(&self) -> Option<f64> {
        self.notch.map(|n| n.hz * n.scale)
    }

    /// The notch's configured centre (`notch_hz` of `[loop_shaping]`), Hz, wherever it was
    /// moved since (None without a notch).
    pub fn design_notch_hz(&self) -> Option<f64> {
        self.notch.map(|n| n.hz)
    }

    /// Moves the notch's centre to `scale` times `notch_hz` (its depth and width stay), keeping
    /// the sections' state: the arm's modes scale with the square root of its stiffness, and
    /// the controller moves the notch with the elastic scale it measures
    /// (shared/docs/model.md, section 9.7). Changes below 0.1 % and scales outside
    /// [0.25, 4] or not finite are ignored.
    pub fn scale_notch(&mut self, scale: f64) {
        let Some(n) = &mut self.notch else {
            return;
        };
        if !(scale.is_finite() && (0.25..=4.0).contains(&scale))
            || (scale / n.scale - 1.0).abs() < 1e-3
        {
            return;
        }
        n.scale = scale;
        let c = n.coefficients(self.dt_s);
        self.sections[n.index] = c;
        for chain in &mut self.filters {
            if let Some(f) = chain.get_mut(n.index) {
                f.update_coefficients(c);
            }
        }
    }

    /// True if the shaping changes anything.
    pub fn is_active(&self) -> bool {
        !self.sections.is_empty()
    }

    /// The discrete frequency response at `f_hz` (Hz).
    pub fn response(&self, f_hz: f64) -> Complex<f64> {
        self.sections
            .iter()
            .map(|c| section_response(c, f_hz, self.dt_s))
            .product()
    }

    /// Forgets the filters' state: the next input is taken as a steady state.
    pub fn reset(&mut self) {
        self.filters.clear();
    }

    /// Filters one tick's feedback pressures in place. The first tick after construction or
    /// [`reset`](Self::reset) (or a change in the number of chambers) starts every section at
    /// the steady state of its input, so the output equals the input then.
    pub fn apply(&mut self, feedback: &mut DVector<f64>) {
        if self.sections.is_empty() {
            return;
        }
        if self.filters.len() != feedback.len() {
            self.filters = feedback
                .iter()
                .map(|&x| {
                    self.sections
                        .iter()
                        .map(|c| {
                            let mut f = DirectForm2Transposed::<f64>::new(*c);
                            // Steady state of a unit-DC-gain section at a constant input x:
                            // y = x, s2 = (b2 - a2) x, s1 = (b1 - a1) x + s2.
                            f.s2 = (c.b2 - c.a2) * x;
                            f.s1 = (c.b1 - c.a1) * x + f.s2;
                            f
                        })
                        .collect()
                })
                .collect();
        }
        let mut poisoned = false;
        for (x, chain) in feedback.iter_mut().zip(self.filters.iter_mut()) {
            let mut y = *x;
            for f in chain.iter_mut() {
                y = f.run(y);
            }
            if y.is_finite() {
                *x = y;
            } else {
                poisoned = true;
            }
        }
        // A non-finite input would stay in the sections' state for ever: pass this tick's
        // input through and start again from the next one.
        if poisoned {
            self.reset();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn params() -> LoopShapingParams {
        LoopShapingParams {
            lag_lead_ratio: 3.0,
            notch_hz: 5.5,
            notch_zeta_zero: 0.3,
            notch_zeta_pole: 0.7,
        }
    }

    /// The analog prototype of the module docs.
    fn analog(p: &LoopShapingParams, tau: f64, f: f64) -> Complex<f64> {
        let s = Complex::new(0.0, 2.0 * PI * f);
        let w = 2.0 * PI * p.notch_hz;
        let lead = (s * tau + 1.0) / (s * (tau / p.lag_lead_ratio) + 1.0);
        let notch = (s * s + s * (2.0 * p.notch_zeta_zero * w) + w * w)
            / (s * s + s * (2.0 * p.notch_zeta_pole * w) + w * w);
        lead * notch
    }

    /// A sampled sine through the filter, measured by its Fourier coefficient over whole
    /// periods after the transient, matches the analog prototype within 1 % in gain and 1 deg
    /// in phase over the loop's band (0.2-20 Hz at 1 kHz), and the notch is centred where asked.
    #[test]
    fn a_sine_through_the_filter_matches_the_analog_prototype() {
        let p = params();
        let (tau, dt) = (0.03, 1e-3);
        for f in [0.2f64, 1.0, 2.0, 4.0, 5.5, 8.0, 20.0] {
            let mut shaping = LoopShaping::new(&p, tau, dt);
            let periods = (f * 2.0).ceil().max(3.0);
            let n_settle = (2.0 / dt) as usize;
            let n = (periods / f / dt).round() as usize;
            let mut acc = Complex::new(0.0, 0.0);
            for i in 0..n_settle + n {
                let t = i as f64 * dt;
                let mut x = DVector::from_element(1, (2.0 * PI * f * t).sin());
                shaping.apply(&mut x);
                if i >= n_settle {
                    acc += Complex::from_polar(1.0, -2.0 * PI * f * t) * x[0];
                }
            }
            // The input sin(w t) has the coefficient -j/2 per sample.
            let measured = acc / (n as f64) / Complex::new(0.0, -0.5);
            let want = analog(&p, tau, f);
            let gain_err = (measured.norm() / want.norm() - 1.0).abs();
            let phase_err = (measured / want).arg().to_degrees().abs();
            assert!(
                gain_err < 0.01 && phase_err < 1.0,
                "{f} Hz: measured {measured}, analog {want}"
            );
            let discrete = shaping.response(f);
            assert!((discrete - measured).norm() < 2e-3 * want.norm(), "{f} Hz");
        }
        let notch_only = LoopShaping::new(
            &LoopShapingParams {
                lag_lead_ratio: 1.0,
                ..p.clone()
            },
            tau,
            dt,
        );
        let depth = notch_only.response(5.5).norm();
        assert!((depth - 0.3 / 0.7).abs() < 1e-9, "{depth}");
        assert!(notch_only.response(5.5).arg().abs() < 1e-9);
    }

    /// A constant feedback passes unchanged from the first tick (no step when the shaping
    /// starts), and a step settles to the step (a gain of 1 at DC), with the lead's initial
    /// overshoot bounded by its ratio.
    #[test]
    fn starts_without_a_step_and_has_unit_gain_at_dc() {
        let mut shaping = LoopShaping::new(&params(), 0.03, 1e-3);
        let mut x = DVector::from_vec(vec![1.0e4, -2.5e4, 0.0]);
        for _ in 0..100 {
            let mut y = x.clone();
            shaping.apply(&mut y);
            assert!((&y - &x).norm() < 1e-6, "{y}");
        }
        x[0] += 1.0e3;
        let mut peak: f64 = 0.0;
        let mut y = x.clone();
        for _ in 0..3000 {
            y = x.clone();
            shaping.apply(&mut y);
            peak = peak.max(y[0] - 1.0e4);
        }
        assert!((y[0] - x[0]).abs() < 1e-3, "{}", y[0]);
        assert!(peak > 1.5e3 && peak <= 3.0e3 * 1.01, "{peak}");
        shaping.reset();
        let mut z = x.clone() * 2.0;
        shaping.apply(&mut z);
        assert_eq!(z, x * 2.0);
    }

    /// A non-finite feedback passes through unfiltered and does not poison the ticks after it.
    #[test]
    fn a_non_finite_input_does_not_stay_in_the_filter() {
        let mut shaping = LoopShaping::new(&params(), 0.03, 1e-3);
        let mut x = DVector::from_vec(vec![1.0e4, 2.0e4]);
        shaping.apply(&mut x);
        let mut bad = DVector::from_vec(vec![f64::NAN, 2.0e4]);
        shaping.apply(&mut bad);
        assert!(bad[0].is_nan());
        for _ in 0..10 {
            let mut y = DVector::from_vec(vec![1.0e4, 2.0e4]);
            shaping.apply(&mut y);
            assert!(
                (y[0] - 1.0e4).abs() < 1e-6 && (y[1] - 2.0e4).abs() < 1e-6,
                "{y}"
            );
        }
    }

    #[test]
    fn no_lead_without_a_lag_and_nothing_when_disabled() {
        let off = LoopShapingParams {
            lag_lead_ratio: 1.0,
            notch_hz: 0.0,
            ..params()
        };
        assert!(!LoopShaping::new(&off, 0.03, 1e-3).is_active());
        let lead_only = LoopShapingParams {
            notch_hz: 0.0,
            ..params()
        };
        assert!(!LoopShaping::new(&lead_only, 0.0, 1e-3).is_active());
        let s = LoopShaping::new(&lead_only, 0.03, 1e-3);
        // The lead's phase peak: arcsin((a-1)/(a+1)) = 30 deg at 1 / (2 pi tau / sqrt(a)).
        let f_peak = 3.0f64.sqrt() / (2.0 * PI * 0.03);
        let ph = s.response(f_peak).arg().to_degrees();
        assert!((ph - 30.0).abs() < 0.5, "{ph}");
    }

    #[test]
    fn bad_settings_are_refused_with_the_key() {
        assert!(params().validate().is_ok());
        for (bad, key) in [
            (
                LoopShapingParams {
                    lag_lead_ratio: 0.5,
                    ..params()
                },
                "lag_lead_ratio",
            ),
            (
                LoopShapingParams {
                    notch_hz: 0.1,
                    ..params()
                },
                "notch_hz",
            ),
            (
                LoopShapingParams {
                    notch_zeta_zero: 0.9,
                    ..params()
                },
                "notch_zeta_zero",
            ),
            (
                LoopShapingParams {
                    notch_zeta_pole: 0.0,
                    notch_zeta_zero: 0.0,
                    ..params()
                },
                "notch_zeta_pole",
            ),
            (
                LoopShapingParams {
                    lag_lead_ratio: f64::NAN,
                    ..params()
                },
                "lag_lead_ratio",
            ),
        ] {
            let e = bad.validate().expect_err(key).to_string();
            assert!(e.contains(key), "{e}");
        }
    }

    /// A moved notch is the notch designed at the new centre: the same response at every
    /// frequency as a shaping built there, its depth at the new centre; no notch, bad scales
    /// and tiny changes leave it where it is.
    #[test]
    fn a_moved_notch_is_the_notch_designed_there() {
        let p = params();
        let (tau, dt) = (0.03, 1e-3);
        let mut moved = LoopShaping::new(&p, tau, dt);
        moved.scale_notch(0.8);
        assert!((moved.notch_hz().expect("a notch") - 0.8 * p.notch_hz).abs() < 1e-12);
        let fresh = LoopShaping::new(
            &LoopShapingParams {
                notch_hz: 0.8 * p.notch_hz,
                ..p.clone()
            },
            tau,
            dt,
        );
        for f in [0.5, 2.0, 4.4, 5.5, 8.0, 20.0] {
            assert!(
                (moved.response(f) - fresh.response(f)).norm() < 1e-12,
                "{f} Hz"
            );
        }
        let notch_only = |hz: f64| {
            let mut n = LoopShaping::new(
                &LoopShapingParams {
                    lag_lead_ratio: 1.0,
                    ..p.clone()
                },
                tau,
                dt,
            );
            n.scale_notch(hz / p.notch_hz);
            n
        };
        let depth = p.notch_zeta_zero / p.notch_zeta_pole;
        let at = notch_only(4.4).response(4.4).norm();
        assert!((at - depth).abs() < 1e-9, "{at} against {depth}");
        for bad in [f64::NAN, 0.0, -1.0, 10.0, 1.0005] {
            let mut s = LoopShaping::new(&p, tau, dt);
            s.scale_notch(bad);
            assert_eq!(s.notch_hz(), Some(p.notch_hz), "{bad}");
        }
        let mut none = LoopShaping::new(
            &LoopShapingParams {
                notch_hz: 0.0,
                ..p.clone()
            },
            tau,
            dt,
        );
        none.scale_notch(0.8);
        assert_eq!(none.notch_hz(), None);
    }

    /// Moving the notch slowly under a held input (as the elastic scale moves it in the first
    /// hold: 20 % over a second) keeps the output at the input within 1 % (0.7 % measured: the
    /// sections' state is kept, not re-solved for the new coefficients).
    #[test]
    fn moving_the_notch_under_a_held_input_is_bumpless() {
        let (tau, dt) = (0.03, 1e-3);
        let mut s = LoopShaping::new(&params(), tau, dt);
        let x = 1.0e5;
        let mut worst: f64 = 0.0;
        for i in 0..2000 {
            let scale = 1.0 - 0.2 * (f64::from(i) / 1000.0).min(1.0);
            s.scale_notch(scale);
            let mut v = DVector::from_element(2, x);
            s.apply(&mut v);
            worst = worst.max((v[0] - x).abs()).max((v[1] - x).abs());
        }
        assert!(worst < 1e-2 * x, "worst deviation {worst} Pa");
        assert!((s.notch_hz().expect("a notch") - 0.8 * params().notch_hz).abs() < 0.01);
    }
}
