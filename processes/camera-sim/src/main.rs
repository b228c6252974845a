//! `camera-sim`: the simulated tip camera (`camera::Camera`: frame rate, noise, transport
//! delay, drops) fed with the rig's truth from `softarm/rig`; publishes `softarm/marker`.

use std::process::ExitCode;

use anyhow::Context;
use clap::Parser;
use nalgebra::Vector3;
use softarm::camera::Camera;
use softarm::msg::{MarkerSample, RigState};
use softarm::pipeline::{self, Clock, CommonArgs, RunSetup, convert};
use softarm::services::{MarkerService, RigService};

/// The simulated camera: observes the rig's true tip on softarm/rig and publishes the marker
/// frames on softarm/marker.
///
/// Lockstep: for every rig state (one per tick) it observes the tip at t_k and publishes
/// exactly one sample flagged "tick complete": the last frame delivered at t_k (each earlier
/// one of the tick before it), or a "no frame" sample. Real time: observes each rig state at
/// its time stamp and publishes each frame when its transport delay has passed (checked at
/// every rig state, i.e. at the rig's step).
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
    let rig = bus.open_receiver::<RigService>()?;
    let marker = bus.open_sender::<MarkerService>()?;
    pipeline::ready(setup.name);
    let clock = setup.clock;
    let mut seq = 0u64;
    let mut on_state = |r: RigState| -> pipeline::Result<bool> {
        let _span = softarm::tick_span!("camera", rig_seq = r.seq).entered();
        let tip = Vector3::from(r.tip_position_m);
        let velocity = Vector3::from(r.tip_velocity_m_s);
        match clock {
            Clock::Lockstep(plan) => {
                let k = plan.tick_of_ns(r.t_ns);
                let t = plan.t_s(k);
                camera.observe(t, tip, velocity);
                let frames: Vec<_> = camera.deliver_all(t).collect();
                if frames.is_empty() {
                    marker.send(MarkerSample::no_frame(seq, r.t_ns))?;
                    seq += 1;
                }
                for (i, frame) in frames.iter().enumerate() {
                    let mut m = convert::marker(seq, r.t_ns, frame, &clock);
                    if i + 1 == frames.len() {
                        m.flags |= MarkerSample::FLAG_TICK_COMPLETE;
                    }
                    marker.send(m)?;
                    seq += 1;
                }
                Ok(k >= plan.last_tick)
            }
            Clock::Realtime { .. } => {
                camera.observe(clock.secs(r.t_ns), tip, velocity);
                let now = pipeline::monotonic_ns();
                let frames: Vec<_> = camera.deliver_all(clock.secs(now)).collect();
                for frame in &frames {
                    let _span =
                        softarm::tick_span!("camera.publish", frame_seq = frame.seq).entered();
                    marker.send(convert::marker(
                        seq,
                        pipeline::monotonic_ns(),
                        frame,
                        &clock,
                    ))?;
                    seq += 1;
                }
                Ok(false)
            }
        }
    };
    pipeline::wait_for(&rig, &|| "the next rig state".into(), &mut on_state)?;
    let stats = camera.stats();
    tracing::info!(
        captured = stats.captured,
        dropped = stats.dropped,
        published = seq,
        "camera stopped"
    );
    Ok(())
}
