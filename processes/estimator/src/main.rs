//! `estimator`: the tip estimator stage (`softarm::node::EstimatorNode`: the marker guard, the
//! Kalman filter with gating, the frame watchdog) between the camera (`softarm/marker`) and the
//! smc (`softarm/state`).

use std::process::ExitCode;
use std::time::Duration;

use anyhow::Context;
use clap::Parser;
use softarm::pipeline::driver::Driver;
use softarm::pipeline::{self, CommonArgs, RunSetup};

/// The tip estimator: fuses the marker frames of softarm/marker and publishes the tip state on
/// softarm/state, valid at the capture time of the last accepted frame (the smc extrapolates it
/// to its tick). Before the first accepted frame it publishes the start pose's tip at rest.
///
/// Lockstep: one estimate per tick, when the camera's "tick complete" sample arrives; exits
/// after the last tick. Real time: one estimate per marker sample, until SIGINT/SIGTERM.
///
/// Every marker passes a guard first (non-finite values, positions outside the workspace,
/// stamps from the future or too old, repeated or reordered frames and, in real time, a frozen
/// camera are refused and counted). Watchdog (in simulated time as in real time): when no good
/// frame came for the frame timeout (derived from the configured camera rate, 4.5 frame
/// periods, see --frame-timeout-ms), it publishes its last estimate flagged stale, not
/// extrapolated, at each missed deadline and marker until a good frame arrives; each outage is
/// logged once.
#[derive(Debug, Parser)]
#[command(name = "estimator", version, about, long_about)]
struct Cli {
    #[command(flatten)]
    common: CommonArgs,
    /// Time without a good camera frame after which the estimate is published stale, ms.
    /// Default: derived from the configured camera rate (`[camera] rate_hz`, --camera-rate):
    /// 4.5 frame periods, at least 3 control periods (37.5 ms at 120 Hz; see
    /// `softarm::node::watchdog::Timeouts`).
    #[arg(long, value_name = "MS")]
    frame_timeout_ms: Option<u64>,
}

fn main() -> ExitCode {
    pipeline::main_with("estimator", run)
}

fn run() -> anyhow::Result<()> {
    let cli = Cli::parse();
    let setup = RunSetup::load("estimator", &cli.common).context("loading the run's settings")?;
    let mut node = setup
        .estimator_node(
            cli.frame_timeout_ms
                .map_or(setup.timeouts().frame, Duration::from_millis),
        )
        .context("computing the start pose")?;
    let bus = setup.bus()?;
    Driver::new(&bus, &setup).estimator(&mut node)?;
    Ok(())
}
