//! The pressure actuator between the commanded and the actual chamber pressures
//! (shared/docs/model.md, section 2.10; paper 4.2: air in the hydraulic lines causes lag and
//! hysteresis).
//!
//! Each of the six chambers follows its command through, in this order:
//!
//! 1. a play-type (backlash) hysteresis of full width `w` ([`ActuatorParams::hysteresis_pa`]):
//!    the play output `y` moves only when the command `u` leaves the band `[y - w/2, y + w/2]`,
//!    `y <- max(u - w/2, min(u + w/2, y))`, so a command that reverses by less than `w` does
//!    not move the chamber;
//! 2. a first-order lag of time constant `tau` ([`ActuatorParams::lag_s`]) towards `y`;
//! 3. a rate limit `r` ([`ActuatorParams::rate_limit_pa_per_s`]) on the chamber pressure;
//! 4. a clamp to `[p_min, p_max]`.
//!
//! Stages 2 and 3 act on the one physical state, the chamber pressure `p`:
//! `p' = sat((y - p) / tau, r)`, i.e. the lag's rate, limited. (A cascade with a separate,
//! unlimited lag state would keep a hidden pressure that no chamber holds; the two agree
//! whenever the limit is inactive.) The command is held constant over a step (zero-order
//! hold), so `y` is constant over the step and the motion is integrated exactly for any `dt`:
//! at the rate limit while `|y - p| > r tau`, then exponentially. The clamp acts on the state
//! (a chamber cannot hold more than the supply), which is exact too because the motion towards
//! `y` is monotone. Splitting a step into several smaller ones with the same command gives the
//! same pressures, up to rounding.
//!
//! Robustness: a non-finite command for a chamber is treated as "hold the last valid command"
//! of that chamber; a non-finite or negative `dt` lets no time pass. The output is always
//! finite and within `[p_min, p_max]`.
//!
//! ```
//! # use softarm_core::{actuator::Actuator, config::Params};
//! let params = Params::default_arm();
//! let mut act = Actuator::new(&params.actuator, params.arm.p_min_pa, params.arm.p_max_pa, [0.0; 6]);
//! let p = act.step([1.0e5; 6], 0.001);
//! assert!(p.iter().all(|&pj| pj > 0.0 && pj < 1.0e5));
//! ```

use crate::config::{ActuatorParams, RangeResult, Validator};

/// Number of chambers driven by one actuator (3 per section, 2 sections).
pub const CHAMBERS: usize = 6;

/// The six chambers' pressure actuators: hysteresis, lag, rate limit and clamp (see module
/// docs).
#[derive(Debug, Clone, PartialEq)]
pub struct Actuator {
    /// Time constant `tau` of the lag, s.
    lag_s: f64,
    /// Rate limit `r`, Pa/s.
    rate_limit_pa_per_s: f64,
    /// Half of the hysteresis band's full width, Pa.
    half_band_pa: f64,
    /// Lowest chamber pressure, Pa.
    p_min_pa: f64,
    /// Highest chamber pressure, Pa.
    p_max_pa: f64,
    /// Last finite command of each chamber, Pa.
    last_command_pa: [f64; CHAMBERS],
    /// Play-operator output `y` of each chamber, Pa.
    play_pa: [f64; CHAMBERS],
    /// Chamber pressures `p`, Pa.
    pressure_pa: [f64; CHAMBERS],
}

impl Actuator {
    /// Actuators with the lag, rate limit and hysteresis of `params`, limits `[p_min_pa,
    /// p_max_pa]` (Pa) and chambers at rest at `initial_pa` (Pa, clamped to the limits; a
    /// non-finite entry starts at `p_min_pa`). The play output and the last command start at
    /// the initial pressure, i.e. as if the chamber had been commanded there and had settled.
    ///
    /// For parameters that passed validation (the loaded `[actuator]` and `[arm]` tables, which
    /// [`ActuatorParams::validate`] checked): the plants build their actuators with it.
    ///
    /// # Panics
    /// If [`Actuator::try_new`] refuses the parameters: a programming error, as validated
    /// parameters cannot be refused.
    pub fn new(
        params: &ActuatorParams,
        p_min_pa: f64,
        p_max_pa: f64,
        initial_pa: [f64; 6],
    ) -> Self {
        match Self::try_new(params, p_min_pa, p_max_pa, initial_pa) {
            Ok(a) => a,
            Err(e) => panic!("actuator parameters not validated: {e}"),
        }
    }

    /// [`Actuator::new`], checked: `params` must pass [`ActuatorParams::validate`] (the ranges
    /// of the `[actuator]` table) and the limits must be finite with `p_min_pa < p_max_pa` (as
    /// `[arm]` requires), else the error names the key.
    pub fn try_new(
        params: &ActuatorParams,
        p_min_pa: f64,
        p_max_pa: f64,
        initial_pa: [f64; 6],
    ) -> RangeResult<Self> {
        params.validate()?;
        let v = Validator::new("arm");
        v.require(
            "p_min_pa",
            p_min_pa.is_finite(),
            p_min_pa,
            "a finite number",
        )?;
        v.require(
            "p_max_pa",
            p_max_pa.is_finite() && p_max_pa > p_min_pa,
            p_max_pa,
            "a finite number > p_min_pa",
        )?;
        let start = initial_pa.map(|p| {
            if p.is_finite() {
                p.clamp(p_min_pa, p_max_pa)
            } else {
                p_min_pa
            }
        });
        Ok(Self {
            lag_s: params.lag_s,
            rate_limit_pa_per_s: params.rate_limit_pa_per_s,
            half_band_pa: 0.5 * params.hysteresis_pa,
            p_min_pa,
            p_max_pa,
            last_command_pa: start,
            play_pa: start,
            pressure_pa: start,
        })
    }

    /// Advances every chamber by `dt` seconds with `command_pa` (Pa) held over the step and
    /// returns the chamber pressures at the end of the step, Pa.
    ///
    /// A non-finite command entry holds that chamber's last valid command; a non-finite or
    /// negative `dt` advances no time (the play operator still takes the new command).
    pub fn step(&mut self, command_pa: [f64; 6], dt: f64) -> [f64; 6] {
        let dt = if dt.is_finite() && dt > 0.0 { dt } else { 0.0 };
        for (j, command) in command_pa.into_iter().enumerate() {
            if command.is_finite() {
                self.last_command_pa[j] = command;
            }
            let u = self.last_command_pa[j];
            let y = (u - self.half_band_pa).max((u + self.half_band_pa).min(self.play_pa[j]));
            self.play_pa[j] = y;
            let p = rate_limited_lag(
                self.pressure_pa[j],
                y,
                dt,
                self.lag_s,
                self.rate_limit_pa_per_s,
            );
            self.pressure_pa[j] = p.clamp(self.p_min_pa, self.p_max_pa);
        }
        self.pressure_pa
    }

    /// The current chamber pressures, Pa.
    pub fn pressures(&self) -> [f64; 6] {
        self.pressure_pa
    }
}

/// Exact solution after `dt` (s) of `p' = sat((y - p) / tau, r)` from `p` towards the constant
/// target `y` (Pa), with time constant `tau` (s, 0 allowed: pure rate limit) and rate limit `r`
/// (Pa/s, > 0).
fn rate_limited_lag(p: f64, y: f64, dt: f64, tau: f64, r: f64) -> f64 {
    let gap = y - p;
    let direction = gap.signum();
    // The lag's own rate |y - p| / tau exceeds r while |y - p| > r tau: the knee.
    let knee = r * tau;
    let mut remaining = dt;
    let mut p = p;
    if gap.abs() > knee {
        let t_limited = (gap.abs() - knee) / r;
        if remaining <= t_limited {
            return p + direction * r * remaining;
        }
        p = y - direction * knee;
        remaining -= t_limited;
    }
    if tau > 0.0 {
        y + (p - y) * (-remaining / tau).exp()
    } else {
        y
    }
}

#[cfg(test)]
mod tests {

    /// The actuator's ranges are one: the checked constructor refuses what the parameter
    /// file's loader refuses, naming the same key (the constructor once accepted equal
    /// limits, which `[arm]` refuses), and accepts what it accepts.
    #[test]
    fn checked_constructor_and_file_loader_accept_the_same_actuator_parameters() {
        use std::path::Path;
        let base = crate::config::DEFAULT_ARM_TOML;
        for (line, value, key) in [
            ("lag_s = 0.03", "lag_s = -0.01", Some("actuator.lag_s")),
            ("lag_s = 0.03", "lag_s = 0.0", None),
            (
                "rate_limit_pa_per_s = 1.0e7",
                "rate_limit_pa_per_s = 0.0",
                Some("actuator.rate_limit_pa_per_s"),
            ),
            (
                "hysteresis_pa = 5.0e3",
                "hysteresis_pa = nan",
                Some("actuator.hysteresis_pa"),
            ),
            ("p_max_pa = 1.2e6", "p_max_pa = 0.0", Some("arm.p_max_pa")),
        ] {
            assert!(base.contains(line), "fixture `{line}`");
            let text = base.replacen(line, value, 1);
            let loaded = crate::config::Params::from_toml_str(&text, Path::new("t.toml"));
            let p: crate::config::Params = toml::from_str(&text).expect("parses");
            let built = Actuator::try_new(&p.actuator, p.arm.p_min_pa, p.arm.p_max_pa, [0.0; 6]);
            match key {
                Some(key) => {
                    let file = loaded.expect_err(value).to_string();
                    let ctor = built.expect_err(value);
                    assert!(file.contains("t.toml") && file.contains(key), "{file}");
                    assert_eq!(ctor.key, key, "{value}");
                }
                None => {
                    assert!(loaded.is_ok(), "{value}: {loaded:?}");
                    assert!(built.is_ok(), "{value}");
                }
            }
        }
    }

    use super::*;
    use proptest::prelude::*;

    const P_MIN: f64 = 0.0;
    const P_MAX: f64 = 1.2e6;

    fn params(lag_s: f64, rate: f64, band: f64) -> ActuatorParams {
        ActuatorParams {
            lag_s,
            rate_limit_pa_per_s: rate,
            hysteresis_pa: band,
        }
    }

    fn default_params() -> ActuatorParams {
        crate::config::Params::default_arm().actuator
    }

    /// Runs `steps` steps of `dt` with a constant command, returns the last pressures.
    fn hold(act: &mut Actuator, command: [f64; 6], dt: f64, steps: usize) -> [f64; 6] {
        let mut p = act.pressures();
        for _ in 0..steps {
            p = act.step(command, dt);
        }
        p
    }

    #[test]
    fn defaults_are_model_md_values() {
        let p = default_params();
        assert_eq!(p.lag_s, 0.03);
        assert_eq!(p.rate_limit_pa_per_s, 1.0e7);
        assert_eq!(p.hysteresis_pa, 5.0e3);
    }

    #[test]
    fn step_response_reaches_63_percent_at_one_time_constant() {
        // 100 kPa needs at most 100e3 / 0.03 = 3.3 MPa/s < 10 MPa/s: not rate limited.
        let prm = default_params();
        let mut act = Actuator::new(&prm, P_MIN, P_MAX, [0.0; 6]);
        let target = 1.0e5 - 0.5 * prm.hysteresis_pa; // the play output of the step
        let p = hold(&mut act, [1.0e5; 6], 1e-3, 30);
        let expected = target * (1.0 - (-1.0f64).exp());
        for pj in p {
            assert!((pj - expected).abs() < 1e-6, "{pj} vs {expected}");
            assert!((pj / target - 0.632).abs() < 1e-3);
        }
        // Without the band, 63.2 % of the command itself.
        let mut act = Actuator::new(&params(0.03, 1e7, 0.0), P_MIN, P_MAX, [0.0; 6]);
        let p = hold(&mut act, [1.0e5; 6], 0.03, 1);
        assert!((p[0] / 1.0e5 - (1.0 - (-1.0f64).exp())).abs() < 1e-12);
    }

    #[test]
    fn large_step_is_rate_limited_at_exactly_the_rate() {
        let prm = default_params();
        let mut act = Actuator::new(&prm, P_MIN, P_MAX, [0.0; 6]);
        let dt = 1e-3;
        let mut previous = act.pressures();
        // From 0 to p_max the lag asks for 40 MPa/s; limited until |y - p| = r tau = 0.3 MPa,
        // i.e. for (1.1975 - 0.3) MPa / 10 MPa/s = 89.75 ms.
        for k in 1..=89 {
            let p = act.step([P_MAX; 6], dt);
            for j in 0..CHAMBERS {
                let rate = (p[j] - previous[j]) / dt;
                assert!(
                    (rate - prm.rate_limit_pa_per_s).abs() < 1e-3,
                    "step {k}: rate {rate}"
                );
            }
            previous = p;
        }
        assert!((previous[0] - 0.89e6).abs() < 1e-3);
        // Beyond the knee the rate falls below the limit and stays below it.
        for _ in 0..200 {
            let p = act.step([P_MAX; 6], dt);
            assert!((p[0] - previous[0]) / dt <= prm.rate_limit_pa_per_s + 1e-3);
            previous = p;
        }
        // And going down is limited the same way.
        let before = act.pressures();
        let p = act.step([0.0; 6], dt);
        assert!(((before[3] - p[3]) / dt - prm.rate_limit_pa_per_s).abs() < 1e-3);
    }

    #[test]
    fn reversal_smaller_than_band_does_not_move_the_output() {
        let prm = default_params();
        let mut act = Actuator::new(&prm, P_MIN, P_MAX, [0.0; 6]);
        let settled = hold(&mut act, [5.0e5; 6], 1e-3, 2000);
        assert!((settled[0] - (5.0e5 - 2.5e3)).abs() < 1e-6, "{settled:?}");
        // Reverse by 4 kPa < 5 kPa: nothing moves.
        let p = hold(&mut act, [5.0e5 - 4.0e3; 6], 1e-3, 500);
        for j in 0..CHAMBERS {
            assert!(
                (p[j] - settled[j]).abs() < 1e-6,
                "{} vs {}",
                p[j],
                settled[j]
            );
        }
        // Reverse by 8 kPa: the output moves by 8 - 5 = 3 kPa.
        let p = hold(&mut act, [5.0e5 - 8.0e3; 6], 1e-3, 2000);
        assert!(
            (settled[0] - p[0] - 3.0e3).abs() < 1e-6,
            "{}",
            settled[0] - p[0]
        );
    }

    #[test]
    fn zero_lag_and_zero_band_give_the_clamped_command_within_the_rate_limit() {
        let mut act = Actuator::new(&params(0.0, 1e7, 0.0), P_MIN, P_MAX, [6.0e3; 6]);
        let dt = 1e-3; // up to 10 kPa per step
        let commands = [1.2e4, 2.1e4, 1.5e4, 6.0e3, -5.0e3, -1.0e5, 3.0e3, 1.0e4];
        for c in commands {
            let p = act.step([c; 6], dt);
            assert_eq!(p[0], c.clamp(P_MIN, P_MAX), "command {c}");
        }
        let mut act = Actuator::new(&params(0.0, 1e7, 0.0), P_MIN, P_MAX, [P_MAX - 5.0e3; 6]);
        assert_eq!(act.step([2.0 * P_MAX; 6], dt)[0], P_MAX);
        // A jump larger than r dt moves by exactly r dt.
        let mut act = Actuator::new(&params(0.0, 1e7, 0.0), P_MIN, P_MAX, [0.0; 6]);
        assert!((act.step([1.0e5; 6], dt)[0] - 1.0e4).abs() < 1e-9);
    }

    #[test]
    fn one_long_step_equals_many_short_ones() {
        // Exact integration: the knee of the rate limit falls inside the long step.
        let prm = default_params();
        let mut a = Actuator::new(&prm, P_MIN, P_MAX, [1.0e5, 0.0, 6.0e5, 1.2e6, 3.0e5, 9.0e5]);
        let mut b = a.clone();
        let command = [1.1e6, 4.0e5, 2.0e5, 0.0, 3.001e5, 9.5e5];
        let pa = a.step(command, 0.137);
        let pb = hold(&mut b, command, 0.137 / 137.0, 137);
        for j in 0..CHAMBERS {
            assert!(
                (pa[j] - pb[j]).abs() < 1e-6,
                "chamber {j}: {} vs {}",
                pa[j],
                pb[j]
            );
        }
    }

    #[test]
    fn non_finite_command_holds_the_last_valid_command() {
        let prm = default_params();
        let mut a = Actuator::new(&prm, P_MIN, P_MAX, [0.0; 6]);
        let mut b = a.clone();
        a.step([3.0e5; 6], 0.01);
        b.step([3.0e5; 6], 0.01);
        let bad = [
            f64::NAN,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NAN,
            3.0e5,
            f64::NAN,
        ];
        for _ in 0..50 {
            let pa = a.step(bad, 0.002);
            let pb = b.step([3.0e5; 6], 0.002);
            assert_eq!(pa, pb);
        }
        // Bad dt lets no time pass.
        let before = a.pressures();
        assert_eq!(a.step([1.0e6; 6], f64::NAN), before);
        assert_eq!(a.step([1.0e6; 6], -1.0), before);
    }

    proptest! {
        /// Pressure limits are never exceeded and the output is always finite, whatever the
        /// commands (finite, huge or non-finite) and steps.
        #[test]
        fn output_always_within_limits(
            initial in prop::array::uniform6(-1.0e7..1.0e7f64),
            steps in prop::collection::vec(
                (prop::array::uniform6(prop_oneof![
                    -1.0e7..1.0e7f64,
                    Just(f64::NAN),
                    Just(f64::INFINITY),
                    Just(-1.0e300),
                    Just(1.0e300),
                ]), prop_oneof![0.0..0.2f64, Just(f64::NAN), Just(-1.0), Just(1.0e9)]),
                1..60,
            ),
            lag in 0.0..0.1f64,
            rate in 1.0e3..1.0e8f64,
            band in 0.0..2.0e4f64,
        ) {
            let mut act = Actuator::new(&params(lag, rate, band), P_MIN, P_MAX, initial);
            for (command, dt) in steps {
                let p = act.step(command, dt);
                for pj in p {
                    prop_assert!(pj.is_finite() && (P_MIN..=P_MAX).contains(&pj), "{pj}");
                }
                prop_assert_eq!(p, act.pressures());
            }
        }
    }
}
