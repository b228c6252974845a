//! Commands from outside: the goals of an external run (a scenario with an `[external]` table,
//! shared/docs/scenarios.md; the `softarm/goal` service, shared/docs/wire-format.md).
//!
//! A client sends target points ([`Goal`]); the feedforward validates each one
//! ([`GoalValidator::validate`]) and answers with a [`GoalStatus`]. Accepted goals queue on an
//! [`ExternalPath`]: each is reached along a straight minimum-jerk leg
//! ([`crate::trajectory::quintic`] timing, at rest at both ends) that starts where the previous
//! leg ends, no sooner than the first setpoint not yet published, and whose peak tip speed is
//! within the run's limit. Without goals the path holds its last point, so the setpoint never
//! steps.

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use crate::config::Params;
use crate::msg::{Goal, GoalStatus};
use crate::scenario::{ReachabilityCheck, UnreachableKind};
use crate::trajectory::{Segment, Trajectory, TrajectorySample};

/// Peak speed of the quintic (minimum-jerk) profile over its mean: a leg of length d and
/// duration T peaks at `15/8 d / T` at mid-leg.
pub const QUINTIC_PEAK_OVER_MEAN: f64 = 15.0 / 8.0;

/// Longest duration a goal may ask for, s (longer is malformed).
pub const MAX_GOAL_DURATION_S: f64 = 3600.0;

/// The `client_id` of the scenario's scripted goals ([`ScriptedGoal`]); clients should use
/// another, to tell their statuses apart.
pub const SCRIPT_CLIENT_ID: u64 = 0;

/// A goal of the scenario's script: submitted, as if a client sent it, when the run reaches
/// `at_s` (in every run: `softarm simulate`, lockstep and real time alike).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScriptedGoal {
    /// Run time it is submitted, s (>= 0, non-decreasing along the script).
    pub at_s: f64,
    /// Target, base frame, m.
    pub to_m: Vector3<f64>,
    /// Time to reach it, s (default 0: as fast as the speed limit allows).
    #[serde(default)]
    pub duration_s: f64,
}

/// The `[external]` table of a scenario: the run takes its setpoints from goals
/// (shared/docs/scenarios.md).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExternalSpec {
    /// Peak tip speed of a leg, m/s (> 0): a goal that asks for more is refused.
    pub max_speed_m_s: f64,
    /// Shortest leg, s (>= 0): a goal that asks for less is refused; a fastest goal takes at
    /// least this long.
    #[serde(default = "ExternalSpec::default_min_duration_s")]
    pub min_duration_s: f64,
    /// Goals accepted and not yet reached at once (1..=64): more are refused.
    #[serde(default = "ExternalSpec::default_max_pending")]
    pub max_pending: usize,
    /// Lockstep only: how long the feedforward waits, wall-clock s, for a client to open
    /// `softarm/goal` before the run starts without one (0: do not wait). Simulated time runs
    /// much faster than a client starts.
    #[serde(default)]
    pub wait_for_client_s: f64,
    /// Scripted goals, in order of `at_s`.
    #[serde(default)]
    pub goals: Vec<ScriptedGoal>,
}

impl ExternalSpec {
    fn default_min_duration_s() -> f64 {
        0.5
    }

    fn default_max_pending() -> usize {
        8
    }
}

/// Why a goal is refused: the `reason` of its [`GoalStatus`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum GoalRefusal {
    /// A non-finite field, a negative duration or speed, or a duration above
    /// [`MAX_GOAL_DURATION_S`].
    #[error("malformed goal")]
    Malformed,
    /// The target is at or above the mount.
    #[error("target at or above the mount")]
    AboveMount,
    /// The target is beyond the arm's reach.
    #[error("target outside the workspace")]
    OutsideWorkspace,
    /// The feedforward's `f_xg` finds no equilibrium inside the pressure limits there.
    #[error("target not reachable within the pressure limits")]
    NotReachable,
    /// Faster than the run's speed limit, or shorter than its shortest leg.
    #[error("faster than the run's limit")]
    TooFast,
    /// The run is not in external mode.
    #[error("the run is not in external mode")]
    NotExternal,
    /// Too many goals pending.
    #[error("too many goals pending")]
    QueueFull,
}

impl GoalRefusal {
    /// The wire code (`GoalStatus::REASON_*`).
    pub fn code(self) -> u32 {
        match self {
            GoalRefusal::Malformed => GoalStatus::REASON_MALFORMED,
            GoalRefusal::AboveMount => GoalStatus::REASON_ABOVE_MOUNT,
            GoalRefusal::OutsideWorkspace => GoalStatus::REASON_OUTSIDE_WORKSPACE,
            GoalRefusal::NotReachable => GoalStatus::REASON_NOT_REACHABLE,
            GoalRefusal::TooFast => GoalStatus::REASON_TOO_FAST,
            GoalRefusal::NotExternal => GoalStatus::REASON_NOT_EXTERNAL,
            GoalRefusal::QueueFull => GoalStatus::REASON_QUEUE_FULL,
        }
    }
}

/// An accepted goal: the leg to it, from `from_m`, lasting `duration_s`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Leg {
    /// Where the leg starts (the end of the queued path), base frame, m.
    pub from_m: Vector3<f64>,
    /// The goal, base frame, m.
    pub to_m: Vector3<f64>,
    /// Duration of the leg, s (>= the run's shortest leg; peak speed within its limit).
    pub duration_s: f64,
}

/// Validates goals against the run's limits and the arm's reachability.
#[derive(Debug, Clone)]
pub struct GoalValidator {
    spec: ExternalSpec,
    reach: ReachabilityCheck,
}

impl GoalValidator {
    /// The validator of the run's `[external]` limits for the arm of `params` (the
    /// controller's model: the feedforward's own reachability test).
    pub fn new(params: &Params, spec: &ExternalSpec) -> Self {
        Self {
            spec: spec.clone(),
            reach: ReachabilityCheck::new(params),
        }
    }

    /// The one validation of a goal: the leg from `from_m` (where the queued path ends) to
    /// `goal.target_m` with `pending` goals not yet reached, or why not. In order: malformed
    /// (non-finite, negative, over-long), queue full (`pending >= max_pending`),
    /// unreachable ([`ReachabilityCheck`]: above the mount, outside the workspace, not
    /// reachable within the pressure limits), too fast. The leg's duration is the goal's, or
    /// if it gives none the shortest within the limits: `T = max(min_duration_s, 15/8 d /
    /// v_max)`, `v_max` the goal's max speed or else the run's, `d = |to - from|`; a goal whose
    /// duration is below that T, or whose max speed exceeds the run's, is too fast.
    pub fn validate(
        &mut self,
        goal: &Goal,
        from_m: &Vector3<f64>,
        pending: usize,
    ) -> Result<Leg, GoalRefusal> {
        let to_m = Vector3::from(goal.target_m);
        let finite = to_m.iter().all(|c| c.is_finite())
            && goal.duration_s.is_finite()
            && goal.max_speed_m_s.is_finite();
        if !finite
            || goal.duration_s < 0.0
            || goal.duration_s > MAX_GOAL_DURATION_S
            || goal.max_speed_m_s < 0.0
        {
            return Err(GoalRefusal::Malformed);
        }
        if pending >= self.spec.max_pending {
            return Err(GoalRefusal::QueueFull);
        }
        self.reach.check(&to_m).map_err(|e| match e.kind {
            UnreachableKind::NotFinite => GoalRefusal::Malformed,
            UnreachableKind::AboveMount => GoalRefusal::AboveMount,
            UnreachableKind::BeyondReach => GoalRefusal::OutsideWorkspace,
            UnreachableKind::OutsidePressureLimits => GoalRefusal::NotReachable,
        })?;
        if goal.max_speed_m_s > self.spec.max_speed_m_s {
            return Err(GoalRefusal::TooFast);
        }
        let v_max = if goal.max_speed_m_s > 0.0 {
            goal.max_speed_m_s
        } else {
            self.spec.max_speed_m_s
        };
        let d = (to_m - from_m).norm();
        let shortest = (QUINTIC_PEAK_OVER_MEAN * d / v_max).max(self.spec.min_duration_s);
        let duration_s = if goal.duration_s > 0.0 {
            // A relative tolerance: a duration computed by a client from the same formula
            // passes.
            if goal.duration_s < shortest * (1.0 - 1e-9) {
                return Err(GoalRefusal::TooFast);
            }
            goal.duration_s
        } else {
            shortest
        };
        Ok(Leg {
            from_m: *from_m,
            to_m,
            duration_s,
        })
    }
}

/// The desired tip path of an external run: the start point, then the accepted legs one after
/// the other, each a minimum-jerk move at rest at both ends; after the last it holds there.
#[derive(Debug, Clone, PartialEq)]
pub struct ExternalPath {
    start_m: Vector3<f64>,
    /// The legs by start time, run s; each ends at rest where the next starts.
    legs: Vec<(f64, Trajectory)>,
}

impl ExternalPath {
    /// A path holding `start_m` (m) until the first leg.
    pub fn new(start_m: Vector3<f64>) -> Self {
        Self {
            start_m,
            legs: Vec::new(),
        }
    }

    /// Where the path ends (the last goal, or the start point), m.
    pub fn end_position(&self) -> Vector3<f64> {
        self.legs
            .last()
            .map_or(self.start_m, |(_, l)| l.end_position())
    }

    /// Run time the last leg ends, s (`None` without legs).
    pub fn end_time(&self) -> Option<f64> {
        self.legs.last().map(|(t0, l)| t0 + l.duration())
    }

    /// Legs not yet ended at run time `t_s`.
    pub fn pending_at(&self, t_s: f64) -> usize {
        self.legs
            .iter()
            .filter(|(t0, l)| t0 + l.duration() > t_s)
            .count()
    }

    /// Appends `leg` starting at run time `t0_s` (s, not before the end of the previous leg)
    /// and returns its arrival time, s. The leg must start where the path ends
    /// ([`GoalValidator::validate`] gives such legs).
    pub fn push(&mut self, t0_s: f64, leg: &Leg) -> f64 {
        let t0 = self.end_time().map_or(t0_s, |end| t0_s.max(end));
        let segments = [Segment::Move {
            to_m: leg.to_m,
            duration_s: leg.duration_s,
        }];
        // A validated leg has finite points and a positive duration; if it had not, the path
        // holds where it is rather than take it.
        if let Ok(traj) = Trajectory::from_spec(self.end_position(), &segments) {
            self.legs.push((t0, traj));
        }
        t0 + leg.duration_s
    }

    /// The desired tip state at run time `t_s` (s): the leg under way, or at rest at the end
    /// of the last leg started (the start point before the first).
    pub fn sample(&self, t_s: f64) -> TrajectorySample {
        let i = self.legs.partition_point(|(t0, _)| *t0 <= t_s);
        match i.checked_sub(1).and_then(|j| self.legs.get(j)) {
            Some((t0, leg)) => leg.sample(t_s - t0),
            None => TrajectorySample::at_rest(self.start_m),
        }
    }

    /// Forgets the legs that ended before run time `t_s` but the last one (the path's end).
    pub fn prune_before(&mut self, t_s: f64) {
        let done = self
            .legs
            .iter()
            .take_while(|(t0, l)| t0 + l.duration() < t_s)
            .count();
        let drop = done.min(self.legs.len().saturating_sub(1));
        self.legs.drain(..drop);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec() -> ExternalSpec {
        ExternalSpec {
            max_speed_m_s: 0.1,
            min_duration_s: 0.5,
            max_pending: 3,
            wait_for_client_s: 0.0,
            goals: Vec::new(),
        }
    }

    fn validator() -> GoalValidator {
        GoalValidator::new(&Params::default_arm(), &spec())
    }

    fn goal(target_m: [f64; 3], duration_s: f64) -> Goal {
        Goal {
            seq: 1,
            client_id: 7,
            target_m,
            duration_s,
            ..Goal::default()
        }
    }

    const START: [f64; 3] = [0.0, 0.0, 0.56];
    const REACH: [f64; 3] = [0.16, 0.0, 0.53];

    fn start() -> Vector3<f64> {
        Vector3::from(START)
    }

    /// A reachable goal without a duration gets the shortest leg within the speed limit:
    /// 15/8 d / v_max, so its peak speed equals the limit.
    #[test]
    fn fastest_goal_peaks_at_the_speed_limit() {
        let leg = validator()
            .validate(&goal(REACH, 0.0), &start(), 0)
            .expect("the reach target is reachable");
        let d = (Vector3::from(REACH) - start()).norm();
        assert!((leg.duration_s - 15.0 / 8.0 * d / 0.1).abs() < 1e-12);
        assert_eq!((leg.from_m, leg.to_m), (start(), Vector3::from(REACH)));
        // The same goal 1 mm away takes the shortest leg.
        let near = [0.0, 0.0, 0.561];
        let leg = validator()
            .validate(&goal(near, 0.0), &start(), 0)
            .expect("reachable");
        assert_eq!(leg.duration_s, 0.5);
    }

    /// Malformed goals (NaN, negative, over-long) are refused as such.
    #[test]
    fn malformed_goals_are_refused() {
        let mut v = validator();
        let bad = [
            goal([f64::NAN, 0.0, 0.5], 0.0),
            goal(REACH, -1.0),
            goal(REACH, f64::INFINITY),
            goal(REACH, 2.0 * MAX_GOAL_DURATION_S),
            Goal {
                max_speed_m_s: -0.1,
                ..goal(REACH, 0.0)
            },
        ];
        for g in bad {
            assert_eq!(
                v.validate(&g, &start(), 0),
                Err(GoalRefusal::Malformed),
                "{g:?}"
            );
        }
    }

    /// Targets above the mount, beyond the arm's reach, and within reach but outside what the
    /// pressure limits hold are refused with their own reasons, as the load-time check of a
    /// scenario's waypoints refuses them.
    #[test]
    fn unreachable_goals_are_refused_with_their_reason() {
        let mut v = validator();
        let cases = [
            ([0.0, 0.0, -0.1], GoalRefusal::AboveMount),
            ([0.0, 0.0, 1.5], GoalRefusal::OutsideWorkspace),
            ([0.0, 0.0, 0.3], GoalRefusal::NotReachable),
        ];
        for (target, why) in cases {
            assert_eq!(
                v.validate(&goal(target, 0.0), &start(), 0),
                Err(why),
                "{target:?}"
            );
        }
        // A refusal leaves the validator usable.
        assert!(v.validate(&goal(REACH, 0.0), &start(), 0).is_ok());
    }

    /// A goal that asks for more speed than the run allows, or less time than the shortest
    /// leg, is refused as too fast; at the limit it is accepted.
    #[test]
    fn goals_over_the_speed_limit_are_refused_as_too_fast() {
        let mut v = validator();
        let d = (Vector3::from(REACH) - start()).norm();
        let shortest = 15.0 / 8.0 * d / 0.1;
        assert_eq!(
            v.validate(&goal(REACH, 0.9 * shortest), &start(), 0),
            Err(GoalRefusal::TooFast)
        );
        assert_eq!(
            v.validate(&goal([0.0, 0.0, 0.561], 0.4), &start(), 0),
            Err(GoalRefusal::TooFast)
        );
        let fast = Goal {
            max_speed_m_s: 0.2,
            ..goal(REACH, 0.0)
        };
        assert_eq!(v.validate(&fast, &start(), 0), Err(GoalRefusal::TooFast));
        assert_eq!(
            v.validate(&goal(REACH, shortest), &start(), 0)
                .map(|l| l.duration_s),
            Ok(shortest)
        );
        let slow = Goal {
            max_speed_m_s: 0.05,
            ..goal(REACH, 0.0)
        };
        assert_eq!(
            v.validate(&slow, &start(), 0).map(|l| l.duration_s),
            Ok(2.0 * shortest)
        );
    }

    #[test]
    fn a_full_queue_refuses_goals() {
        assert_eq!(
            validator().validate(&goal(REACH, 0.0), &start(), 3),
            Err(GoalRefusal::QueueFull)
        );
    }

    #[test]
    fn refusal_codes_are_the_wire_codes() {
        let all = [
            GoalRefusal::Malformed,
            GoalRefusal::AboveMount,
            GoalRefusal::OutsideWorkspace,
            GoalRefusal::NotReachable,
            GoalRefusal::TooFast,
            GoalRefusal::NotExternal,
            GoalRefusal::QueueFull,
        ];
        let codes: Vec<u32> = all.iter().map(|r| r.code()).collect();
        assert_eq!(codes, (1..=7).collect::<Vec<u32>>());
    }

    /// The path holds its start, then runs the legs one after the other: continuous position,
    /// at rest at every goal, and no faster than each leg's 15/8 d / T.
    #[test]
    fn path_runs_legs_in_turn_and_holds_between() {
        let mut p = ExternalPath::new(start());
        let a = Vector3::from(REACH);
        let b = Vector3::new(0.1, 0.0, 0.57);
        let t1 = p.push(
            1.0,
            &Leg {
                from_m: start(),
                to_m: a,
                duration_s: 2.0,
            },
        );
        // Pushed while the first leg runs: it starts when that one ends.
        let t2 = p.push(
            1.5,
            &Leg {
                from_m: a,
                to_m: b,
                duration_s: 1.0,
            },
        );
        assert_eq!((t1, t2), (3.0, 4.0));
        assert_eq!(p.sample(0.5).position, start());
        assert_eq!(p.sample(3.0).position, a);
        assert_eq!(p.sample(3.0).velocity, Vector3::zeros());
        assert_eq!(p.sample(9.0).position, b);
        assert_eq!(
            (p.pending_at(2.0), p.pending_at(3.5), p.pending_at(4.0)),
            (2, 1, 0)
        );
        let mut last = p.sample(0.0).position;
        let mut t = 0.0;
        while t < 5.0 {
            t += 1e-3;
            let s = p.sample(t);
            let peak = if t < 3.0 {
                (a - start()).norm() / 2.0
            } else {
                (b - a).norm()
            };
            assert!(s.velocity.norm() <= 15.0 / 8.0 * peak + 1e-9, "t {t}");
            assert!((s.position - last).norm() < 1e-3, "a step at t {t}");
            last = s.position;
        }
        p.prune_before(10.0);
        assert_eq!(p.sample(10.0).position, b);
        assert_eq!(p.end_position(), b);
    }
}
