//! `feedforward`: the feedforward stage (`control::feedforward::Feedforward`) over the
//! scenario's trajectory, off the critical path: publishes the setpoint of every control tick
//! on `softarm/setpoint` ahead of time.

use std::process::ExitCode;
use std::time::Duration;

use anyhow::Context;
use clap::Parser;
use softarm::control::feedforward::Feedforward;
use softarm::pipeline::{self, Clock, CommonArgs, RunSetup, TickPlan, convert};
use softarm::scenario::Scenario;
use softarm::services::{RigService, Sender, SetpointService};

/// The feedforward: for every control tick k the setpoint of trajectory time (k - pre-roll)/rate
/// (the start point held during the 3 s pre-roll), published on softarm/setpoint before the
/// tick, at most --lead ticks ahead.
///
/// Lockstep: follows the rig's clock (softarm/rig) and keeps the setpoints of ticks up to
/// t_k + lead published; exits after the last tick's. Real time: ticks are counted from the
/// run's epoch (SOFTARM_EPOCH_NS, else this process's start); after the trajectory's end it
/// holds its final point, until SIGINT/SIGTERM.
#[derive(Debug, Parser)]
#[command(name = "feedforward", version, about, long_about)]
struct Cli {
    #[command(flatten)]
    common: CommonArgs,
    /// How many ticks ahead of the clock setpoints are published (at most 500: the setpoint
    /// service keeps 512 for late subscribers).
    #[arg(long, default_value_t = 200, value_parser = clap::value_parser!(u64).range(1..=500))]
    lead: u64,
}

/// The feedforward stage and the publisher of its setpoints.
struct Stage<'a> {
    ff: Feedforward,
    scenario: &'a Scenario,
    plan: TickPlan,
    out: Sender<SetpointService>,
    next: u64,
}

impl Stage<'_> {
    /// Publishes the setpoints of ticks `next..=upto`, stamped `t_ns`.
    fn publish_until(
        &mut self,
        upto: u64,
        t_ns: u64,
        tick_ns: impl Fn(u64) -> u64,
    ) -> anyhow::Result<()> {
        let _span = softarm::tick_span!("feedforward", from_tick = self.next, upto).entered();
        while self.next <= upto {
            let k = self.next;
            let t_run = self.plan.t_run_s(k);
            let sp = self
                .ff
                .setpoint(t_run, &self.scenario.trajectory().sample(t_run));
            self.out
                .send(convert::setpoint(k, t_ns, tick_ns(k), &sp)?)?;
            self.next += 1;
        }
        Ok(())
    }
}

fn main() -> ExitCode {
    pipeline::main_with("feedforward", run)
}

fn run() -> anyhow::Result<()> {
    let cli = Cli::parse();
    let setup = RunSetup::load("feedforward", &cli.common).context("loading the run's settings")?;
    let mut ff = setup.feedforward();
    // The simulation's first call (the start point) warm-starts the solver: do the same.
    setup.start_setpoint(&mut ff);
    let bus = setup.bus()?;
    let rig = bus.open_receiver::<RigService>()?;
    let out = bus.open_sender::<SetpointService>()?;
    pipeline::ready(setup.name);
    let plan = setup.plan;
    let mut stage = Stage {
        ff,
        scenario: &setup.scenario,
        plan,
        out,
        next: 0,
    };
    if let Clock::Lockstep(_) = setup.clock {
        let mut failure = None;
        pipeline::wait_for(&rig, &|| "the next rig state (the clock)".into(), |r| {
            let now = plan.tick_of_ns(r.t_ns);
            let upto = (now + cli.lead).min(plan.last_tick);
            if let Err(e) = stage.publish_until(upto, r.t_ns, |k| plan.t_ns(k)) {
                failure = Some(e);
                return Ok(true);
            }
            Ok(stage.next > plan.last_tick)
        })?;
        return failure.map_or(Ok(()), Err);
    }
    // Real time: tick k is at run_start + k dt; keep `lead` ticks ahead of the wall clock.
    let start = setup.run_start_ns;
    let tick_ns = |k: u64| start + plan.t_ns(k);
    let period = Duration::from_nanos(plan.dt_ns * (cli.lead / 4).max(1));
    // Ticks already past when this process starts are of no use to anyone.
    stage.next = pipeline::monotonic_ns().saturating_sub(start) / plan.dt_ns;
    loop {
        let now = pipeline::monotonic_ns();
        let current = now.saturating_sub(start) / plan.dt_ns;
        stage.publish_until(current + cli.lead, now, tick_ns)?;
        if !pipeline::sleep(&bus, period) {
            return Ok(());
        }
    }
}
