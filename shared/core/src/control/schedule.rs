//! Gain scheduling on lost authority: the controller's own evidence that the arm is blocked.
//!
//! The plain collision run (paper Fig. 13) has a contact-blind feedforward: nothing tells the
//! controller that the arm is pinned on an obstacle. What it does see is that its command
//! saturates and stays saturated (a chamber held at p_min while the tip error persists): the
//! loop has lost authority in some direction. Pressing on with the free-arm gains then only
//! drives the arm harder into, and around, the obstacle, where its camera-delayed loop
//! oscillates. [`AuthoritySchedule`] switches to the softer contact gains once the command has
//! saturated for `block_after_s` without a break, and back once it has stayed unsaturated for
//! `release_after_s`. A saturated tick counts only as evidence of a pinned arm
//! ([`Evidence`]):
//! - with the tip at least `min_error_m` from its setpoint: a pinned arm is far from it (the
//!   obstacle's depth), a free arm that touches a pressure limit in a fast move is not
//!   (shared/docs/model.md, section 9.5);
//! - unless the tip is faster than `max_speed_m_s` while its setpoint moves: an obstacle holds
//!   a pinned tip, while a free arm that lags a fast move (a soft arm in the swing) saturates
//!   with its tip at speed (section 9.9). A fast tip with its setpoint at rest still counts:
//!   an arm that oscillates above the loop's notch calms with the softer preset;
//! - while the resonance watch does not see the arm oscillate: an oscillation's saturation is
//!   not a pinned arm's (section 9.8).
//!
//! It uses no knowledge of the obstacles.

use serde::{Deserialize, Serialize};

use crate::config::{RangeResult, Validator};

/// Settings of the schedule, the `[authority_schedule]` table of `launch/control.toml`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AuthorityScheduleParams {
    /// The preset of `[presets]` used while blocked.
    pub preset: super::PresetName,
    /// Unbroken saturation after which the contact preset is used, s (0.01). Range [0, 10].
    pub block_after_s: f64,
    /// Unbroken time without saturation after which the run's preset is used again, s (1.0).
    /// Range [0, 100].
    pub release_after_s: f64,
    /// A saturated tick counts only while the tip is at least this far from its setpoint, m
    /// (0.015; 0: every saturated tick). Range [0, 1].
    #[serde(default)]
    pub min_error_m: f64,
    /// A saturated tick does not count while the tip's estimated speed is at least this and
    /// its setpoint moves, m/s (0.15; absent: it counts at any speed). Range [0.01, 10].
    #[serde(default)]
    pub max_speed_m_s: Option<f64>,
}

/// What one control tick tells the schedule.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Evidence {
    /// The command saturated at this tick.
    pub saturated: bool,
    /// The tip's distance from its setpoint, m (non-finite: far).
    pub error_m: f64,
    /// The tip's estimated speed, m/s (non-finite: slow).
    pub speed_m_s: f64,
    /// The setpoint's speed, m/s (0: it holds).
    pub setpoint_speed_m_s: f64,
    /// The resonance watch sees the arm oscillate
    /// ([`crate::control::resonance::ResonanceWatch::oscillating`]).
    pub oscillating: bool,
}

impl Evidence {
    /// Evidence of a saturated (`saturated`) or free tick with the tip `error_m` from its
    /// setpoint, at rest and not oscillating.
    pub fn at_rest(saturated: bool, error_m: f64) -> Self {
        Self {
            saturated,
            error_m,
            speed_m_s: 0.0,
            setpoint_speed_m_s: 0.0,
            oscillating: false,
        }
    }
}

impl AuthorityScheduleParams {
    /// Checks the ranges; errors name `authority_schedule.<key>` (the preset's name is
    /// checked when it is read, and against `[presets]` by the controller settings).
    pub fn validate(&self) -> RangeResult<()> {
        let v = Validator::new("authority_schedule");
        v.within("block_after_s", self.block_after_s, 0.0, 10.0)?;
        v.within("release_after_s", self.release_after_s, 0.0, 100.0)?;
        v.within("min_error_m", self.min_error_m, 0.0, 1.0)?;
        if let Some(speed) = self.max_speed_m_s {
            v.within("max_speed_m_s", speed, 0.01, 10.0)?;
        }
        Ok(())
    }
}

/// The schedule's state: blocked or free, with the time spent in the current saturation
/// state.
///
/// ```
/// # use softarm_core::control::schedule::{AuthoritySchedule, AuthorityScheduleParams, Evidence};
/// let mut s = AuthoritySchedule::new(AuthorityScheduleParams {
///     preset: "blocked".parse().expect("a preset name"),
///     block_after_s: 0.01,
///     release_after_s: 0.5,
///     min_error_m: 0.015,
///     max_speed_m_s: Some(0.15),
/// });
/// for _ in 0..10 {
///     s.step(&Evidence::at_rest(true, 1.0), 1e-3);
/// }
/// assert!(s.blocked());
/// // A short break in the saturation does not release it.
/// for _ in 0..100 {
///     s.step(&Evidence::at_rest(false, 1.0), 1e-3);
/// }
/// assert!(s.blocked());
/// ```
#[derive(Debug, Clone, PartialEq)]
pub struct AuthoritySchedule {
    params: AuthorityScheduleParams,
    blocked: bool,
    saturated: bool,
    held_s: f64,
}

impl AuthoritySchedule {
    /// A free schedule.
    pub fn new(params: AuthorityScheduleParams) -> Self {
        Self {
            params,
            blocked: false,
            saturated: false,
            held_s: 0.0,
        }
    }

    /// True while the contact gains apply.
    pub fn blocked(&self) -> bool {
        self.blocked
    }

    /// Records a tick of length `dt_s` (s) and what it showed; returns
    /// [`AuthoritySchedule::blocked`] after it. A saturated tick counts as unsaturated with the
    /// tip nearer than `min_error_m` (a non-finite error counts as far), faster than
    /// `max_speed_m_s` while the setpoint moves (a non-finite speed counts as slow), or
    /// oscillating.
    pub fn step(&mut self, tick: &Evidence, dt_s: f64) -> bool {
        let near = tick.error_m.is_finite() && tick.error_m < self.params.min_error_m;
        let moving = self
            .params
            .max_speed_m_s
            .is_some_and(|v| tick.speed_m_s.is_finite() && tick.speed_m_s >= v)
            && tick.setpoint_speed_m_s > 0.0;
        let saturated = tick.saturated && !near && !moving && !tick.oscillating;
        if saturated == self.saturated {
            self.held_s += dt_s.max(0.0);
        } else {
            self.saturated = saturated;
            self.held_s = dt_s.max(0.0);
        }
        if saturated && self.held_s >= self.params.block_after_s - 1e-12 {
            self.blocked = true;
        }
        if !saturated && self.held_s >= self.params.release_after_s - 1e-12 {
            self.blocked = false;
        }
        self.blocked
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn schedule() -> AuthoritySchedule {
        AuthoritySchedule::new(AuthorityScheduleParams {
            preset: "blocked".parse().expect("a preset name"),
            block_after_s: 0.01,
            release_after_s: 0.5,
            min_error_m: 0.015,
            max_speed_m_s: Some(0.15),
        })
    }

    /// Saturation shorter than `block_after_s`, however often, does not block.
    #[test]
    fn brief_saturations_do_not_block() {
        let mut s = schedule();
        for k in 0..10_000 {
            assert!(
                !s.step(&Evidence::at_rest(k % 10 < 5, 1.0), 1e-3),
                "tick {k}"
            );
        }
    }

    /// Blocked after an unbroken saturation; released only after an unbroken free spell.
    #[test]
    fn blocks_and_releases_with_hysteresis() {
        let mut s = schedule();
        for _ in 0..9 {
            assert!(!s.step(&Evidence::at_rest(true, 1.0), 1e-3));
        }
        assert!(s.step(&Evidence::at_rest(true, 1.0), 1e-3));
        // Flicker keeps it blocked.
        for k in 0..5_000 {
            assert!(s.step(&Evidence::at_rest(k % 100 == 0, 1.0), 1e-3));
        }
        for _ in 0..499 {
            s.step(&Evidence::at_rest(false, 1.0), 1e-3);
        }
        assert!(
            !s.step(&Evidence::at_rest(false, 1.0), 1e-3),
            "released after 0.5 s free"
        );
    }

    /// A saturated command with the tip near its setpoint (a free arm touching a pressure
    /// limit in a fast move) never blocks; the same saturation far from it does.
    #[test]
    fn saturation_near_the_setpoint_does_not_block() {
        let mut s = schedule();
        for _ in 0..1000 {
            assert!(!s.step(&Evidence::at_rest(true, 0.010), 1e-3));
        }
        assert!(!s.step(&Evidence::at_rest(true, f64::NAN), 1e-3));
        for _ in 0..9 {
            s.step(&Evidence::at_rest(true, 0.020), 1e-3);
        }
        assert!(s.blocked(), "blocked after 10 ms saturated 20 mm off");
        let mut p = s.params.clone();
        p.min_error_m = -0.1;
        assert!(p.validate().is_err());
    }

    /// A saturated tick far from the setpoint counts only with the tip slow (held by an
    /// obstacle) or its setpoint at rest, and not oscillating: a soft arm that lags a fast
    /// move saturates with its tip at speed, and its saturation does not block.
    #[test]
    fn a_fast_or_oscillating_tip_is_not_pinned() {
        let fast = Evidence {
            speed_m_s: 0.3,
            setpoint_speed_m_s: 0.2,
            ..Evidence::at_rest(true, 0.030)
        };
        let oscillating = Evidence {
            oscillating: true,
            ..Evidence::at_rest(true, 0.030)
        };
        let mut s = schedule();
        for _ in 0..1000 {
            assert!(!s.step(&fast, 1e-3));
            assert!(!s.step(&oscillating, 1e-3));
        }
        let slow = Evidence {
            speed_m_s: 0.1,
            ..fast
        };
        for _ in 0..10 {
            s.step(&slow, 1e-3);
        }
        assert!(
            s.blocked(),
            "blocked after 10 ms saturated, slow, 30 mm off"
        );
        // A fast tip whose setpoint holds is not lagging a move: it counts.
        let mut at_rest = schedule();
        let holding = Evidence {
            setpoint_speed_m_s: 0.0,
            ..fast
        };
        for _ in 0..10 {
            at_rest.step(&holding, 1e-3);
        }
        assert!(at_rest.blocked(), "blocked: fast, its setpoint at rest");
        // Without a speed bound speed does not matter; a bound out of range is refused.
        let mut p = s.params.clone();
        p.max_speed_m_s = None;
        let mut unbounded = AuthoritySchedule::new(p.clone());
        for _ in 0..10 {
            unbounded.step(&fast, 1e-3);
        }
        assert!(unbounded.blocked());
        p.max_speed_m_s = Some(0.0);
        assert!(p.validate().is_err());
    }
}
