//! `camera-sim`: the simulated tip camera (`camera::Camera`: frame rate, noise, transport
//! delay, drops) fed with the rig's truth from `softarm/rig`; publishes `softarm/marker`.

use std::process::ExitCode;
use std::time::Duration;

use anyhow::Context;
use clap::Parser;
use nalgebra::Vector3;
use softarm::camera::Camera;
use softarm::msg::{MarkerSample, RigState};
use softarm::pipeline::{self, Clock, CommonArgs, RunSetup, TickPlan, convert};
use softarm::services::{Bus, MarkerService, RigService};

/// The simulated camera: observes the rig's true tip on softarm/rig and publishes the marker
/// frames on softarm/marker.
///
/// Lockstep: for every rig state (one per tick) it observes the tip at t_k and publishes
/// exactly one sample flagged "tick complete": the last frame delivered at t_k (each earlier
/// one of the tick before it), or a "no frame" sample. Real time: runs on its own clock, waking
/// when the next frame is due (its capture instant plus the transport delay, 120 times a
/// second): it then observes every rig state received since (each at its time stamp, so each
/// frame holds the truth of the first rig state at or after its instant) and publishes the
/// frames whose delay has passed. It is not woken by the rig's 1 kHz states.
#[derive(Debug, Parser)]
#[command(name = "camera-sim", version, about, long_about)]
struct Cli {
    #[command(flatten)]
    common: CommonArgs,
}

fn main() -> ExitCode {
    pipeline::main_with("camera-sim", run)
}

fn run() -> anyhow::Result<()> {
    let cli = Cli::parse();
    let setup = RunSetup::load("camera-sim", &cli.common).context("loading the run's settings")?;
    let mut camera = Camera::new(&setup.params.camera, setup.seed);
    let bus = setup.bus()?;
    let clock = setup.clock;
    let seq = match clock {
        Clock::Lockstep(plan) => lockstep(&bus, &mut camera, plan, setup.name)?,
        Clock::Realtime { .. } => realtime(&bus, &mut camera, &clock, setup.name)?,
    };
    let stats = camera.stats();
    tracing::info!(
        captured = stats.captured,
        dropped = stats.dropped,
        published = seq,
        "camera stopped"
    );
    Ok(())
}

/// Lockstep: one marker sample per rig state (tick); returns the samples published.
fn lockstep(bus: &Bus, camera: &mut Camera, plan: TickPlan, name: &str) -> anyhow::Result<u64> {
    // The input before the output: rig-sim starts the run once softarm/marker has a publisher,
    // which must mean that this process already subscribes to softarm/rig.
    let rig = bus.open_receiver::<RigService>()?;
    let marker = bus.open_sender::<MarkerService>()?;
    pipeline::ready(name);
    let mut seq = 0u64;
    let mut on_state = |r: RigState| -> pipeline::Result<bool> {
        let _span = softarm::tick_span!("camera", rig_seq = r.seq).entered();
        let k = plan.tick_of_ns(r.t_ns);
        let t = plan.t_s(k);
        camera.observe(
            t,
            Vector3::from(r.tip_position_m),
            Vector3::from(r.tip_velocity_m_s),
        );
        let frames: Vec<_> = camera.deliver_all(t).collect();
        if frames.is_empty() {
            marker.send(MarkerSample::no_frame(seq, r.t_ns))?;
            seq += 1;
        }
        let clock = Clock::Lockstep(plan);
        for (i, frame) in frames.iter().enumerate() {
            let mut m = convert::marker(seq, r.t_ns, frame, &clock);
            if i + 1 == frames.len() {
                m.flags |= MarkerSample::FLAG_TICK_COMPLETE;
            }
            marker.send(m)?;
            seq += 1;
        }
        Ok(k >= plan.last_tick)
    };
    pipeline::wait_for(&rig, &|| "the next rig state".into(), &mut on_state)?;
    Ok(seq)
}

/// How long the real-time camera sleeps at least while no frame is in transport: the rig's
/// step (a frame's truth is the first rig state at or after its instant, up to one step
/// later); also the pace at which it looks while no rig state arrives.
const MIN_SLEEP: Duration = Duration::from_millis(1);

/// Real time: wakes when the next frame is due; returns the frames published.
fn realtime(bus: &Bus, camera: &mut Camera, clock: &Clock, name: &str) -> anyhow::Result<u64> {
    // A subscription without a listener: the rig's states are read when a frame is due.
    let rig = bus.open_subscription::<RigService>()?;
    let marker = bus.open_sender::<MarkerService>()?;
    pipeline::ready(name);
    let mut seq = 0u64;
    loop {
        while let Some(r) = rig.try_receive()? {
            camera.observe(
                clock.secs(r.t_ns),
                Vector3::from(r.tip_position_m),
                Vector3::from(r.tip_velocity_m_s),
            );
        }
        let now = pipeline::monotonic_ns();
        let frames: Vec<_> = camera.deliver_all(clock.secs(now)).collect();
        for frame in &frames {
            let _span = softarm::tick_span!("camera", frame_seq = frame.seq).entered();
            marker.send(convert::marker(seq, pipeline::monotonic_ns(), frame, clock))?;
            seq += 1;
        }
        // The oldest frame in transport when it is due; else the next capture's delivery,
        // looking again a rig step later while that capture's rig state has not come.
        let left = |due_s: f64| {
            Duration::try_from_secs_f64(due_s - clock.secs(pipeline::monotonic_ns()))
                .unwrap_or(Duration::ZERO)
        };
        let sleep = match camera.next_delivery_time() {
            Some(due_s) => left(due_s).max(Duration::from_micros(10)),
            None => left(camera.next_capture_time() + camera.delay_s()).max(MIN_SLEEP),
        };
        // Err on SIGINT/SIGTERM.
        if bus.node().wait(sleep).is_err() || pipeline::stop_requested() {
            return Ok(seq);
        }
    }
}
