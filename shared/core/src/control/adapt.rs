//! Adaptation of the static feedforward's gain to the arm (shared/docs/model.md, section 9.6).
//!
//! The static feedforward's pressures follow the controller's model: on an arm 10 % softer than
//! the model (a real arm's modulus is rarely known better) every pressure change of the
//! feedforward bends it 10 % too far, an error in proportion to the motion. The static integral
//! takes it up, but only at its rate (5/s), behind the motion; the loop's own gain at the
//! trajectories' frequencies is bounded by the margins. Measured on the rod (`track`, camera,
//! no adaptation): E x0.9 / x1 / x1.1 gave x 3.4 / 0.6 / 3.3 mm mean.
//!
//! This stage scales, per section s (its three chambers), the feedforward's change from the
//! run's first setpoint (the start pose, where the pre-roll lets the static integral take up
//! the model's miss there):
//!
//! ```text
//! p_cmd_ff = p_0 + theta_s (p_ff - p_0),      d_s = p_ff,s - p_0,s
//! ```
//!
//! and learns `theta_s` from the static integral's steps, mapped to pressures (`dp_s`, what the
//! static integral adds this tick because the tip misses), by the normalised least-mean-squares
//! rule
//!
//! ```text
//! theta_s += kappa (dp_s . d_s) / (|d_s|^2 + delta^2)
//! ```
//!
//! The static integral and `theta` are then two estimates of the model's miss from the same
//! tracking error: the static integral a constant force, `theta` the part that grows with the
//! feedforward's change. Both stop where the tip is on target (the static integral's step is
//! zero), so neither drifts in a hold. With `kappa = 1` the part of the miss along `d_s` is
//! taken up twice as fast as by the static integral alone. On an arm softer than the model the
//! static integral pushes back against the feedforward's change (`dp . d < 0`) and `theta`
//! falls. `delta` keeps the rule quiet near the start pose, where `d` is small. `theta` stays
//! in `[min_scale, max_scale]`. It learns only while the default gains run (never with the
//! contact or lost-authority presets, where the feedback holds a contact force, not a model
//! error), like the static integral not while the command is saturated, and only while the tip
//! is within `max_error_m` of the setpoint and the setpoint moves at least `min_speed_m_s`
//! (`FeedforwardAdaptation::learns_at`): an obstacle the feedforward does not know, or a push
//! during a hold, makes the static integral take up a load, not a model error.

use nalgebra::DVector;
use serde::{Deserialize, Serialize};

use crate::config::{RangeResult, Validator};

/// `[feedforward_adaptation]` of `launch/control.toml`. Never applied with the `paper` preset.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FeedforwardAdaptationParams {
    /// `kappa`, in [0, 100]: the rate of `theta` against the static integral's; 0: no
    /// adaptation (theta stays 1).
    pub gain_ratio: f64,
    /// `delta`, Pa, in (0, 1e6].
    pub regularisation_pa: f64,
    /// Least scale, in [0.1, 1].
    pub min_scale: f64,
    /// Largest scale, in [1, 10].
    pub max_scale: f64,
    /// It learns only while the tip's error is below this, m, in (0, 1].
    pub max_error_m: f64,
    /// It learns only while the setpoint moves at least this fast, m/s, in [0, 1].
    pub min_speed_m_s: f64,
}

impl FeedforwardAdaptationParams {
    /// Validates the settings; `path` names the file in errors.
    pub fn validate(&self) -> RangeResult<()> {
        let v = Validator::new("feedforward_adaptation");
        v.within("gain_ratio", self.gain_ratio, 0.0, 100.0)?;
        v.within("regularisation_pa", self.regularisation_pa, 0.0, 1e6)?;
        v.require(
            "regularisation_pa",
            self.regularisation_pa > 0.0,
            self.regularisation_pa,
            "> 0",
        )?;
        v.within("min_scale", self.min_scale, 0.1, 1.0)?;
        v.within("max_scale", self.max_scale, 1.0, 10.0)?;
        v.within("max_error_m", self.max_error_m, 0.0, 1.0)?;
        v.require(
            "max_error_m",
            self.max_error_m > 0.0,
            self.max_error_m,
            "> 0",
        )?;
        v.within("min_speed_m_s", self.min_speed_m_s, 0.0, 1.0)?;
        Ok(())
    }
}

/// The adapted feedforward of one run (see the module docs).
#[derive(Debug, Clone)]
pub struct FeedforwardAdaptation {
    params: FeedforwardAdaptationParams,
    /// `p_0`: the first feedforward of the run.
    reference: Option<DVector<f64>>,
    /// `theta_s` per section.
    scale: Vec<f64>,
}

impl FeedforwardAdaptation {
    /// A fresh adaptation (theta = 1) for `sections` sections of three chambers.
    pub fn new(params: FeedforwardAdaptationParams, sections: usize) -> Self {
        Self {
            params,
            reference: None,
            scale: vec![1.0; sections],
        }
    }

    /// True if it learns at a tip error `error_m` and a setpoint speed `speed_m_s`.
    pub fn learns_at(&self, error_m: f64, speed_m_s: f64) -> bool {
        error_m < self.params.max_error_m && speed_m_s >= self.params.min_speed_m_s
    }

    /// The scales `theta_s` learnt so far.
    pub fn scales(&self) -> &[f64] {
        &self.scale
    }

    /// The feedforward to command for the model's `p_ff`: `p_0 + theta_s (p_ff - p_0)`. The
    /// first call sets `p_0` (a non-finite or mis-sized `p_ff` passes unchanged and sets
    /// nothing).
    pub fn apply(&mut self, p_ff: &DVector<f64>) -> DVector<f64> {
        if p_ff.len() != 3 * self.scale.len() || p_ff.iter().any(|v| !v.is_finite()) {
            return p_ff.clone();
        }
        let p0 = self.reference.get_or_insert_with(|| p_ff.clone());
        DVector::from_fn(p_ff.len(), |i, _| {
            p0[i] + self.scale[i / 3] * (p_ff[i] - p0[i])
        })
    }

    /// One learning step from the model's `p_ff` (not the adapted one) and the pressures of
    /// the static integral's step of this tick (`SmcOutput::static_step_pa`). Non-finite or
    /// mis-sized inputs are skipped.
    pub fn learn(&mut self, p_ff: &DVector<f64>, static_step_pa: &[f64]) {
        let Some(p0) = &self.reference else {
            return;
        };
        if static_step_pa.len() != p_ff.len()
            || p_ff.len() != p0.len()
            || static_step_pa
                .iter()
                .chain(p_ff.iter())
                .any(|v| !v.is_finite())
        {
            return;
        }
        let delta2 = self.params.regularisation_pa.powi(2);
        for (s, theta) in self.scale.iter_mut().enumerate() {
            let (mut dot, mut dd) = (0.0, 0.0);
            for i in 3 * s..3 * s + 3 {
                let d = p_ff[i] - p0[i];
                dot += static_step_pa[i] * d;
                dd += d * d;
            }
            let step = self.params.gain_ratio * dot / (dd + delta2);
            *theta = (*theta + step).clamp(self.params.min_scale, self.params.max_scale);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn params() -> FeedforwardAdaptationParams {
        FeedforwardAdaptationParams {
            gain_ratio: 1.0,
            regularisation_pa: 2e4,
            min_scale: 0.5,
            max_scale: 1.5,
            max_error_m: 0.015,
            min_speed_m_s: 0.0,
        }
    }

    /// A section pair whose true gain is `truth`: each tick the static integral takes up a
    /// fraction `rate` of what the adapted feedforward still misses, `(truth - theta) d`.
    fn run(truth: [f64; 2], ticks: usize) -> FeedforwardAdaptation {
        let mut a = FeedforwardAdaptation::new(params(), 2);
        let p0 = DVector::from_vec(vec![150e3, 160e3, 170e3, 140e3, 150e3, 160e3]);
        assert_eq!(a.apply(&p0), p0, "the first setpoint passes unchanged");
        let mut correction = DVector::zeros(6);
        let rate = 5.0 * 1e-3;
        for k in 0..ticks {
            // A slow back-and-forth of the feedforward away from p0.
            let w = (k as f64 * 1e-3 * 2.0).sin();
            let p_ff = DVector::from_fn(6, |i, _| {
                p0[i] + w * [1.0, -0.5, 0.2, 0.8, 0.3, -0.6][i] * 2e5
            });
            let cmd = a.apply(&p_ff);
            let needed = DVector::from_fn(6, |i, _| p0[i] + truth[i / 3] * (p_ff[i] - p0[i]));
            let step = (&needed - &cmd - &correction) * rate;
            correction += &step;
            a.learn(&p_ff, step.as_slice());
        }
        a
    }

    #[test]
    fn the_scale_converges_to_the_arms_gain_per_section() {
        let a = run([0.8, 1.2], 20_000);
        assert!((a.scales()[0] - 0.8).abs() < 0.01, "{:?}", a.scales());
        assert!((a.scales()[1] - 1.2).abs() < 0.01, "{:?}", a.scales());
    }

    #[test]
    fn a_model_that_is_right_stays_unscaled() {
        let a = run([1.0, 1.0], 20_000);
        assert!(
            a.scales().iter().all(|t| (t - 1.0).abs() < 1e-12),
            "{:?}",
            a.scales()
        );
    }

    #[test]
    fn without_a_static_step_the_scale_does_not_move() {
        let mut a = FeedforwardAdaptation::new(params(), 2);
        let p0 = DVector::from_element(6, 1e5);
        a.apply(&p0);
        let moved = DVector::from_element(6, 3e5);
        let scaled = {
            a.scale = vec![0.9, 1.1];
            a.apply(&moved)
        };
        assert!((scaled[0] - (1e5 + 0.9 * 2e5)).abs() < 1e-6);
        assert!((scaled[3] - (1e5 + 1.1 * 2e5)).abs() < 1e-6);
        for _ in 0..1000 {
            a.learn(&moved, &[0.0; 6]);
        }
        assert_eq!(a.scales(), &[0.9, 1.1]);
    }

    #[test]
    fn the_scale_stays_in_its_bounds_and_skips_bad_input() {
        let mut a = FeedforwardAdaptation::new(params(), 2);
        let p0 = DVector::from_element(6, 1e5);
        a.apply(&p0);
        let moved = DVector::from_element(6, 3e5);
        for _ in 0..100 {
            a.learn(&moved, &[-1e5; 6]);
        }
        assert_eq!(a.scales(), &[0.5, 0.5]);
        a.learn(&moved, &[f64::NAN; 6]);
        a.learn(&moved, &[1e5; 3]);
        assert_eq!(a.scales(), &[0.5, 0.5]);
        let bad = DVector::from_element(6, f64::NAN);
        assert!(a.apply(&bad).iter().all(|v| v.is_nan()));
    }

    #[test]
    fn bad_settings_are_refused_by_name() {
        let mut p = params();
        p.regularisation_pa = 0.0;
        let e = p.validate().expect_err("refused").to_string();
        assert!(e.contains("regularisation_pa"), "{e}");
        let mut p = params();
        p.max_scale = 0.9;
        let e = p.validate().expect_err("refused").to_string();
        assert!(e.contains("max_scale"), "{e}");
    }
}
