//! `rig-sim`: the simulated rig. Steps the plant of `sim::start_plant` under the pressures that
//! pressure-io applied (`softarm/applied`) and publishes its truth on `softarm/rig`. In
//! lockstep it is the clock: it publishes `RigState(t_k)` and steps `dt` only when the applied
//! pressure of tick `k` has arrived.

use std::process::ExitCode;
use std::time::Duration;

use anyhow::Context;
use clap::Parser;
use softarm::pipeline::timer::PeriodicTimer;
use softarm::pipeline::{self, Clock, CommonArgs, RunSetup, convert};
use softarm::services::{AppliedService, RigService};

/// The simulated rig: the plant (arm, actuator, contact, disturbance of the scenario) from rest
/// at the start pose, stepped under the applied pressures; publishes softarm/rig.
///
/// Lockstep: waits until every stage is connected, then for k = 0..=last publishes the state at
/// t_k and waits for the applied pressure of tick k before stepping 1/rate; exits after the
/// last tick. Real time: steps 1/rate on a timer with the latest applied pressure read at the
/// step (the start pressure before the first), publishing each state, until SIGINT/SIGTERM.
#[derive(Debug, Parser)]
#[command(name = "rig-sim", version, about, long_about)]
struct Cli {
    #[command(flatten)]
    common: CommonArgs,
}

fn main() -> ExitCode {
    pipeline::main_with("rig-sim", run)
}

fn run() -> anyhow::Result<()> {
    let cli = Cli::parse();
    let setup = RunSetup::load("rig-sim", &cli.common).context("loading the run's settings")?;
    let mut plant = setup.start_plant().context("starting the plant")?;
    let bus = setup.bus()?;
    let plan = setup.plan;
    let mut state = plant.state();
    if let Clock::Lockstep(_) = setup.clock {
        let applied = bus.open_receiver::<AppliedService>()?;
        let rig = bus.open_sender::<RigService>()?;
        pipeline::ready(setup.name);
        if !pipeline::wait_for_pipeline(&bus)? {
            return Ok(());
        }
        tracing::info!(ticks = plan.last_tick + 1, "lockstep run started");
        for k in 0..=plan.last_tick {
            let t_k = plan.t_ns(k);
            rig.send(convert::rig_state(
                k,
                t_k,
                &state,
                plant.commanded_pa(),
                true,
            )?)?;
            let mut pressures = None;
            let what = || format!("the applied pressure of tick {k}");
            if !pipeline::wait_for(&applied, &what, |a| {
                pressures = (a.t_ns == t_k).then_some(a.pressures_pa);
                Ok(pressures.is_some())
            })? {
                return Ok(());
            }
            if let Some(p) = pressures
                && k < plan.last_tick
            {
                let _span = softarm::tick_span!("rig-sim", seq = k).entered();
                state = plant
                    .step(&p, plan.dt_s)
                    .with_context(|| format!("plant step at tick {k}"))?;
            }
        }
        tracing::info!("lockstep run complete");
        return Ok(());
    }
    // Real time: a periodic step (a timerfd: pipeline::timer) with the latest applied
    // pressures, read at the step: nothing wakes rig-sim but its timer.
    let applied = bus.open_subscription::<AppliedService>()?;
    let rig = bus.open_sender::<RigService>()?;
    pipeline::ready(setup.name);
    let mut pressures = plant.commanded_pa().to_vec();
    let step_timer = PeriodicTimer::new(Duration::from_nanos(plan.dt_ns))?;
    let waitset = pipeline::waitset()?;
    let timer = waitset
        .attach_notification(&step_timer)
        .map_err(pipeline::attach_error("the step timer"))?;
    let mut seq = 0u64;
    pipeline::run_waitset(&waitset, |id| {
        if id.has_event_from(&timer) && step_timer.acknowledge()? {
            if let Some(a) = applied.latest()? {
                pressures.copy_from_slice(&a.pressures_pa);
            }
            let _span = softarm::tick_span!("rig-sim", seq).entered();
            state = plant
                .step(&pressures, plan.dt_s)
                .map_err(|e| pipeline::PipelineError::Invalid(format!("plant step: {e}")))?;
            let now = pipeline::monotonic_ns();
            rig.send(convert::rig_state(seq, now, &state, &pressures, false)?)?;
            seq += 1;
        }
        Ok(true)
    })?;
    Ok(())
}
