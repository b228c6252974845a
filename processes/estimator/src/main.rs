//! `estimator`: the tip estimator stage (`estimate::Estimator`, a Kalman filter with gating)
//! between the camera (`softarm/marker`) and the smc (`softarm/state`).

use std::process::ExitCode;
use std::time::Duration;

use anyhow::Context;
use clap::Parser;
use softarm::estimate::Estimator;
use softarm::estimate::guard::{MarkerFault, MarkerGuard};
use softarm::msg::{CONTROLLER_COORDS, MarkerSample, StateEstimate};
use softarm::pipeline::watchdog::Watchdog;
use softarm::pipeline::{self, CommonArgs, RunSetup};
use softarm::services::{MarkerService, StateService};

mod watchdog;
use watchdog::Input;

/// The tip estimator: fuses the marker frames of softarm/marker and publishes the tip state on
/// softarm/state, valid at the capture time of the last accepted frame (the smc extrapolates it
/// to its tick). Before the first accepted frame it publishes the start pose's tip at rest.
///
/// Lockstep: one estimate per tick, when the camera's "tick complete" sample arrives; exits
/// after the last tick. Real time: one estimate per marker sample, until SIGINT/SIGTERM.
///
/// Every marker passes a guard first (non-finite values, positions outside the workspace,
/// stamps from the future or too old, repeated or reordered frames and, in real time, a frozen
/// camera are refused and counted). Watchdog (real time): when no good frame came for
/// --frame-timeout-ms, it publishes its last estimate flagged stale, not extrapolated, at each
/// missed deadline and marker until a good frame arrives; each outage is logged once.
#[derive(Debug, Parser)]
#[command(name = "estimator", version, about, long_about)]
struct Cli {
    #[command(flatten)]
    common: CommonArgs,
    /// Time without a good camera frame after which the estimate is published stale (real
    /// time), ms (frames come every 8.3 ms at 120 Hz).
    #[arg(long, default_value_t = 12, value_name = "MS")]
    frame_timeout_ms: u64,
}

/// q^ and q'^ of the estimator as the sample's arrays (zero without a configuration estimate).
fn configuration_arrays(e: &Estimator) -> ([f64; CONTROLLER_COORDS], [f64; CONTROLLER_COORDS]) {
    let mut q = [0.0; CONTROLLER_COORDS];
    let mut qd = [0.0; CONTROLLER_COORDS];
    if let Some((cq, cqd)) = e.configuration() {
        for (d, s) in q.iter_mut().zip(cq.iter()) {
            *d = *s;
        }
        for (d, s) in qd.iter_mut().zip(cqd.iter()) {
            *d = *s;
        }
    }
    (q, qd)
}

fn main() -> ExitCode {
    pipeline::main_with("estimator", run)
}

fn run() -> anyhow::Result<()> {
    let cli = Cli::parse();
    let setup = RunSetup::load("estimator", &cli.common).context("loading the run's settings")?;
    let start = setup.start_estimate().context("computing the start pose")?;
    // q^ is projected after the tip estimate is published (off the critical path): in
    // lockstep right after, in real time once the smc and pressure-io are done with the frame
    // (watchdog::QUIET). The q and qd of an estimate are those of the frame before.
    let mut estimator =
        Estimator::with_configuration(setup.control.tip_filter.clone(), &setup.params)
            .deferring_configuration();
    // Frozen-camera detection in real time only: a noise-free simulated camera repeats values.
    let mut guard = MarkerGuard::for_arm(
        setup.params.arm.sections,
        setup.params.arm.section_natural_length_m,
        setup.control.tip_filter.stale_after_s,
        (!setup.clock.is_lockstep()).then_some(3),
    );
    let mut dog = Watchdog::new(
        "softarm/marker",
        Duration::from_millis(cli.frame_timeout_ms.max(1)),
    );
    let timeout = dog.timeout();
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
    let mut on_marker =
        |input: Input| -> pipeline::Result<bool> {
            let input = match input {
                Input::Quiet => {
                    estimator.update_configuration();
                    return Ok(false);
                }
                Input::Frame(m) => Some(m),
                // The frame deadline passed (real time).
                Input::Silence => None,
            };
            let frame_seq = input.map_or(0, |m| m.frame_seq);
            let _span = softarm::tick_span!("estimator", frame_seq = frame_seq).entered();
            let received_ns = match input {
                Some(m) if lockstep => m.t_ns,
                _ => pipeline::monotonic_ns(),
            };
            if let Some(m) = input {
                let checked = m.is_valid().then(|| guard.check(&m, received_ns));
                if let Some(Err(fault)) = checked
                    && guard.count(fault) == 1
                {
                    tracing::warn!(
                        fault = fault.name(),
                        "marker refused (further ones are counted)"
                    );
                }
                if let Some(Ok(())) = checked {
                    let outcome = estimator.on_frame(
                        clock.secs(received_ns),
                        clock.secs(m.t_capture_ns),
                        m.position(),
                        m.velocity(),
                    );
                    rejected = !outcome.is_accepted();
                    if outcome.is_accepted() {
                        fused = Some((m, received_ns));
                        dog.feed(received_ns);
                    }
                }
                if lockstep && !m.completes_tick() {
                    return Ok(false);
                }
            }
            let silent = !lockstep
                && if input.is_some() {
                    dog.check(received_ns)
                } else {
                    dog.deadline_missed(received_ns)
                };
            if input.is_none() && !silent {
                return Ok(false);
            }
            let t_now = clock.secs(received_ns);
            let tip = estimator.latest().unwrap_or(start);
            let published_ns = if lockstep {
                received_ns
            } else {
                pipeline::monotonic_ns()
            };
            let mut flags = 0;
            if silent || estimator.latest().is_none() || estimator.is_stale(t_now) {
                flags |= StateEstimate::FLAG_STALE;
            }
            if rejected {
                flags |= StateEstimate::FLAG_REJECTED;
            }
            if !estimator.configuration_projected() {
                flags |= StateEstimate::FLAG_FXG;
            }
            let (q, qd) = configuration_arrays(&estimator);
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
                q,
                qd,
                innovation_m: estimator.innovation_m(),
                flags,
                ..StateEstimate::default()
            })?;
            seq += 1;
            if lockstep {
                estimator.update_configuration();
            }
            Ok(lockstep
                && input.is_some_and(|m| setup.plan.tick_of_ns(m.t_ns) >= setup.plan.last_tick))
        };
    if lockstep {
        pipeline::wait_for(&markers, &|| "the next marker".into(), |m| {
            on_marker(Input::Frame(m))
        })?;
    } else {
        watchdog::run_realtime(&markers, timeout, &mut on_marker)?;
    }
    let (accepted, rejected) = estimator.counts();
    let refused: Vec<_> = MarkerFault::ALL
        .iter()
        .zip(guard.counts())
        .filter(|(_, n)| *n > 0)
        .map(|(f, n)| format!("{}: {n}", f.name()))
        .collect();
    tracing::info!(
        accepted,
        rejected,
        refused = ?refused,
        camera_restarts = guard.camera_restarts(),
        watchdog_events = dog.events(),
        published = seq,
        "estimator stopped"
    );
    Ok(())
}
