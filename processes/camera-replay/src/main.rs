//! `camera-replay`: replays the marker samples of a recorded run (a recorder's log, or a CSV
//! of `t_s,x,y,z`) on `softarm/marker` at their recorded timing, so that a rig run can be
//! replayed through the pipeline offline.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use anyhow::{Context, bail};
use clap::Parser;
use softarm::msg::{MarkerSample, RigState};
use softarm::pipeline::{self, Clock, CommonArgs, RunSetup};
use softarm::services::{MarkerService, RigService};

mod source;

/// Replays recorded marker samples on softarm/marker.
///
/// Real time: each sample is published when its recorded publish time (since the recorded
/// run's start) has passed since this run's epoch, with its capture time shifted the same way;
/// samples already late by more than 50 ms when it starts are skipped (counted). Lockstep: at
/// each rig state (tick k) it publishes the samples recorded for that tick (publish time in
/// (t_{k-1}, t_k]), the last one flagged "tick complete", or a "no frame" sample: a lockstep
/// log replayed in lockstep gives the recorded run's markers exactly.
#[derive(Debug, Parser)]
#[command(name = "camera-replay", version, about, long_about)]
struct Cli {
    #[command(flatten)]
    common: CommonArgs,
    /// The recorder's log, or a CSV (`.csv`) of t_s,x,y,z (s since the run's start, m).
    #[arg(long, value_name = "FILE")]
    replay: PathBuf,
}

fn main() -> ExitCode {
    pipeline::main_with("camera-replay", run)
}

fn sample(seq: u64, t_ns: u64, t_capture_ns: u64, r: &source::Replayed) -> MarkerSample {
    let mut m = MarkerSample::new(seq, t_ns, r.frame_seq, t_capture_ns, r.position_m);
    if let Some(v) = r.velocity_m_s {
        m.velocity_m_s = v;
        m.flags |= MarkerSample::FLAG_HAS_VELOCITY;
    }
    m
}

fn run() -> anyhow::Result<()> {
    let cli = Cli::parse();
    let setup =
        RunSetup::load("camera-replay", &cli.common).context("loading the run's settings")?;
    let samples = source::load(&cli.replay)?;
    let bus = setup.bus()?;
    let rig = match setup.clock {
        Clock::Lockstep(_) => Some(bus.open_receiver::<RigService>()?),
        Clock::Realtime { .. } => None,
    };
    let marker = bus.open_sender::<MarkerService>()?;
    tracing::info!(samples = samples.len(), file = %cli.replay.display(), "replaying");
    pipeline::ready(setup.name);
    let mut seq = 0u64;
    let mut next = 0usize;
    match setup.clock {
        Clock::Lockstep(plan) => {
            let Some(rig) = rig else {
                bail!("lockstep without the rig receiver");
            };
            pipeline::wait_for(&rig, &|| "the next rig state".into(), |r: RigState| {
                let k = plan.tick_of_ns(r.t_ns);
                let t_k = plan.t_ns(k);
                let first = next;
                while next < samples.len() && samples[next].t_publish_ns <= t_k {
                    next += 1;
                }
                if first == next {
                    marker.send(MarkerSample::no_frame(seq, r.t_ns))?;
                    seq += 1;
                }
                for (i, s) in samples[first..next].iter().enumerate() {
                    let mut m = sample(seq, r.t_ns, s.t_capture_ns, s);
                    if first + i + 1 == next {
                        m.flags |= MarkerSample::FLAG_TICK_COMPLETE;
                    }
                    marker.send(m)?;
                    seq += 1;
                }
                Ok(k >= plan.last_tick)
            })?;
        }
        Clock::Realtime { epoch_ns } => {
            let mut skipped = 0u64;
            while next < samples.len() && !pipeline::stop_requested() {
                let s = &samples[next];
                let due = epoch_ns + s.t_publish_ns;
                let now = pipeline::monotonic_ns();
                if now + 1_000_000 < due {
                    // Sleep until due (at most 100 ms at a time, to see a stop request).
                    let d = Duration::from_nanos((due - now).min(100_000_000));
                    pipeline::sleep(&bus, d);
                    continue;
                }
                next += 1;
                if now > due + 50_000_000 {
                    skipped += 1;
                    continue;
                }
                marker.send(sample(seq, now, epoch_ns + s.t_capture_ns, s))?;
                seq += 1;
            }
            tracing::info!(published = seq, skipped, "replay complete");
            while pipeline::sleep(&bus, Duration::from_millis(100)) {}
        }
    }
    tracing::info!(published = seq, "camera-replay stopped");
    Ok(())
}
