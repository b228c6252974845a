//! The one driver of the pipeline's nodes ([`crate::node`]) over iceoryx2: it opens a stage's
//! ports, prints the readiness line, and moves samples between the ports and the node, in
//! lockstep or in real time. The node decides everything else (guard, watchdog, flags,
//! sequence numbers, safe state); the driver passes it the time (the tick time in lockstep,
//! `CLOCK_MONOTONIC` in real time), stamps the publish time of a real-time sample and enters
//! the stage's tick span.
//!
//! Lockstep. `rig-sim` is the clock: it waits until every stage is connected
//! ([`super::wait_for_pipeline`]), publishes `RigState(t_k)` and steps only when the applied
//! pressures of tick k have come; every other stage waits on its inputs
//! ([`super::wait_for`]), so a run is deterministic and the in-process simulation
//! ([`crate::sim::run`]) publishes the same samples. A stage opens its subscribers before its
//! publishers: the start barrier reads a publisher as "inputs connected".
//!
//! Real time. Every wait is on iceoryx2 events or the kernel's timers, never a busy poll:
//! - rig-sim steps on a timerfd ([`super::timer::PeriodicTimer`]: the WaitSet's interval
//!   rounds to whole ms) with the latest applied pressures;
//! - camera-sim sleeps on the node until its next frame is due;
//! - the estimator sleeps on its marker input with the frame deadline and, 1 ms after a
//!   wake-up, does its deferred work ([`crate::node::estimator::QUIET`]);
//! - the feedforward keeps `lead` ticks ahead of the wall clock, waking every `lead / 4` ticks;
//! - the smc ticks at the control rate (`start + k dt`) and at once on a new estimate, with
//!   the state deadline; it reads the setpoints (published ahead) at every wake-up;
//! - pressure-io waits with the command deadline and a latency summary period; it starts in
//!   its safe state and leaves the actuators in it when it stops. Under the launcher it also
//!   reads the launcher's heartbeat every [`HEARTBEAT_CHECK`] and stops (safe) once it has
//!   been silent for the given timeout.
//!
//! Events. The critical path (camera -> estimator -> smc -> pressure-io) does not use a
//! WaitSet. Its three hops' events are semaphores by default ([`crate::services::Events`],
//! `--events`): the wake-up, not the copy, is what a hop costs, and a semaphore's (a futex)
//! is about half a Unix datagram socket's, with no epoll round on top (`softarm bench`). A
//! semaphore has no file descriptor, so a WaitSet cannot attach it; and iceoryx2 0.10's timed
//! wait on a semaphore polls (yields, then 100 us sleeps). So each of the estimator, the smc
//! and pressure-io sleeps in one blocking wait on its one input ([`super::alarm::Input`]):
//! its other inputs (setpoints, heartbeat) are polled subscriptions read at each wake-up, and
//! its deadlines (the frame timeout, the control tick, the command watchdog, the summary and
//! heartbeat periods, the stall warning of a lockstep wait) come from an
//! [`super::alarm::Alarm`] thread that notifies the same listener at the earliest of them.
//! With `--events socket` the same code runs on socket events, so the two mechanisms differ
//! only in the event. The other stages (recorder, feedforward, rig-sim) keep their WaitSets
//! and socket events.
//!
//! Waits. With `--wait window` (real time; default `block`) the three stages' inputs poll in a
//! window around each frame's expected arrival ([`super::window`]): each stage tells its input
//! the frame of every sample it takes (the estimator every marker, the smc every estimate,
//! pressure-io every command: a timer tick's command repeats its frame and changes nothing).
//! The stages' loops are the same in both modes.

use std::time::Duration;

use super::alarm::Input;
use super::supervision::HeartbeatWatch;
use super::timer::PeriodicTimer;
use super::{
    PipelineError, Result, RunSetup, attach_error, monotonic_ns, ready, run_waitset,
    stop_requested, wait_for, wait_for_pipeline, waitset,
};
use crate::msg::PressureCommand;
use crate::node::{
    CameraNode, EstimatorNode, ExternalCameraNode, FeedforwardNode, Observation, PressureIoNode,
    ReplayNode, RigNode, SmcNode, Valves, estimator,
};
use crate::services::{
    AppliedService, Bus, CommandService, GoalService, GoalStatusService, HeartbeatService,
    MarkerService, RigService, ServiceSpec, SetpointService, StateService,
};
use crate::time::Clock;

/// How long a stopping real-time pressure-io ramps to its safe pressures at most (the ramp
/// over the whole pressure range takes 120 ms at the arm's 10 MPa/s).
pub const SAFE_RAMP_BOUND: Duration = Duration::from_secs(2);

/// How often pressure-io checks the launcher's heartbeat.
pub const HEARTBEAT_CHECK: Duration = Duration::from_millis(5);

/// What pressure-io reports besides the applied pressures: its latency statistics.
pub trait CommandObserver {
    /// Command `c` was written at `now_ns`.
    fn written(&mut self, c: &PressureCommand, now_ns: u64);
    /// Time for a summary at `now_ns` (periodic, and once at the end).
    fn summary(&mut self, now_ns: u64) -> Result<()>;
}

/// An observer that records nothing.
#[derive(Debug, Clone, Copy, Default)]
pub struct NoObserver;

impl CommandObserver for NoObserver {
    fn written(&mut self, _: &PressureCommand, _: u64) {}
    fn summary(&mut self, _: u64) -> Result<()> {
        Ok(())
    }
}

/// What a real camera's source had at one wake-up ([`MarkerSource`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Sighting {
    /// The marker.
    Marker(Observation),
    /// A frame without the marker (counted by the node).
    NoMarker,
    /// Nothing to publish: a timeout, or input the source refused (and counted).
    Nothing,
}

/// The OS-bound source of a real camera (a UDP socket, a V4L device), kept in its process:
/// the driver asks it for the next sighting and hands it to an [`ExternalCameraNode`].
pub trait MarkerSource {
    /// Waits for the next frame or datagram, at most about 100 ms (so that the driver sees a
    /// stop request): [`Sighting::Nothing`] after a timeout. An error ends the run.
    fn next_sighting(
        &mut self,
    ) -> std::result::Result<Sighting, Box<dyn std::error::Error + Send + Sync>>;
}

/// Runs a stage's node over the bus (see the module docs).
#[derive(Clone, Copy)]
pub struct Driver<'a> {
    bus: &'a Bus,
    setup: &'a RunSetup,
}

impl<'a> Driver<'a> {
    /// The driver of the stage of `setup` on `bus`.
    pub fn new(bus: &'a Bus, setup: &'a RunSetup) -> Self {
        Self { bus, setup }
    }

    fn lockstep(&self) -> bool {
        self.setup.clock.is_lockstep()
    }

    /// The node name of the stage's alarm thread.
    fn alarm_name(&self) -> String {
        format!("{}-alarm", self.setup.name)
    }

    /// The stage's one input `S` with its alarm, waiting as the run says
    /// ([`RunSetup::input_wait`]).
    fn input<S: ServiceSpec>(&self) -> Result<Input<S>> {
        Ok(Input::open(self.bus, &self.alarm_name())?
            .with_wait(self.setup.input_wait(), self.setup.frame_period()))
    }

    /// Runs the rig: the run's clock in lockstep, a periodic step in real time.
    pub fn rig(&self, node: &mut RigNode) -> Result<()> {
        let plan = self.setup.plan;
        if self.lockstep() {
            let applied = self.bus.open_receiver::<AppliedService>()?;
            let rig = self.bus.open_sender::<RigService>()?;
            ready(self.setup.name);
            if !wait_for_pipeline(self.bus)? {
                return Ok(());
            }
            tracing::info!(ticks = plan.last_tick + 1, "lockstep run started");
            for k in 0..=plan.last_tick {
                let t_k = plan.t_ns(k);
                rig.send(node.sample(t_k)?)?;
                let mut got = None;
                let what = || format!("the applied pressure of tick {k}");
                if !wait_for(&applied, &what, |a| {
                    got = (a.t_ns == t_k).then_some(a);
                    Ok(got.is_some())
                })? {
                    return Ok(());
                }
                if let Some(a) = got
                    && k < plan.last_tick
                {
                    let _span = crate::tick_span!("rig-sim", seq = k).entered();
                    node.on_applied(&a);
                    node.step().map_err(|e| {
                        PipelineError::Invalid(format!("plant step at tick {k}: {e}"))
                    })?;
                }
            }
            tracing::info!("lockstep run complete");
            return Ok(());
        }
        // A periodic step with the latest applied pressures, read at the step: nothing wakes
        // rig-sim but its timer.
        let applied = self.bus.open_subscription::<AppliedService>()?;
        let rig = self.bus.open_sender::<RigService>()?;
        ready(self.setup.name);
        let step_timer = PeriodicTimer::new(Duration::from_nanos(plan.dt_ns))?;
        let waitset = waitset()?;
        let timer = waitset
            .attach_notification(&step_timer)
            .map_err(attach_error("the step timer"))?;
        let mut seq = 0u64;
        run_waitset(&waitset, |id| {
            if id.has_event_from(&timer) && step_timer.acknowledge()? {
                if let Some(a) = applied.latest()? {
                    node.on_applied(&a);
                }
                let _span = crate::tick_span!("rig-sim", seq).entered();
                node.step()
                    .map_err(|e| PipelineError::Invalid(format!("plant step: {e}")))?;
                rig.send(node.sample(monotonic_ns())?)?;
                seq += 1;
            }
            Ok(true)
        })
    }

    /// Runs the camera: one tick's samples per rig state in lockstep; in real time it wakes
    /// when the next frame is due.
    pub fn camera(&self, node: &mut CameraNode) -> Result<()> {
        let plan = self.setup.plan;
        if self.lockstep() {
            // The input before the output: rig-sim starts the run once softarm/marker has a
            // publisher, which must mean that this process already subscribes to softarm/rig.
            let rig = self.bus.open_receiver::<RigService>()?;
            let marker = self.bus.open_sender::<MarkerService>()?;
            ready(self.setup.name);
            wait_for(&rig, &|| "the next rig state".into(), |r| {
                let _span = crate::tick_span!("camera", rig_seq = r.seq).entered();
                for m in node.on_rig_tick(&r) {
                    marker.send(m)?;
                }
                Ok(plan.tick_of_ns(r.t_ns) >= plan.last_tick)
            })?;
        } else {
            // A subscription without a listener: the rig's states are read when a frame is
            // due.
            let rig = self.bus.open_subscription::<RigService>()?;
            let marker = self.bus.open_sender::<MarkerService>()?;
            ready(self.setup.name);
            loop {
                while let Some(r) = rig.try_receive()? {
                    node.on_rig(&r);
                }
                for m in node.on_deadline(monotonic_ns()) {
                    let _span = crate::tick_span!("camera", frame_seq = m.frame_seq).entered();
                    marker.send(m)?;
                }
                let wait = node.next_wait(monotonic_ns());
                // Err on SIGINT/SIGTERM.
                if self.bus.node().wait(wait).is_err() || stop_requested() {
                    break;
                }
            }
        }
        let stats = node.stats();
        tracing::info!(
            captured = stats.captured,
            dropped = stats.dropped,
            published = node.published(),
            "camera stopped"
        );
        Ok(())
    }

    /// Runs a real camera (real time only): every sighting of `source` becomes a marker
    /// sample of `node` at once, until a stop request.
    pub fn external_camera(
        &self,
        node: &mut ExternalCameraNode,
        source: &mut dyn MarkerSource,
    ) -> Result<()> {
        if self.lockstep() {
            return Err(PipelineError::Invalid(format!(
                "{} runs in real time only (--clock realtime): a real camera has no simulated clock",
                self.setup.name
            )));
        }
        let marker = self.bus.open_sender::<MarkerService>()?;
        ready(self.setup.name);
        while !stop_requested() {
            let seen = source
                .next_sighting()
                .map_err(|e| PipelineError::Invalid(format!("the camera's source: {e}")))?;
            match seen {
                Sighting::Marker(o) => {
                    let m = node.on_observation(&o, monotonic_ns());
                    let _span = crate::tick_span!("camera", frame_seq = m.frame_seq).entered();
                    marker.send(m)?;
                }
                Sighting::NoMarker => {
                    if node.on_missed() {
                        tracing::warn!("no marker in a frame (counted from now on)");
                    }
                }
                Sighting::Nothing => {}
            }
        }
        tracing::info!(
            published = node.published(),
            missed = node.missed(),
            "camera stopped"
        );
        Ok(())
    }

    /// Runs a recorded run's markers: per rig state in lockstep; in real time each when due,
    /// then idles until a stop request.
    pub fn replay(&self, node: &mut ReplayNode) -> Result<()> {
        let plan = self.setup.plan;
        if self.lockstep() {
            let rig = self.bus.open_receiver::<RigService>()?;
            let marker = self.bus.open_sender::<MarkerService>()?;
            ready(self.setup.name);
            wait_for(&rig, &|| "the next rig state".into(), |r| {
                for m in node.on_rig_tick(&r, &plan) {
                    marker.send(m)?;
                }
                Ok(plan.tick_of_ns(r.t_ns) >= plan.last_tick)
            })?;
        } else {
            // The run's epoch (SOFTARM_EPOCH_NS, set by the launcher): the recorded times count
            // from it.
            let Clock::Realtime { epoch_ns } = self.setup.clock else {
                return Err(PipelineError::Invalid(
                    "a real-time replay without the real-time clock".into(),
                ));
            };
            let marker = self.bus.open_sender::<MarkerService>()?;
            ready(self.setup.name);
            while !stop_requested() {
                for m in node.on_deadline(monotonic_ns(), epoch_ns) {
                    marker.send(m)?;
                }
                let Some(wait) = node.next_wait(monotonic_ns(), epoch_ns) else {
                    break;
                };
                // At most 100 ms at a time, to see a stop request.
                if !super::sleep(self.bus, wait.min(Duration::from_millis(100))) {
                    break;
                }
            }
            tracing::info!(
                published = node.published(),
                skipped = node.skipped(),
                "replay complete"
            );
            while super::sleep(self.bus, Duration::from_millis(100)) {}
        }
        tracing::info!(published = node.published(), "camera-replay stopped");
        Ok(())
    }

    /// Runs the estimator: one estimate per tick in lockstep; in real time one per marker and
    /// per missed frame deadline while tripped, with the deferred work when quiet.
    pub fn estimator(&self, node: &mut EstimatorNode) -> Result<()> {
        let plan = self.setup.plan;
        let markers = self.input::<MarkerService>()?;
        let state = self.bus.open_sender::<StateService>()?;
        ready(self.setup.name);
        if self.lockstep() {
            wait_for(&markers, &|| "the next marker".into(), |m| {
                let _span = crate::tick_span!("estimator", frame_seq = m.frame_seq).entered();
                if let Some(s) = node.on_marker(&m, m.t_ns) {
                    state.send(s)?;
                }
                Ok(m.completes_tick() && plan.tick_of_ns(m.t_ns) >= plan.last_tick)
            })?;
        } else {
            let send = |mut s: crate::msg::StateEstimate| -> Result<()> {
                s.t_ns = monotonic_ns();
                s.t_estimator_publish_ns = s.t_ns;
                state.send(s)?;
                Ok(())
            };
            let timeout = nanos(node.timeout());
            let quiet = nanos(estimator::QUIET);
            // The frame deadline: `timeout` after the last marker, then again after each miss.
            let mut frame_deadline = monotonic_ns() + timeout;
            // The deferred work: `QUIET` after the last wake-up that did something.
            let mut quiet_at: Option<u64> = None;
            loop {
                let next = quiet_at.map_or(frame_deadline, |q| q.min(frame_deadline));
                if markers.wait_until(Some(next))?.is_none() {
                    break;
                }
                let mut acted = false;
                while let Some(m) = markers.receiver().try_receive()? {
                    acted = true;
                    markers.saw_frame(m.frame_seq, monotonic_ns());
                    let _span = crate::tick_span!("estimator", frame_seq = m.frame_seq).entered();
                    if let Some(s) = node.on_marker(&m, monotonic_ns()) {
                        send(s)?;
                    }
                }
                let now = monotonic_ns();
                if acted {
                    frame_deadline = now + timeout;
                } else if now >= frame_deadline {
                    acted = true;
                    frame_deadline = now + timeout;
                    let _span = crate::tick_span!("estimator", frame_seq = 0).entered();
                    if let Some(s) = node.on_deadline(now) {
                        send(s)?;
                    }
                }
                if acted {
                    quiet_at = Some(monotonic_ns() + quiet);
                } else if quiet_at.is_some_and(|q| now >= q) {
                    quiet_at = None;
                    node.on_quiet();
                }
            }
        }
        node.log_summary();
        Ok(())
    }

    /// Runs the feedforward `lead` ticks ahead: of the rig's clock in lockstep, of the wall
    /// clock (ticks counted from the run's epoch) in real time.
    pub fn feedforward(&self, node: &mut FeedforwardNode, lead: u64) -> Result<()> {
        let plan = self.setup.plan;
        let rig = self.bus.open_receiver::<RigService>()?;
        // Clients publish goals without notifying: they are polled before every publish.
        let goals = self.bus.open_subscription::<GoalService>()?;
        let status = self.bus.open_sender::<GoalStatusService>()?;
        ready(self.setup.name);
        if self.lockstep() {
            // Simulated time outruns a client's start: an external run waits for one, bounded,
            // before it opens its publishers (so the lockstep start barrier waits too).
            let until =
                std::time::Instant::now() + Duration::from_secs_f64(node.wait_for_client_s());
            while std::time::Instant::now() < until && self.bus.port_counts::<GoalService>()?.0 == 0
            {
                if !super::sleep(self.bus, Duration::from_millis(20)) {
                    return Ok(());
                }
            }
        }
        let out = self.bus.open_sender::<SetpointService>()?;
        let start = self.setup.run_start_ns;
        if !self.lockstep() {
            // Ticks already past when this process starts are of no use to anyone.
            node.skip_to(monotonic_ns().saturating_sub(start) / plan.dt_ns);
        }
        let mut publish = |upto: u64, t_ns: u64, tick_ns: &dyn Fn(u64) -> u64| -> Result<()> {
            let _span =
                crate::tick_span!("feedforward", from_tick = node.next_tick(), upto).entered();
            // Goals first: an accepted one moves the setpoints not yet computed.
            while let Some(g) = goals.try_receive()? {
                node.on_goal(&g, t_ns, tick_ns);
            }
            for sp in node.setpoints_until(upto, t_ns, tick_ns)? {
                out.send(sp)?;
            }
            for s in node.take_statuses() {
                status.send(s)?;
            }
            Ok(())
        };
        if self.lockstep() {
            let mut done = false;
            wait_for(&rig, &|| "the next rig state (the clock)".into(), |r| {
                let now = plan.tick_of_ns(r.t_ns);
                let upto = (now + lead).min(plan.last_tick);
                publish(upto, r.t_ns, &|k| plan.t_ns(k))?;
                done = upto >= plan.last_tick;
                Ok(done)
            })?;
            return Ok(());
        }
        // Tick k is at run_start + k dt; keep `lead` ticks ahead of the wall clock.
        let tick_ns = move |k: u64| start + plan.t_ns(k);
        let period = Duration::from_nanos(plan.dt_ns * (lead / 4).max(1));
        loop {
            let now = monotonic_ns();
            let current = now.saturating_sub(start) / plan.dt_ns;
            publish(current + lead, now, &tick_ns)?;
            if !super::sleep(self.bus, period) {
                return Ok(());
            }
        }
    }

    /// Runs the smc: in lockstep one command per tick once it holds the tick's setpoint and
    /// estimate; in real time on its timer and at once on a new estimate.
    pub fn smc(&self, node: &mut SmcNode) -> Result<()> {
        let plan = self.setup.plan;
        let states = self.input::<StateService>()?;
        // Setpoints come ahead of their time: waited for in lockstep, read at every wake-up in
        // real time (their notifications wake nobody there).
        let (setpoints, polled) = if self.lockstep() {
            (Some(self.bus.open_receiver::<SetpointService>()?), None)
        } else {
            (None, Some(self.bus.open_subscription::<SetpointService>()?))
        };
        let out = self.bus.open_sender::<CommandService>()?;
        ready(self.setup.name);
        if let Some(setpoints) = &setpoints {
            for k in 0..=plan.last_tick {
                let t_k = plan.t_ns(k);
                let what = || format!("the setpoint of tick {k}");
                if !node.has_setpoint_for(t_k)
                    && !wait_for(setpoints, &what, |sp| {
                        node.on_setpoint(&sp);
                        Ok(sp.t_setpoint_ns == t_k)
                    })?
                {
                    return Ok(());
                }
                let mut estimate = None;
                let what = || format!("the estimate of tick {k}");
                if !wait_for(&states, &what, |s| {
                    estimate = (s.t_ns == t_k).then_some(s);
                    Ok(estimate.is_some())
                })? {
                    return Ok(());
                }
                if let Some(est) = estimate {
                    node.on_state(&est, t_k);
                }
                let _span =
                    crate::tick_span!("smc", frame_seq = node.frame_seq(), timer = false).entered();
                let c = node.tick(t_k, 0)?.ok_or_else(|| {
                    PipelineError::Invalid(format!("the smc has nothing to command at tick {k}"))
                })?;
                out.send(c)?;
            }
            node.log_summary();
            return Ok(());
        }
        let Some(setpoints) = &polled else {
            return Ok(());
        };
        let dt = plan.dt_ns;
        let timeout = nanos(node.timeout());
        let start = monotonic_ns();
        // The control tick: at start + k dt (no drift; ticks missed while busy are skipped, as
        // a timerfd's would be).
        let mut next_tick = start + dt;
        // The state watchdog: `timeout` after the last estimate, then again after each miss.
        let mut state_deadline = start + timeout;
        loop {
            if states
                .wait_until(Some(next_tick.min(state_deadline)))?
                .is_none()
            {
                break;
            }
            let now = monotonic_ns();
            let timer_fired = now >= next_tick;
            if timer_fired {
                next_tick += ((now - next_tick) / dt + 1) * dt;
            }
            let mut fire = timer_fired;
            // A timer tick keeps its flag when it also takes a new estimate (pressure-io
            // measures the period on the timer's ticks; a frame tick alone is not one).
            let flags = if timer_fired {
                PressureCommand::FLAG_TIMER_TICK
            } else {
                0
            };
            while let Some(sp) = setpoints.try_receive()? {
                node.on_setpoint(&sp);
            }
            // A new estimate is taken at every wake-up, also the timer's: it must not wait
            // behind a timer tick computed from the old one.
            if let Some(s) = states.receiver().latest()? {
                states.saw_frame(s.frame_seq, monotonic_ns());
                state_deadline = now + timeout;
                node.on_state(&s, monotonic_ns());
                fire = true;
            } else if now >= state_deadline {
                state_deadline = now + timeout;
                node.on_deadline(now);
            }
            if !fire {
                continue;
            }
            let _span = crate::tick_span!("smc", frame_seq = node.frame_seq(), timer = timer_fired)
                .entered();
            if let Some(mut c) = node.tick(monotonic_ns(), flags)? {
                if c.flags & PressureCommand::FLAG_SAFE == 0 {
                    c.t_ns = monotonic_ns();
                    c.t_smc_publish_ns = c.t_ns;
                }
                out.send(c)?;
            }
        }
        node.log_summary();
        Ok(())
    }

    /// Runs pressure-io: one applied sample per command in lockstep (a summary every `every`
    /// of simulated time); in real time with the command deadline, starting in the safe
    /// state. It leaves the actuators safe when stopped by a signal, an error or the end of a
    /// real-time run, and gives `observer` a last summary. `launcher_heartbeat` (real time):
    /// stop with an error, safe, once the launcher's heartbeat has been silent that long.
    pub fn pressure_io<V: Valves>(
        &self,
        node: &mut PressureIoNode<V>,
        observer: &mut dyn CommandObserver,
        every: Duration,
        launcher_heartbeat: Option<Duration>,
    ) -> Result<()> {
        let plan = self.setup.plan;
        let commands = self.input::<CommandService>()?;
        let heartbeat = match launcher_heartbeat {
            Some(t) if !self.lockstep() => {
                Some((self.bus.open_subscription::<HeartbeatService>()?, t))
            }
            _ => None,
        };
        let out = self.bus.open_sender::<AppliedService>()?;
        ready(self.setup.name);
        let result = if self.lockstep() {
            let every_ticks = ((every.as_secs_f64() * plan.rate_hz).round() as u64).max(1);
            wait_for(&commands, &|| "the next command".into(), |c| {
                let _span = crate::tick_span!("pressure-io", frame_seq = c.frame_seq).entered();
                let (a, written) = node.on_tick_command(&c, c.t_tick_ns);
                out.send(a)?;
                if written {
                    observer.written(&c, c.t_tick_ns);
                }
                let k = plan.tick_of_ns(c.t_tick_ns);
                if k % every_ticks == every_ticks - 1 {
                    observer.summary(c.t_tick_ns)?;
                }
                Ok(k >= plan.last_tick)
            })
            .map(|_| ())
        } else {
            self.pressure_io_realtime(node, observer, every, &commands, &out, heartbeat.as_ref())
        };
        // A completed lockstep run ends on its last command.
        if (!self.lockstep() || stop_requested() || result.is_err())
            && let Some(a) = node.go_safe(self.setup.stamp(plan.last_tick))
        {
            out.send(a)?;
        }
        // Real time: a fixed safe pressure is ramped to (bumpless); finish the ramp, a write
        // a millisecond, before leaving the actuators.
        if !self.lockstep() {
            let bound = std::time::Instant::now() + SAFE_RAMP_BOUND;
            while node.ramping() && std::time::Instant::now() < bound {
                std::thread::sleep(Duration::from_millis(1));
                if let Some(a) = node.go_safe(monotonic_ns()) {
                    out.send(a)?;
                }
            }
        }
        // The final summary, for the launcher's table.
        if let Err(e) = observer.summary(self.setup.stamp(plan.last_tick)) {
            tracing::warn!(error = %e, "cannot publish the final latency summary");
        }
        node.log_summary();
        result
    }

    fn pressure_io_realtime<V: Valves>(
        &self,
        node: &mut PressureIoNode<V>,
        observer: &mut dyn CommandObserver,
        every: Duration,
        commands: &Input<CommandService>,
        out: &crate::services::Sender<AppliedService>,
        heartbeat: Option<&(crate::services::Subscription<HeartbeatService>, Duration)>,
    ) -> Result<()> {
        // Start (and restart after a crash) in the safe state: a fixed safe pressure is
        // written at once; `hold` writes nothing until a command arrives (the valves hold
        // what they have).
        if let Some(a) = node.start(monotonic_ns()) {
            out.send(a)?;
        }
        let timeout = nanos(node.timeout());
        let every = nanos(every).max(1);
        let check = nanos(HEARTBEAT_CHECK);
        let start = monotonic_ns();
        // The command watchdog: `timeout` after the last command, then again after each miss.
        let mut command_deadline = start + timeout;
        let mut summary_at = start + every;
        let mut check_at = heartbeat.map(|_| start + check);
        let mut watch = heartbeat.map(|(_, t)| HeartbeatWatch::new(*t, start));
        let mut lost = None;
        loop {
            let next = command_deadline
                .min(summary_at)
                .min(check_at.unwrap_or(u64::MAX));
            if commands.wait_until(Some(next))?.is_none() {
                break;
            }
            let now = monotonic_ns();
            if let (Some(at), Some((beats, _)), Some(w)) =
                (check_at.as_mut(), heartbeat, watch.as_mut())
                && now >= *at
            {
                *at += ((now - *at) / check + 1) * check;
                while beats.try_receive()?.is_some() {
                    w.beat(now);
                }
                if w.lost(now) {
                    lost = Some(w.silent_ms(now));
                    break;
                }
            }
            let mut got = false;
            while let Some(c) = commands.receiver().try_receive()? {
                got = true;
                let _span = crate::tick_span!("pressure-io", frame_seq = c.frame_seq).entered();
                let now = monotonic_ns();
                commands.saw_frame(c.frame_seq, now);
                let (a, written) = node.on_command(&c, now);
                if let Some(a) = a {
                    out.send(a)?;
                }
                if written {
                    observer.written(&c, now);
                }
            }
            if got {
                command_deadline = monotonic_ns() + timeout;
            } else if now >= command_deadline {
                command_deadline = now + timeout;
                if let Some(a) = node.on_deadline(now) {
                    out.send(a)?;
                }
            }
            if now >= summary_at {
                summary_at += ((now - summary_at) / every + 1) * every;
                observer.summary(monotonic_ns())?;
            }
        }
        match lost {
            Some(ms) => {
                tracing::error!(
                    silent_ms = ms,
                    "no heartbeat from the launcher: safe state and stop"
                );
                Err(PipelineError::Invalid(format!(
                    "the launcher's heartbeat stopped ({ms:.0} ms without one): the launcher \
                     is stopped, hung or gone; safe pressures written"
                )))
            }
            None => Ok(()),
        }
    }
}

/// A duration in ns, saturated.
fn nanos(d: Duration) -> u64 {
    u64::try_from(d.as_nanos()).unwrap_or(u64::MAX)
}
