//! The feedforward as a node: for every control tick k the setpoint of trajectory time
//! `(k - pre-roll) / rate` (the start point held during the pre-roll), computed ahead of the
//! tick and published with the tick's time (off the critical path).
//!
//! In an external run (a scenario with an `[external]` table) the desired tip follows goals
//! instead of the trajectory ([`crate::goal`]): [`FeedforwardNode::on_goal`] validates a
//! client's goal and queues its leg from the first tick not yet computed, the scenario's
//! scripted goals are submitted the same way when the run reaches their time, and every goal
//! gets a [`GoalStatus`] ([`FeedforwardNode::take_statuses`]). Without goals the setpoint holds
//! the last one. In any other run a goal is refused as not external.

use super::{Result, convert};
use crate::config::Params;
use crate::control::feedforward::{Feedforward, Setpoint as StageSetpoint};
use crate::goal::{ExternalPath, GoalRefusal, GoalValidator, SCRIPT_CLIENT_ID, ScriptedGoal};
use crate::msg::{Goal, GoalStatus, Setpoint};
use crate::scenario::{OPEN_LOOP_CHAMBERS, OpenLoop, Scenario};
use crate::time::TickPlan;
use crate::trajectory::{Trajectory, TrajectorySample};

/// Statuses kept for [`FeedforwardNode::take_statuses`] at most (the oldest are dropped).
pub const STATUS_BACKLOG: usize = 256;

/// The goal side of an external run.
#[derive(Debug, Clone)]
struct External {
    path: ExternalPath,
    validator: GoalValidator,
    script: Vec<ScriptedGoal>,
    /// Scripted goals already submitted.
    scripted: usize,
    /// Whether the lockstep feedforward waits for a client, and how long (wall-clock s).
    wait_for_client_s: f64,
}

/// How many ticks ahead of the clock setpoints are published by default (at most 500: the
/// setpoint service keeps 512 for late subscribers).
pub const DEFAULT_LEAD: u64 = 200;

/// The feedforward node (see the module docs).
#[derive(Debug, Clone)]
pub struct FeedforwardNode {
    ff: Feedforward,
    trajectory: Trajectory,
    plan: TickPlan,
    next: u64,
    /// The scenario's open-loop schedule and the start pressures it begins from.
    open_loop: Option<(OpenLoop, [f64; OPEN_LOOP_CHAMBERS])>,
    external: Option<External>,
    statuses: std::collections::VecDeque<GoalStatus>,
    status_seq: u64,
}

impl FeedforwardNode {
    /// The feedforward of the scenario (model, obstacles) on `plan`'s ticks. Its first call is
    /// the start point (`FeedforwardNode::start_setpoint`): it warm-starts the solver.
    pub fn new(params: &Params, scenario: &Scenario, plan: TickPlan) -> Self {
        let mut node = Self {
            ff: Feedforward::new(
                params,
                scenario.obstacles.clone(),
                scenario.controller.feedforward.into(),
            ),
            trajectory: scenario.trajectory().clone(),
            plan,
            next: 0,
            open_loop: None,
            external: scenario.external.as_ref().map(|spec| External {
                path: ExternalPath::new(scenario.trajectory().start_position()),
                validator: GoalValidator::new(params, spec),
                script: spec.goals.clone(),
                scripted: 0,
                wait_for_client_s: spec.wait_for_client_s,
            }),
            statuses: std::collections::VecDeque::new(),
            status_seq: 0,
        };
        let start = node.start_setpoint();
        if let (Some(ol), Ok(p0)) = (
            &scenario.open_loop,
            <[f64; OPEN_LOOP_CHAMBERS]>::try_from(start.p_ff_pa.as_slice()),
        ) {
            node.open_loop = Some((ol.clone(), p0));
        }
        node
    }

    /// The start point's setpoint (trajectory time 0), which also warm-starts the solver; the
    /// plant starts at rest under its pressures.
    fn start_setpoint(&mut self) -> StageSetpoint {
        self.ff.setpoint(0.0, &self.trajectory.sample(0.0))
    }

    /// The start point's setpoint of a fresh node of this scenario (the plant's start).
    pub fn start_of(params: &Params, scenario: &Scenario) -> StageSetpoint {
        let mut ff = Feedforward::new(
            params,
            scenario.obstacles.clone(),
            scenario.controller.feedforward.into(),
        );
        ff.setpoint(0.0, &scenario.trajectory().sample(0.0))
    }

    /// The setpoints of ticks `next..=upto`, stamped `t_ns`, each for the tick time
    /// `tick_ns(k)`; in tick order.
    pub fn setpoints_until(
        &mut self,
        upto: u64,
        t_ns: u64,
        tick_ns: impl Fn(u64) -> u64,
    ) -> Result<Vec<Setpoint>> {
        let mut out = Vec::new();
        while self.next <= upto {
            let k = self.next;
            let t_run = self.plan.t_run_s(k);
            self.submit_script(t_run, t_ns, &tick_ns);
            let desired = self.desired(t_run);
            let mut sp = self.ff.setpoint(t_run, &desired);
            // An open-loop run: the schedule's pressures in place of the feedforward's.
            if let Some((ol, p0)) = &self.open_loop {
                let p = ol.pressures_at(t_run, p0);
                sp.p_ff_pa.iter_mut().zip(p).for_each(|(d, s)| *d = s);
            }
            out.push(convert::setpoint(k, t_ns, tick_ns(k), &sp)?);
            self.next += 1;
        }
        Ok(out)
    }

    /// The desired tip state at run time `t_run` (s): the goals' path in an external run, else
    /// the scenario's trajectory.
    fn desired(&self, t_run: f64) -> TrajectorySample {
        match &self.external {
            Some(ext) => ext.path.sample(t_run),
            None => self.trajectory.sample(t_run),
        }
    }

    /// Submits the scripted goals due by run time `t_run` (s).
    fn submit_script(&mut self, t_run: f64, t_ns: u64, tick_ns: &impl Fn(u64) -> u64) {
        loop {
            let Some(ext) = &mut self.external else {
                return;
            };
            let Some(g) = ext.script.get(ext.scripted).copied() else {
                return;
            };
            if g.at_s > t_run {
                return;
            }
            ext.scripted += 1;
            let goal = Goal {
                seq: ext.scripted as u64,
                t_ns,
                client_id: SCRIPT_CLIENT_ID,
                target_m: [g.to_m.x, g.to_m.y, g.to_m.z],
                duration_s: g.duration_s,
                max_speed_m_s: 0.0,
            };
            self.submit(&goal, t_ns, tick_ns);
        }
    }

    /// A client's goal, received at `t_ns` (the stamp of its status): validated and, if
    /// accepted, queued from the first tick not yet computed (`tick_ns(k)` is tick k's time
    /// stamp, as in [`Self::setpoints_until`]). Returns its status, which is also kept for
    /// [`Self::take_statuses`].
    pub fn on_goal(&mut self, goal: &Goal, t_ns: u64, tick_ns: impl Fn(u64) -> u64) -> GoalStatus {
        self.submit(goal, t_ns, &tick_ns)
    }

    fn submit(&mut self, goal: &Goal, t_ns: u64, tick_ns: &impl Fn(u64) -> u64) -> GoalStatus {
        let mut status = GoalStatus {
            seq: self.status_seq,
            t_ns,
            client_id: goal.client_id,
            goal_seq: goal.seq,
            target_m: goal.target_m,
            status: GoalStatus::REFUSED,
            ..GoalStatus::default()
        };
        self.status_seq += 1;
        // Legs start at the first tick whose setpoint is not computed yet, never in the
        // pre-roll.
        let t_now = self.plan.t_run_s(self.next).max(0.0);
        let outcome = match &mut self.external {
            None => Err(GoalRefusal::NotExternal),
            Some(ext) => {
                let from = ext.path.end_position();
                let pending = ext.path.pending_at(t_now);
                ext.validator.validate(goal, &from, pending).map(|mut leg| {
                    // Whole ticks (rounded up: no faster), so the leg ends on a tick.
                    leg.duration_s =
                        (leg.duration_s * self.plan.rate_hz).ceil() / self.plan.rate_hz;
                    ext.path.prune_before(t_now);
                    let t0 = ext.path.end_time().map_or(t_now, |end| end.max(t_now));
                    let t1 = ext.path.push(t0, &leg);
                    (t0, t1)
                })
            }
        };
        let tick_of_run = |t: f64| self.plan.preroll + (t * self.plan.rate_hz).round() as u64;
        match outcome {
            Ok((t0, t1)) => {
                status.status = GoalStatus::ACCEPTED;
                status.t_start_ns = tick_ns(tick_of_run(t0));
                status.t_arrival_ns = tick_ns(tick_of_run(t1));
                tracing::info!(
                    client_id = goal.client_id,
                    goal_seq = goal.seq,
                    t_start_s = t0,
                    t_arrival_s = t1,
                    "goal accepted"
                );
            }
            Err(why) => {
                status.reason = why.code();
                tracing::warn!(
                    client_id = goal.client_id,
                    goal_seq = goal.seq,
                    target_m = ?goal.target_m,
                    reason = %why,
                    "goal refused"
                );
            }
        }
        if self.statuses.len() >= STATUS_BACKLOG {
            self.statuses.pop_front();
        }
        self.statuses.push_back(status);
        status
    }

    /// The statuses of the goals handled since the last call, in order.
    pub fn take_statuses(&mut self) -> Vec<GoalStatus> {
        self.statuses.drain(..).collect()
    }

    /// Lockstep: how long to wait for a goal client before the run starts, wall-clock s (0
    /// outside an external run, or when its scenario does not wait).
    pub fn wait_for_client_s(&self) -> f64 {
        self.external.as_ref().map_or(0.0, |e| e.wait_for_client_s)
    }

    /// Skips to tick `k` (a real-time start: ticks already past are of no use).
    pub fn skip_to(&mut self, k: u64) {
        self.next = self.next.max(k);
    }

    /// The next tick whose setpoint is not computed yet.
    pub fn next_tick(&self) -> u64 {
        self.next
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;
    use std::path::Path;

    const EXTERNAL: &str = include_str!("../../../../launch/scenarios/external.toml");
    const START: [f64; 3] = [0.0, 0.0, 0.56];
    const REACH: [f64; 3] = [0.16, 0.0, 0.53];
    const RATE_HZ: f64 = 1000.0;

    fn node(text: &str, duration_s: f64) -> (FeedforwardNode, TickPlan) {
        let sc = match Scenario::from_toml_str(text, Path::new("external.toml")) {
            Ok(s) => s,
            Err(e) => panic!("{e}"),
        };
        let plan = TickPlan::new(RATE_HZ, duration_s);
        (
            FeedforwardNode::new(&Params::default_arm(), &sc, plan),
            plan,
        )
    }

    fn goal(seq: u64, target_m: [f64; 3]) -> Goal {
        Goal {
            seq,
            client_id: 3,
            target_m,
            ..Goal::default()
        }
    }

    fn run(ff: &mut FeedforwardNode, plan: &TickPlan, upto: u64) -> Vec<Setpoint> {
        ff.setpoints_until(upto.min(plan.last_tick), 0, |k| plan.t_ns(k))
            .expect("setpoints")
    }

    fn x_d(sp: &Setpoint) -> Vector3<f64> {
        Vector3::from(sp.x_d_m)
    }

    /// Accepted goals move the setpoint, from the first tick not yet computed, along a path
    /// that never steps and never exceeds the run's speed limit (0.15 m/s), and arrive at the
    /// tick the status announced; the next goal starts where the last one ended.
    #[test]
    fn accepted_goals_move_the_setpoint_along_a_rate_limited_path() {
        let (mut ff, plan) = node(EXTERNAL, 10.0);
        let mut sps = run(&mut ff, &plan, plan.preroll + 500);
        let s1 = ff.on_goal(&goal(1, REACH), 11, |k| plan.t_ns(k));
        let s2 = ff.on_goal(&goal(2, [0.1, 0.0, 0.57]), 12, |k| plan.t_ns(k));
        assert!(s1.accepted() && s2.accepted(), "{s1:?} {s2:?}");
        assert_eq!((s1.client_id, s1.goal_seq, s1.t_ns), (3, 1, 11));
        assert_eq!(s1.t_start_ns, plan.t_ns(plan.preroll + 501));
        assert_eq!(s2.t_start_ns, s1.t_arrival_ns);
        assert_eq!(ff.take_statuses(), vec![s1, s2]);
        sps.extend(run(&mut ff, &plan, plan.last_tick));
        assert_eq!(sps.len() as u64, plan.last_tick + 1);
        let at = |t_ns: u64| {
            sps.iter()
                .find(|s| s.t_setpoint_ns == t_ns)
                .map(x_d)
                .expect("a setpoint of that tick")
        };
        assert_eq!(at(s1.t_start_ns), Vector3::from(START));
        let near = |a: Vector3<f64>, b: [f64; 3]| (a - Vector3::from(b)).norm() < 1e-9;
        assert!(near(at(s1.t_arrival_ns), REACH));
        assert!(near(at(s2.t_arrival_ns), [0.1, 0.0, 0.57]));
        for w in sps.windows(2) {
            let v = (x_d(&w[1]) - x_d(&w[0])).norm() * RATE_HZ;
            assert!(v <= 0.15 + 1e-9, "{v} m/s at {}", w[1].t_setpoint_ns);
            assert!(Vector3::from(w[1].xd_d_m_s).norm() <= 0.15 + 1e-9);
        }
        assert_eq!(x_d(&sps[sps.len() - 1]), Vector3::new(0.1, 0.0, 0.57));
        assert!(
            sps.iter()
                .all(|s| s.flags & Setpoint::FLAG_UNREACHABLE == 0)
        );
    }

    /// A refused goal leaves the setpoint where it was, and its status carries the reason.
    #[test]
    fn refused_goals_do_not_move_the_setpoint() {
        let (mut ff, plan) = node(EXTERNAL, 3.0);
        let mut sps = run(&mut ff, &plan, plan.preroll + 100);
        let cases = [
            (goal(1, [0.0, 0.0, -0.2]), GoalStatus::REASON_ABOVE_MOUNT),
            (
                goal(2, [0.9, 0.0, 0.5]),
                GoalStatus::REASON_OUTSIDE_WORKSPACE,
            ),
            (goal(3, [f64::NAN, 0.0, 0.5]), GoalStatus::REASON_MALFORMED),
            (
                Goal {
                    duration_s: 0.2,
                    ..goal(4, REACH)
                },
                GoalStatus::REASON_TOO_FAST,
            ),
        ];
        for (g, reason) in cases {
            let s = ff.on_goal(&g, 0, |k| plan.t_ns(k));
            assert_eq!(
                (s.status, s.reason, s.goal_seq),
                (GoalStatus::REFUSED, reason, g.seq)
            );
            assert_eq!((s.t_start_ns, s.t_arrival_ns), (0, 0));
        }
        sps.extend(run(&mut ff, &plan, plan.last_tick));
        assert!(sps.iter().all(|s| x_d(s) == Vector3::from(START)));
    }

    /// Outside an external run every goal is refused as such and the trajectory runs as before.
    #[test]
    fn goals_are_refused_outside_an_external_run() {
        let sc = Scenario::load_named("reach").expect("reach");
        let plan = TickPlan::new(RATE_HZ, 4.0);
        let mut ff = FeedforwardNode::new(&Params::default_arm(), &sc, plan);
        let s = ff.on_goal(&goal(1, REACH), 0, |k| plan.t_ns(k));
        assert_eq!(
            (s.status, s.reason),
            (GoalStatus::REFUSED, GoalStatus::REASON_NOT_EXTERNAL)
        );
        let sps = run(&mut ff, &plan, plan.last_tick);
        assert_eq!(x_d(&sps[sps.len() - 1]), Vector3::from(REACH));
    }

    /// The scenario's scripted goals are submitted when the run reaches their time, as a
    /// client's would be: a refused one (above the mount) does not move the tip, the next
    /// accepted one does; two nodes give the same setpoints.
    #[test]
    fn scripted_goals_are_submitted_at_their_time() {
        let text = EXTERNAL.replace(
            "wait_for_client_s = 60.0",
            "wait_for_client_s = 0.0\n\
             goals = [{ at_s = 0.5, to_m = [0.0, 0.0, -0.1] },\n\
                      { at_s = 1.0, to_m = [0.16, 0.0, 0.53], duration_s = 2.5 }]",
        );
        let (mut ff, plan) = node(&text, 5.0);
        let sps = run(&mut ff, &plan, plan.last_tick);
        let st = ff.take_statuses();
        assert_eq!(st.len(), 2);
        assert_eq!(
            (st[0].reason, st[0].client_id),
            (GoalStatus::REASON_ABOVE_MOUNT, 0)
        );
        assert!(st[1].accepted());
        assert_eq!(st[1].t_start_ns, plan.t_ns(plan.preroll + 1000));
        assert_eq!(st[1].t_arrival_ns, plan.t_ns(plan.preroll + 3500));
        let k_arrive = (plan.preroll + 3500) as usize;
        assert!(
            sps[..=(plan.preroll + 1000) as usize]
                .iter()
                .all(|s| x_d(s) == Vector3::from(START))
        );
        assert!((x_d(&sps[k_arrive]) - Vector3::from(REACH)).norm() < 1e-9);
        assert_eq!(x_d(&sps[sps.len() - 1]), Vector3::from(REACH));
        let (mut again, _) = node(&text, 5.0);
        assert_eq!(run(&mut again, &plan, plan.last_tick), sps);
    }
}
