//! The feedforward as a node: for every control tick k the setpoint of trajectory time
//! `(k - pre-roll) / rate` (the start point held during the pre-roll), computed ahead of the
//! tick and published with the tick's time (off the critical path).

use super::{Result, convert};
use crate::config::Params;
use crate::control::feedforward::{Feedforward, Setpoint as StageSetpoint};
use crate::msg::Setpoint;
use crate::scenario::{OPEN_LOOP_CHAMBERS, OpenLoop, Scenario};
use crate::time::TickPlan;
use crate::trajectory::Trajectory;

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
            let mut sp = self.ff.setpoint(t_run, &self.trajectory.sample(t_run));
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

    /// Skips to tick `k` (a real-time start: ticks already past are of no use).
    pub fn skip_to(&mut self, k: u64) {
        self.next = self.next.max(k);
    }

    /// The next tick whose setpoint is not computed yet.
    pub fn next_tick(&self) -> u64 {
        self.next
    }
}
