//! Compensation of the valves' play-type hysteresis (shared/docs/model.md, section 2.8).
//!
//! A valve with a play of full width `w` ([`crate::config::ActuatorParams::hysteresis_pa`])
//! moves its chamber only once the command leaves the band `[y - w/2, y + w/2]` around the
//! play's output `y`. A smooth feedback then sticks at every reversal until it has moved by
//! `w`, and on a lightly damped arm that dead band sustains a limit cycle (measured on the
//! Cosserat plant: a 6 Hz, 5 mm oscillation with a 15 kPa play). The inverse of the play
//! removes it: while the wanted pressure `y_d` rises the command is `y_d + b`, while it falls
//! `y_d - b`, with `b` the compensated half band (`fraction * w / 2`), so the play's output is
//! `y_d` itself. Noise would flip the direction at every frame and make the command jump by
//! `2 b`; a reversal therefore counts only once `y_d` has moved back by `reversal_pa` from its
//! last extreme (a Schmitt trigger), which bounds the play's residual error by `reversal_pa`.
//! Before the first movement beyond `reversal_pa` nothing is added.

use crate::actuator::CHAMBERS;

/// The inverse-play compensator of the six chambers (see the module docs).
#[derive(Debug, Clone, PartialEq)]
pub struct HysteresisCompensator {
    half_band_pa: f64,
    reversal_pa: f64,
    /// Per chamber: the direction of motion (+1 rising, -1 falling, 0 not yet known).
    direction: [f64; CHAMBERS],
    /// Per chamber: the extreme of `y_d` since the last reversal (none before the first call).
    extreme: Option<[f64; CHAMBERS]>,
}

impl HysteresisCompensator {
    /// A compensator of the half band `half_band_pa` that takes a reversal once the wanted
    /// pressure moved back by `reversal_pa` (both >= 0; non-finite or negative values are
    /// taken as 0, which disables the compensation or the trigger).
    pub fn new(half_band_pa: f64, reversal_pa: f64) -> Self {
        let clean = |v: f64| if v.is_finite() && v > 0.0 { v } else { 0.0 };
        Self {
            half_band_pa: clean(half_band_pa),
            reversal_pa: clean(reversal_pa),
            direction: [0.0; CHAMBERS],
            extreme: None,
        }
    }

    /// Whether it adds anything (a half band > 0).
    pub fn is_active(&self) -> bool {
        self.half_band_pa > 0.0
    }

    /// The command for the wanted chamber pressures `wanted_pa`, clamped to `[p_min, p_max]`.
    /// A non-finite entry is passed through unchanged and leaves its chamber's state alone.
    pub fn command(&mut self, wanted_pa: &[f64], p_min: f64, p_max: f64) -> Vec<f64> {
        let extreme = self.extreme.get_or_insert_with(|| {
            std::array::from_fn(|c| wanted_pa.get(c).copied().unwrap_or(0.0))
        });
        let mut out = wanted_pa.to_vec();
        for (c, (o, &y)) in out.iter_mut().zip(wanted_pa).enumerate().take(CHAMBERS) {
            if !y.is_finite() {
                continue;
            }
            let d = &mut self.direction[c];
            let e = &mut extreme[c];
            if !e.is_finite() {
                *e = y;
            }
            let delta = self.reversal_pa;
            if *d > 0.0 {
                if y > *e {
                    *e = y;
                } else if y < *e - delta {
                    (*d, *e) = (-1.0, y);
                }
            } else if *d < 0.0 {
                if y < *e {
                    *e = y;
                } else if y > *e + delta {
                    (*d, *e) = (1.0, y);
                }
            } else if y > *e + delta {
                (*d, *e) = (1.0, y);
            } else if y < *e - delta {
                (*d, *e) = (-1.0, y);
            }
            *o = (y + *d * self.half_band_pa).clamp(p_min, p_max);
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::actuator::Actuator;
    use crate::config::ActuatorParams;

    /// Through a pure play (no lag, no rate limit), the compensated command makes the chamber
    /// follow a slow sine within the reversal threshold, where the plain command sticks by up
    /// to the half band at every reversal.
    #[test]
    fn the_inverse_play_makes_the_chamber_follow_the_wanted_pressure() {
        let band = 15e3;
        let params = ActuatorParams {
            lag_s: 0.0,
            rate_limit_pa_per_s: 1e12,
            hysteresis_pa: band,
        };
        let start = [2e5; CHAMBERS];
        let mut plain = Actuator::new(&params, 0.0, 1.2e6, start);
        let mut comp = Actuator::new(&params, 0.0, 1.2e6, start);
        let mut h = HysteresisCompensator::new(band / 2.0, 1e3);
        let (mut worst_plain, mut worst_comp) = (0.0f64, 0.0f64);
        for k in 0..4000 {
            let t = k as f64 * 1e-3;
            let wanted = [2e5 + 2e4 * (2.0 * std::f64::consts::PI * t).sin(); CHAMBERS];
            let p = plain.step(wanted, 1e-3);
            let c = h.command(&wanted, 0.0, 1.2e6);
            let q = comp.step(c.as_slice().try_into().expect("six"), 1e-3);
            if t > 0.5 {
                worst_plain = worst_plain.max((p[0] - wanted[0]).abs());
                worst_comp = worst_comp.max((q[0] - wanted[0]).abs());
            }
        }
        assert!(worst_plain > 0.9 * band / 2.0, "plain: {worst_plain}");
        assert!(worst_comp <= 1e3 + 1e-6, "compensated: {worst_comp}");
    }

    /// Noise smaller than the reversal threshold around a constant wants no reversal: the
    /// command stays the wanted pressure plus one constant offset (no jumps of the band).
    #[test]
    fn noise_below_the_trigger_flips_nothing() {
        let mut h = HysteresisCompensator::new(5e3, 2e3);
        let mut offsets = Vec::new();
        let mut w = 1e5;
        for k in 0..200 {
            // A ramp up by 10 kPa, then noise of +-0.9 kPa around the top.
            w = if k < 100 { 1e5 + 100.0 * k as f64 } else { w };
            let noisy = w + if k >= 100 {
                900.0 * ((k % 3) as f64 - 1.0)
            } else {
                0.0
            };
            let c = h.command(&[noisy; CHAMBERS], 0.0, 1.2e6);
            offsets.push(c[0] - noisy);
        }
        assert!(
            offsets[100..].iter().all(|o| (*o - 5e3).abs() < 1e-9),
            "{offsets:?}"
        );
        assert!(
            offsets[..20].iter().all(|o| *o == 0.0),
            "nothing before a movement"
        );
    }

    /// Limits hold and non-finite entries pass through.
    #[test]
    fn limits_and_non_finite_entries() {
        let mut h = HysteresisCompensator::new(5e3, 1e3);
        let _ = h.command(&[1e5; CHAMBERS], 0.0, 1.2e6);
        let c = h.command(&[1.2e6, f64::NAN, 1e5, 1e5, 1e5, 1e5], 0.0, 1.2e6);
        assert_eq!(c[0], 1.2e6);
        assert!(c[1].is_nan());
        assert!(!HysteresisCompensator::new(f64::NAN, 1.0).is_active());
    }
}
