//! `smc`: the control tick (`control::controller::Controller`: sliding mode feedback on the
//! feedforward) from `softarm/state` and `softarm/setpoint` to `softarm/command`.

use std::collections::BTreeMap;
use std::process::ExitCode;
use std::time::Duration;

use anyhow::Context;
use clap::Parser;
use softarm::control::controller::{ControlMode, Controller};
use softarm::msg::{CHAMBERS, PressureCommand, Setpoint, StateEstimate};
use softarm::pipeline::timer::PeriodicTimer;
use softarm::pipeline::{self, Clock, CommonArgs, PipelineError, RunSetup, convert};
use softarm::scenario::ControllerMode;
use softarm::services::{CommandService, Sender, SetpointService, StateService};

mod watchdog;
use watchdog::StateWatch;

/// The sliding mode controller: per control tick, the latest tip estimate (softarm/state,
/// extrapolated to the tick) and the tick's setpoint (softarm/setpoint) give one pressure
/// command on softarm/command, carrying the estimate's per-hop stamps.
///
/// Lockstep: for k = 0..=last it waits until it holds the setpoint of t_k and the estimate of
/// tick k, then commands; exits after the last tick. Real time: commands on its timer at the
/// control rate (launch/control.toml) and at once when a new estimate arrives, with the newest
/// setpoint not later than now; silent until it has both an estimate and a setpoint. Its
/// watchdog (real time): when no usable estimate came for --state-timeout-ms, or one is stale
/// or non-finite, it sends safe commands (flag SAFE) at every tick until a fresh estimate
/// arrives; each outage is logged once and counted. Non-finite setpoints are dropped.
#[derive(Debug, Parser)]
#[command(name = "smc", version, about, long_about)]
struct Cli {
    #[command(flatten)]
    common: CommonArgs,
    /// Time without a usable state estimate after which safe commands are sent (real time),
    /// ms (the camera's frames come every 8.3 ms at 120 Hz).
    #[arg(long, default_value_t = 12, value_name = "MS")]
    state_timeout_ms: u64,
}

/// The controller and its output.
struct Stage {
    ctrl: Controller,
    clock: Clock,
    out: Sender<CommandService>,
    seq: u64,
}

impl Stage {
    /// Computes and publishes the command of the tick at `t_tick_ns` (period `dt_s`) from the
    /// estimate `est` received at `received_ns` and the setpoint `sp`.
    fn command(
        &mut self,
        t_tick_ns: u64,
        dt_s: f64,
        est: &StateEstimate,
        received_ns: u64,
        sp: &Setpoint,
        flags: u32,
    ) -> pipeline::Result<()> {
        let _span = softarm::tick_span!(
            "smc",
            frame_seq = est.frame_seq,
            timer = flags & PressureCommand::FLAG_TIMER_TICK != 0
        )
        .entered();
        let tip = convert::tip_state(est, &self.clock);
        let setpoint = convert::stage_setpoint(sp, &self.clock);
        let out = self
            .ctrl
            .tick(self.clock.secs(t_tick_ns), dt_s, &tip, &setpoint);
        let pressures_pa = <[f64; CHAMBERS]>::try_from(out.pressures_pa.as_slice())
            .map_err(|_| PipelineError::Invalid("controller output is not 6 pressures".into()))?;
        let published_ns = if self.clock.is_lockstep() {
            t_tick_ns
        } else {
            pipeline::monotonic_ns()
        };
        let mut c = PressureCommand {
            seq: self.seq,
            t_ns: published_ns,
            t_tick_ns,
            t_smc_publish_ns: published_ns,
            setpoint_seq: sp.seq,
            pressures_pa,
            flags: flags
                | if out.saturated {
                    PressureCommand::FLAG_SATURATED
                } else {
                    0
                },
            ..PressureCommand::default()
        };
        c.trace_from(est, received_ns);
        self.out.send(c)?;
        self.seq += 1;
        Ok(())
    }
}

fn main() -> ExitCode {
    pipeline::main_with("smc", run)
}

fn run() -> anyhow::Result<()> {
    let cli = Cli::parse();
    let setup = RunSetup::load("smc", &cli.common).context("loading the run's settings")?;
    let mode = match setup.scenario.controller.mode {
        ControllerMode::FeedforwardOnly => ControlMode::FeedforwardOnly,
        ControllerMode::Smc => ControlMode::SlidingMode,
    };
    let bus = setup.bus()?;
    let states = bus.open_receiver::<StateService>()?;
    let setpoints = bus.open_receiver::<SetpointService>()?;
    let mut stage = Stage {
        ctrl: Controller::from_config(&setup.params, &setup.control, &setup.preset, mode)
            .map_err(anyhow::Error::msg)?,
        clock: setup.clock,
        out: bus.open_sender::<CommandService>()?,
        seq: 0,
    };
    pipeline::ready(setup.name);
    let plan = setup.plan;
    // Setpoints by the tick time they are for.
    let mut held: BTreeMap<u64, Setpoint> = BTreeMap::new();
    if let Clock::Lockstep(_) = setup.clock {
        for k in 0..=plan.last_tick {
            let t_k = plan.t_ns(k);
            let what = || format!("the setpoint of tick {k}");
            if !held.contains_key(&t_k)
                && !pipeline::wait_for(&setpoints, &what, |sp| {
                    held.insert(sp.t_setpoint_ns, sp);
                    Ok(sp.t_setpoint_ns == t_k)
                })?
            {
                return Ok(());
            }
            let mut estimate = None;
            let what = || format!("the estimate of tick {k}");
            if !pipeline::wait_for(&states, &what, |s| {
                estimate = (s.t_ns == t_k).then_some(s);
                Ok(estimate.is_some())
            })? {
                return Ok(());
            }
            held = held.split_off(&t_k);
            if let (Some(est), Some(sp)) = (estimate, held.get(&t_k)) {
                stage.command(t_k, plan.dt_s, &est, est.t_ns, sp, 0)?;
            }
        }
        return Ok(());
    }
    // Real time: on the timer and on every new estimate.
    let waitset = pipeline::waitset()?;
    // A timerfd, not the WaitSet's millisecond-resolution interval (pipeline::timer).
    let control_timer = PeriodicTimer::new(Duration::from_nanos(plan.dt_ns))?;
    let timer = waitset
        .attach_notification(&control_timer)
        .map_err(pipeline::attach_error("the control timer"))?;
    let mut watch = StateWatch::new(Duration::from_millis(cli.state_timeout_ms.max(1)));
    let state_guard = waitset
        .attach_deadline(states.listener(), watch.timeout())
        .map_err(pipeline::attach_error("softarm/state"))?;
    let sp_guard = waitset
        .attach_notification(setpoints.listener())
        .map_err(pipeline::attach_error("softarm/setpoint"))?;
    let mut latest: Option<(StateEstimate, u64)> = None;
    let mut last_tick_ns: Option<u64> = None;
    pipeline::run_waitset(&waitset, |id| {
        let timer_fired = id.has_event_from(&timer) && control_timer.acknowledge()?;
        let mut fire = timer_fired;
        // A timer tick keeps its flag when it also takes a new estimate (pressure-io measures
        // the period on the timer's ticks; a frame tick alone is not one of them).
        let flags = if timer_fired {
            PressureCommand::FLAG_TIMER_TICK
        } else {
            0
        };
        if id.has_event_from(&sp_guard) {
            setpoints.drain_notifications()?;
            while let Some(sp) = setpoints.try_receive()? {
                if watch.setpoint_ok(&sp) {
                    held.insert(sp.t_setpoint_ns, sp);
                }
            }
        }
        if id.has_event_from(&state_guard) {
            states.drain_notifications()?;
        } else if id.has_missed_deadline(&state_guard) {
            watch.on_deadline(pipeline::monotonic_ns());
        }
        // A new estimate is taken at every wake-up, also the timer's: when both fired at once
        // the WaitSet calls back once per attachment, and the estimate must not wait behind a
        // timer tick computed from the old one. The later state callback then finds nothing.
        if let Some(s) = states.latest()? {
            let now = pipeline::monotonic_ns();
            if watch.judge(&s, now) {
                latest = Some((s, now));
            }
            fire = true;
        }
        if !fire {
            return Ok(true);
        }
        let now = pipeline::monotonic_ns();
        if watch.is_tripped() {
            // Keep only the newest setpoint not later than now (and the later ones).
            if let Some((&t_sp, _)) = held.range(..=now).next_back() {
                held = held.split_off(&t_sp);
            }
            let sp = held.values().next().filter(|sp| sp.t_setpoint_ns <= now);
            stage.out.send(watchdog::safe_command(stage.seq, now, sp))?;
            stage.seq += 1;
            return Ok(true);
        }
        // The newest setpoint not later than now; older ones are dropped.
        let Some((&t_sp, _)) = held.range(..=now).next_back() else {
            return Ok(true);
        };
        held = held.split_off(&t_sp);
        let (Some((est, received_ns)), Some(sp)) = (latest, held.get(&t_sp)) else {
            return Ok(true);
        };
        let dt = last_tick_ns.map_or(plan.dt_s, |t| {
            (now.saturating_sub(t) as f64 * 1e-9).clamp(plan.dt_s * 0.01, plan.dt_s * 2.0)
        });
        stage.command(now, dt, &est, received_ns, sp, flags)?;
        last_tick_ns = Some(now);
        Ok(true)
    })?;
    tracing::info!(
        commands = stage.seq,
        watchdog_events = watch.events(),
        dropped_setpoints = watch.bad_setpoints(),
        "smc stopped"
    );
    Ok(())
}
