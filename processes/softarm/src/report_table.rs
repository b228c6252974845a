//! `softarm report-table LOG` and `softarm cleanup --prefix P`: the error table of a
//! recorder's log (the same table as `softarm simulate`), its latency summary, and the removal
//! of a run's shared-memory files.

use std::path::PathBuf;

use anyhow::{Context, bail};
use clap::Args;
use softarm::msg::Percentiles;
use softarm::pipeline::{self, replay};
use softarm::sim::{self, Sensing};

use crate::simulate;

/// Arguments of `softarm report-table`.
#[derive(Debug, Args)]
pub struct ReportTableArgs {
    /// A log written by the pipeline's recorder (or by `softarm simulate --log`).
    log: PathBuf,
}

/// Arguments of `softarm cleanup`.
#[derive(Debug, Args)]
pub struct CleanupArgs {
    /// The run's iceoryx2 prefix; only call this when no process of the run is alive.
    #[arg(long)]
    prefix: String,
}

fn ms(ns: u64) -> String {
    format!("{:.3}", ns as f64 * 1e-6)
}

fn latency_line(what: &str, p: &Percentiles) -> String {
    format!(
        "| {what} | {} | {} | {} | {} |",
        ms(p.p50_ns),
        ms(p.p99_ns),
        ms(p.p999_ns),
        ms(p.max_ns)
    )
}

/// Runs `softarm report-table`.
pub fn run(args: &ReportTableArgs) -> anyhow::Result<()> {
    let log = softarm::record::read_log(&args.log)
        .with_context(|| format!("reading {}", args.log.display()))?;
    println!("{}", crate::export::read_summary(&args.log, &log));
    let sc = pipeline::load_scenario(&log.header.scenario)
        .with_context(|| format!("the log's scenario `{}`", log.header.scenario))?;
    let sensing = match log.header.sensing.as_str() {
        "ideal" => Sensing::Ideal,
        _ => Sensing::Camera,
    };
    let pipeline_run = log.pipeline().cloned();
    let (ticks, incomplete) = if pipeline_run.is_some() {
        let r = replay::rebuild(&log)?;
        (r.ticks, r.incomplete)
    } else {
        (log.ticks().cloned().collect(), 0)
    };
    if ticks.is_empty() {
        bail!("{} holds no complete tick", args.log.display());
    }
    let metrics = sim::metrics(&ticks, sc.settled_window_s());
    let row = simulate::to_json(&sc, sensing, &log.header.preset, log.header.seed, &metrics);
    simulate::print_header();
    simulate::print_row(&row);
    println!(
        "ticks: {} scored{}",
        ticks.len(),
        if incomplete > 0 {
            format!(", {incomplete} incomplete (a sample missing)")
        } else {
            String::new()
        }
    );
    if let Some(p) = pipeline_run {
        let lat = replay::latency(&log);
        let clock = if p.clock == "lockstep" {
            "simulated time"
        } else {
            "CLOCK_MONOTONIC"
        };
        println!();
        println!(
            "latency of each camera frame's first written command, ms ({clock}, {} frames):",
            lat.frames
        );
        println!("| hop | p50 | p99 | p99.9 | max |");
        println!("|---|---:|---:|---:|---:|");
        println!(
            "{}",
            latency_line(
                "frame capture -> pressures written (includes the camera's delay)",
                &lat.capture_to_written
            )
        );
        println!(
            "{}",
            latency_line(
                "camera publish -> pressures written (the pipeline)",
                &lat.camera_to_written
            )
        );
        for l in replay::Samples::of(&log).losses {
            if l.lost > 0 || l.restarts > 0 {
                println!(
                    "loss: {}: {} of {} samples lost, {} publisher restarts",
                    l.service,
                    l.lost,
                    l.received + l.lost,
                    l.restarts
                );
            }
        }
    }
    Ok(())
}

/// Runs `softarm cleanup`.
pub fn cleanup(args: &CleanupArgs) -> anyhow::Result<()> {
    let removed = softarm::services::cleanup_prefix(&args.prefix)
        .with_context(|| format!("removing the files of prefix {}", args.prefix))?;
    println!("removed {removed} files of prefix {}", args.prefix);
    Ok(())
}
