//! `estimator`: the tip estimator stage (`estimate::Estimator`, a Kalman filter with gating)
//! between the camera (`softarm/marker`) and the smc (`softarm/state`).

use std::process::ExitCode;

use anyhow::Context;
use clap::Parser;
use softarm::estimate::Estimator;
use softarm::msg::{MarkerSample, StateEstimate};
use softarm::pipeline::{self, CommonArgs, RunSetup};
use softarm::services::{MarkerService, StateService};

/// The tip estimator: fuses the marker frames of softarm/marker and publishes the tip state on
/// softarm/state, valid at the capture time of the last accepted frame (the smc extrapolates it
/// to its tick). Before the first accepted frame it publishes the start pose's tip at rest.
///
/// Lockstep: one estimate per tick, when the camera's "tick complete" sample arrives; exits
/// after the last tick. Real time: one estimate per marker sample, until SIGINT/SIGTERM.
#[derive(Debug, Parser)]
#[command(name = "estimator", version, about, long_about)]
struct Cli {
    #[command(flatten)]
    common: CommonArgs,
}

fn main() -> ExitCode {
    pipeline::main_with("estimator", run)
}

fn run() -> anyhow::Result<()> {
    let cli = Cli::parse();
    let setup = RunSetup::load("estimator", &cli.common).context("loading the run's settings")?;
    let start = setup.start_estimate().context("computing the start pose")?;
    let mut estimator = Estimator::new(setup.control.tip_filter.clone());
    let bus = setup.bus()?;
    let markers = bus.open_receiver::<MarkerService>()?;
    let state = bus.open_sender::<StateService>()?;
    pipeline::ready(setup.name);
    let clock = setup.clock;
    let lockstep = clock.is_lockstep();
    // The last accepted frame and the time it was received, for the trace stamps.
    let mut fused: Option<(MarkerSample, u64)> = None;
    let mut rejected = false;
    let mut seq = 0u64;
    let mut on_marker = |m: MarkerSample| -> pipeline::Result<bool> {
        let _span = softarm::tick_span!("estimator", frame_seq = m.frame_seq).entered();
        let received_ns = if lockstep {
            m.t_ns
        } else {
            pipeline::monotonic_ns()
        };
        if m.is_valid() {
            let outcome = estimator.on_frame(
                clock.secs(received_ns),
                clock.secs(m.t_capture_ns),
                m.position(),
                m.velocity(),
            );
            rejected = !outcome.is_accepted();
            if outcome.is_accepted() {
                fused = Some((m, received_ns));
            }
        }
        if lockstep && !m.completes_tick() {
            return Ok(false);
        }
        let t_now = clock.secs(received_ns);
        let tip = estimator.latest().unwrap_or(start);
        let published_ns = if lockstep {
            m.t_ns
        } else {
            pipeline::monotonic_ns()
        };
        let mut flags = 0;
        if estimator.latest().is_none() || estimator.is_stale(t_now) {
            flags |= StateEstimate::FLAG_STALE;
        }
        if rejected {
            flags |= StateEstimate::FLAG_REJECTED;
        }
        let (frame, frame_received_ns) = fused.unwrap_or_default();
        state.send(StateEstimate {
            seq,
            t_ns: published_ns,
            frame_seq: frame.frame_seq,
            t_capture_ns: frame.t_capture_ns,
            t_camera_publish_ns: frame.t_ns,
            t_estimator_receive_ns: frame_received_ns,
            t_estimator_publish_ns: published_ns,
            t_state_ns: clock.ns(tip.t_s),
            tip_position_m: [tip.position_m.x, tip.position_m.y, tip.position_m.z],
            tip_velocity_m_s: [tip.velocity_m_s.x, tip.velocity_m_s.y, tip.velocity_m_s.z],
            flags,
            ..StateEstimate::default()
        })?;
        seq += 1;
        Ok(lockstep && setup.plan.tick_of_ns(m.t_ns) >= setup.plan.last_tick)
    };
    pipeline::wait_for(&markers, &|| "the next marker".into(), &mut on_marker)?;
    let (accepted, rejected) = estimator.counts();
    tracing::info!(accepted, rejected, published = seq, "estimator stopped");
    Ok(())
}
