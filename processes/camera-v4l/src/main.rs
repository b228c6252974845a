//! `camera-v4l`: the USB camera of the rig's planar experiments. Captures grey frames (V4L2,
//! cargo feature `v4l`), finds the bright tip marker (threshold, connected component,
//! sub-pixel centroid), maps it to the xoz plane with the calibrated homography and publishes
//! it on `softarm/marker` (`softarm::node::ExternalCameraNode`; the device is read here).
//! `--calibrate FILE` computes that homography from point pairs.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, bail};
use clap::Parser;
use softarm::pipeline::{self, CommonArgs};

use softarm_camera_v4l::homography;

#[cfg(feature = "v4l")]
mod capture;

/// The USB camera: grey frames, the bright marker's sub-pixel centroid, the plane homography
/// (table `[camera_v4l]` of the rig file), published on softarm/marker. Real time only. Built without
/// the cargo feature `v4l` it can only calibrate.
///
/// --calibrate FILE: reads `u,v,x,z` lines (marker pixel, its plane point in m; at least 4
/// points, not collinear), prints the `homography = [...]` lines for the rig file and the RMS
/// reprojection error, and exits.
#[derive(Debug, Parser)]
#[command(name = "camera-v4l", version, about, long_about)]
struct Cli {
    #[command(flatten)]
    common: CommonArgs,
    /// Rig settings file (default: launch/rig.toml, compiled in).
    #[arg(long, value_name = "FILE")]
    rig_config: Option<PathBuf>,
    /// Compute the homography from a file of `u,v,x,z` point pairs, print it and exit.
    #[arg(long, value_name = "FILE")]
    calibrate: Option<PathBuf>,
}

fn main() -> ExitCode {
    pipeline::main_with("camera-v4l", run)
}

fn calibrate(path: &std::path::Path) -> anyhow::Result<()> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let pairs =
        homography::parse_pairs(&text).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    let (h, rms) = homography::estimate(&pairs).with_context(|| format!("{}", path.display()))?;
    println!(
        "# {} point pairs, RMS reprojection error {:.3} mm",
        pairs.len(),
        rms * 1e3
    );
    println!("homography = [");
    for r in 0..3 {
        println!("    [{:e}, {:e}, {:e}],", h[(r, 0)], h[(r, 1)], h[(r, 2)]);
    }
    println!("]");
    Ok(())
}

fn run() -> anyhow::Result<()> {
    let cli = Cli::parse();
    if let Some(p) = &cli.calibrate {
        return calibrate(p);
    }
    let setup = pipeline::RunSetup::load("camera-v4l", &cli.common)
        .context("loading the run's settings")?;
    if setup.clock.is_lockstep() {
        bail!("camera-v4l runs in real time only (--clock realtime)");
    }
    let rig = softarm::rig::config::RigSettings::load_or_default(cli.rig_config.as_deref())
        .context("loading the rig settings")?;
    capture_and_publish(&setup, &rig.camera_v4l)
}

#[cfg(feature = "v4l")]
fn capture_and_publish(
    setup: &pipeline::RunSetup,
    s: &softarm::rig::config::CameraV4lSettings,
) -> anyhow::Result<()> {
    let mut source = capture::V4lSource::open(s)?;
    let bus = setup.bus()?;
    let mut node = softarm::node::ExternalCameraNode::new();
    softarm::pipeline::driver::Driver::new(&bus, setup).external_camera(&mut node, &mut source)?;
    tracing::info!(
        frames = source.frames,
        published = node.published(),
        missed = node.missed(),
        "capture stopped"
    );
    Ok(())
}

#[cfg(not(feature = "v4l"))]
fn capture_and_publish(
    _setup: &pipeline::RunSetup,
    s: &softarm::rig::config::CameraV4lSettings,
) -> anyhow::Result<()> {
    bail!(
        "camera-v4l was built without the cargo feature `v4l`, so it cannot capture from {}: \
         build it with `cargo build --release -p softarm-camera-v4l --features v4l` (needs \
         libclang: apt-get install libclang-dev)",
        s.device
    )
}
