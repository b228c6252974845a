//! The sliding mode controller as a node: state estimates and setpoints in, pressure commands
//! out ([`crate::control::controller::Controller`]).
//!
//! Per control tick at `now_ns` the node takes the newest setpoint not later than now (older
//! ones are dropped) and the latest usable estimate, extrapolated to the tick by the
//! controller, and computes one command carrying the estimate's per-hop stamps. It is silent
//! until it has both.
//!
//! The state watch: an estimate is used if it is finite and plausible
//! ([`watchdog::check_state`]) and, once the node has had a fresh estimate, not flagged stale by
//! the estimator (before the first frame the estimator publishes the start pose flagged stale,
//! and the smc holds the arm with it). The watchdog trips on a stale or invalid estimate and
//! when none came for the timeout (a missed deadline); while tripped, the node sends a safe
//! command (`FLAG_SAFE`, the setpoint's feedforward pressures for information) at every tick
//! instead of its law, and pressure-io goes to its safe pressures. The next fresh estimate ends
//! the trip. Setpoints that fail [`watchdog::check_setpoint`] are dropped and counted.
//!
//! A run that starts vented ([`SmcNode::with_start`]) runs the start sequence of
//! [`super::start`] before the law: the ramp from vented to the setpoint's feedforward, the
//! hold until the camera's tip has settled, then the loop closes; a start that times out sends
//! safe commands for the rest of the run.

use std::collections::BTreeMap;
use std::time::Duration;

use super::start::{StartSequence, StartStep};
use super::watchdog::{self, Cause, Watchdog};
use super::{NodeError, Result, convert};
use crate::config::{Params, StartParams};
use crate::control::controller::Controller;
use crate::control::{ControlConfig, PresetName};
use crate::msg::{CHAMBERS, PressureCommand, Setpoint, StateEstimate, service_names};
use crate::scenario::ControllerMode;
use crate::time::{Clock, TickPlan};

/// The smc node (see the module docs).
#[derive(Debug, Clone)]
pub struct SmcNode {
    ctrl: Controller,
    clock: Clock,
    plan: TickPlan,
    watch: StateWatch,
    /// Setpoints by the tick time they are for.
    held: BTreeMap<u64, Setpoint>,
    /// The latest usable estimate and when it was received.
    latest: Option<(StateEstimate, u64)>,
    last_tick_ns: Option<u64>,
    seq: u64,
    /// The start sequence of a vented start, until the loop closes.
    start: Option<StartSequence>,
}

impl SmcNode {
    /// The controller of `params` and `control` with gain preset `preset` in `mode`, on the
    /// ticks of `plan`, its watchdog tripping after `state_timeout` without a usable estimate.
    pub fn new(
        params: &Params,
        control: &ControlConfig,
        preset: &PresetName,
        mode: ControllerMode,
        plan: TickPlan,
        state_timeout: Duration,
        clock: Clock,
    ) -> Result<Self> {
        let ctrl = Controller::from_config(params, control, preset, mode.into())?;
        Ok(Self {
            ctrl,
            clock,
            plan,
            watch: StateWatch::new(state_timeout),
            held: BTreeMap::new(),
            latest: None,
            last_tick_ns: None,
            seq: 0,
            start: None,
        })
    }

    /// This node starting from vented valves at `vented_pa` with the start sequence of
    /// `settings` ([`super::start`]) before its law.
    pub fn with_start(mut self, settings: StartParams, vented_pa: f64) -> Self {
        self.start = Some(StartSequence::new(settings, vented_pa));
        self
    }

    /// The start sequence, if the run starts vented.
    pub fn start_sequence(&self) -> Option<&StartSequence> {
        self.start.as_ref()
    }

    /// The state timeout (the deadline a real-time driver attaches to the state listener).
    pub fn timeout(&self) -> Duration {
        self.watch.timeout()
    }

    /// Takes a setpoint (a bad one is dropped and counted).
    pub fn on_setpoint(&mut self, sp: &Setpoint) {
        if self.watch.setpoint_ok(sp) {
            self.held.insert(sp.t_setpoint_ns, *sp);
        }
    }

    /// Whether the setpoint for the tick at `t_ns` is held (a lockstep driver waits for it).
    pub fn has_setpoint_for(&self, t_ns: u64) -> bool {
        self.held.contains_key(&t_ns)
    }

    /// Takes estimate `s` received at `now_ns`: the watch judges it; a usable one becomes the
    /// latest.
    pub fn on_state(&mut self, s: &StateEstimate, now_ns: u64) {
        if self.watch.judge(s, now_ns) {
            self.latest = Some((*s, now_ns));
        }
    }

    /// The state deadline passed at `now_ns` without an estimate (real time).
    pub fn on_deadline(&mut self, now_ns: u64) {
        self.watch.on_deadline(now_ns);
    }

    /// The control tick at `now_ns`: the command to publish, if the node has what it needs.
    /// `flags` are added to the command's (the driver's `FLAG_TIMER_TICK`).
    pub fn tick(&mut self, now_ns: u64, flags: u32) -> Result<Option<PressureCommand>> {
        // The newest setpoint not later than now; older ones are dropped.
        let newest = self.held.range(..=now_ns).next_back().map(|(t, _)| *t);
        if let Some(t_sp) = newest {
            self.held = self.held.split_off(&t_sp);
        }
        let sp = newest.and_then(|t| self.held.get(&t)).copied();
        if self.watch.is_tripped() {
            let c = safe_command(self.seq, now_ns, sp.as_ref());
            self.seq += 1;
            return Ok(Some(c));
        }
        if let Some(start) = self.start.as_mut().filter(|s| !s.is_closed()) {
            let Some(sp) = sp else {
                return Ok(None);
            };
            if let Some((est, _)) = self
                .latest
                .filter(|(e, _)| !e.is_stale() && !e.is_predicted())
            {
                let tip = convert::tip_state(&est, &self.clock);
                start.on_tip(est.frame_seq, tip.t_s, tip.position_m);
            }
            match start.step(now_ns, &sp.p_ff_pa) {
                StartStep::Command(pressures_pa) => {
                    let c = self.next_command(
                        now_ns,
                        sp.seq,
                        pressures_pa,
                        flags | PressureCommand::FLAG_START,
                    );
                    return Ok(Some(c));
                }
                StartStep::Failed => {
                    let c = safe_command(self.seq, now_ns, Some(&sp));
                    self.seq += 1;
                    return Ok(Some(c));
                }
                StartStep::Closed => {}
            }
        }
        let (Some((est, _)), Some(sp)) = (self.latest, sp) else {
            return Ok(None);
        };
        let dt_s = match (self.clock, self.last_tick_ns) {
            (Clock::Lockstep(_), _) | (_, None) => self.plan.dt_s,
            (Clock::Realtime { .. }, Some(t)) => (now_ns.saturating_sub(t) as f64 * 1e-9)
                .clamp(self.plan.dt_s * 0.01, self.plan.dt_s * 2.0),
        };
        let tip = convert::tip_state(&est, &self.clock);
        let setpoint = convert::stage_setpoint(&sp, &self.clock);
        let out = self
            .ctrl
            .tick(self.clock.secs(now_ns), dt_s, &tip, &setpoint);
        let pressures_pa =
            <[f64; CHAMBERS]>::try_from(out.pressures_pa.as_slice()).map_err(|_| {
                NodeError::Layout {
                    what: "the controller's output".into(),
                    len: out.pressures_pa.len(),
                    holds: CHAMBERS,
                }
            })?;
        let saturated = if out.saturated {
            PressureCommand::FLAG_SATURATED
        } else {
            0
        };
        let c = self.next_command(now_ns, sp.seq, pressures_pa, flags | saturated);
        self.last_tick_ns = Some(now_ns);
        Ok(Some(c))
    }

    /// The next command (its sequence number taken), stamped at `now_ns`, with the hop stamps
    /// of the latest estimate when there is one.
    fn next_command(
        &mut self,
        now_ns: u64,
        setpoint_seq: u64,
        pressures_pa: [f64; CHAMBERS],
        flags: u32,
    ) -> PressureCommand {
        let mut c = PressureCommand {
            seq: self.seq,
            t_ns: now_ns,
            t_tick_ns: now_ns,
            t_smc_publish_ns: now_ns,
            setpoint_seq,
            pressures_pa,
            flags,
            ..PressureCommand::default()
        };
        if let Some((est, received_ns)) = self.latest {
            c.trace_from(&est, received_ns);
        }
        self.seq += 1;
        c
    }

    /// The camera frame of the latest usable estimate (0 before one), for the tick's span.
    pub fn frame_seq(&self) -> u64 {
        self.latest.map_or(0, |(s, _)| s.frame_seq)
    }

    /// Whether the node is in its safe state (sending safe commands).
    pub fn is_tripped(&self) -> bool {
        self.watch.is_tripped() || self.start.as_ref().is_some_and(StartSequence::has_failed)
    }

    /// Logs the node's counters (at stop).
    pub fn log_summary(&self) {
        tracing::info!(
            commands = self.seq,
            watchdog_events = self.watch.events(),
            dropped_setpoints = self.watch.bad_setpoints(),
            "smc stopped"
        );
    }
}

/// The watch of `softarm/state` and the setpoint check (see the module docs).
#[derive(Debug, Clone)]
pub struct StateWatch {
    dog: Watchdog,
    fresh_seen: bool,
    bad_setpoints: u64,
}

impl StateWatch {
    /// A watch that trips after `timeout` without a usable estimate.
    pub fn new(timeout: Duration) -> Self {
        Self {
            dog: Watchdog::new(service_names::STATE, timeout),
            fresh_seen: false,
            bad_setpoints: 0,
        }
    }

    /// The deadline to attach to the state listener.
    pub fn timeout(&self) -> Duration {
        self.dog.timeout()
    }

    /// Judges estimate `s` received at `now_ns`: whether the controller may use it.
    pub fn judge(&mut self, s: &StateEstimate, now_ns: u64) -> bool {
        if let Err(why) = watchdog::check_state(s) {
            self.dog.trip(Cause::Invalid(why), now_ns);
            return false;
        }
        if s.is_stale() {
            if self.fresh_seen {
                self.dog.trip(Cause::Stale, now_ns);
                return false;
            }
            // The start pose before the first frame: usable, but it arms nothing.
            return true;
        }
        self.fresh_seen = true;
        self.dog.feed(now_ns);
        true
    }

    /// The state deadline passed at `now_ns`; returns whether the smc is in its safe state.
    pub fn on_deadline(&mut self, now_ns: u64) -> bool {
        self.dog.deadline_missed(now_ns)
    }

    /// Whether the smc must send safe commands.
    pub fn is_tripped(&self) -> bool {
        self.dog.is_tripped()
    }

    /// Whether setpoint `sp` may be used (a bad one is counted).
    pub fn setpoint_ok(&mut self, sp: &Setpoint) -> bool {
        match watchdog::check_setpoint(sp) {
            Ok(()) => true,
            Err(why) => {
                self.bad_setpoints += 1;
                if self.bad_setpoints == 1 {
                    tracing::warn!(why, "setpoint dropped (further ones are counted)");
                }
                false
            }
        }
    }

    /// Watchdog events so far.
    pub fn events(&self) -> u64 {
        self.dog.events()
    }

    /// Setpoints dropped so far.
    pub fn bad_setpoints(&self) -> u64 {
        self.bad_setpoints
    }
}

/// The safe command number `seq` at `now_ns`: flagged `FLAG_SAFE`, carrying the setpoint's
/// feedforward pressures (for information: pressure-io writes its own safe pressures).
pub fn safe_command(seq: u64, now_ns: u64, sp: Option<&Setpoint>) -> PressureCommand {
    PressureCommand {
        seq,
        t_ns: now_ns,
        t_tick_ns: now_ns,
        t_smc_publish_ns: now_ns,
        setpoint_seq: sp.map_or(0, |s| s.seq),
        pressures_pa: sp.map_or([0.0; CHAMBERS], |s| s.p_ff_pa),
        flags: PressureCommand::FLAG_SAFE,
        ..PressureCommand::default()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    const MS: u64 = 1_000_000;

    fn state(flags: u32) -> StateEstimate {
        StateEstimate {
            tip_position_m: [0.0, 0.0, 0.5],
            flags,
            ..StateEstimate::default()
        }
    }

    #[test]
    fn the_stale_start_pose_is_used_until_the_first_fresh_estimate() {
        let mut w = StateWatch::new(Duration::from_millis(15));
        assert!(w.judge(&state(StateEstimate::FLAG_STALE), 0));
        assert!(
            !w.on_deadline(100 * MS),
            "no event before the first fresh estimate"
        );
        assert!(w.judge(&state(0), 100 * MS));
        assert!(!w.judge(&state(StateEstimate::FLAG_STALE), 105 * MS));
        assert!(w.is_tripped());
        assert!(w.judge(&state(0), 110 * MS));
        assert!(!w.is_tripped());
        assert_eq!(w.events(), 1);
    }

    #[test]
    fn silence_and_invalid_estimates_trip_the_safe_state() {
        let mut w = StateWatch::new(Duration::from_millis(15));
        assert!(w.judge(&state(0), 0));
        assert!(w.on_deadline(15 * MS));
        assert!(w.on_deadline(16 * MS));
        assert!(w.judge(&state(0), 20 * MS));
        let mut s = state(0);
        s.tip_position_m[2] = f64::NAN;
        assert!(!w.judge(&s, 21 * MS));
        assert_eq!(w.events(), 2);
        let c = safe_command(7, 22 * MS, None);
        assert_eq!(
            c.flags & PressureCommand::FLAG_SAFE,
            PressureCommand::FLAG_SAFE
        );
        assert!(c.pressures_pa.iter().all(|p| p.is_finite()));
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(100_000))]
        /// Random bit patterns as estimates and setpoints: never a panic; what the smc uses
        /// is finite.
        #[test]
        fn random_estimates_and_setpoints_are_used_only_if_finite(
            p in any::<[u64; 3]>(), v in any::<[u64; 3]>(), flags in any::<u32>(),
            x in any::<[u64; 3]>(), pff in any::<[u64; 6]>(), now in any::<u64>()
        ) {
            let mut w = StateWatch::new(Duration::from_millis(15));
            let s = StateEstimate {
                tip_position_m: p.map(f64::from_bits),
                tip_velocity_m_s: v.map(f64::from_bits),
                flags,
                ..StateEstimate::default()
            };
            if w.judge(&s, now) {
                prop_assert!(s.tip_position_m.iter().chain(&s.tip_velocity_m_s).all(|x| x.is_finite()));
            }
            let sp = Setpoint {
                x_d_m: x.map(f64::from_bits),
                p_ff_pa: pff.map(f64::from_bits),
                ..Setpoint::default()
            };
            if w.setpoint_ok(&sp) {
                prop_assert!(sp.x_d_m.iter().chain(&sp.p_ff_pa).all(|x| x.is_finite()));
            }
        }
    }
}
