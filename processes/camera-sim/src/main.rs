//! `camera-sim`: the simulated tip camera (`softarm::node::CameraNode`: frame rate, noise,
//! transport delay, drops, injected faults) fed with the rig's truth from `softarm/rig`;
//! publishes `softarm/marker`.

use std::process::ExitCode;

use anyhow::Context;
use clap::Parser;
use softarm::pipeline::driver::Driver;
use softarm::pipeline::{self, CommonArgs, RunSetup};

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
    let mut node = setup.camera_node().context("building the camera")?;
    let bus = setup.bus()?;
    Driver::new(&bus, &setup).camera(&mut node)?;
    Ok(())
}
