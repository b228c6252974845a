//! `softarm report-table LOG` and `softarm cleanup --prefix P`: the error table of a
//! recorder's log (the same table as `softarm simulate`), its latency summary, and the removal
//! of a run's shared-memory files.

use std::path::PathBuf;

use anyhow::{Context, bail};
use clap::Args;
use softarm::msg::Percentiles;
use softarm::pipeline::{self, replay};
use softarm::record::{LogContents, PipelineHeader};
use softarm::sim::{self, Metrics, Sensing, TickRecord};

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

/// Nanoseconds as milliseconds with 3 decimals.
pub fn ms(ns: u64) -> String {
    format!("{:.3}", ns as f64 * 1e-6)
}

/// One row of a latency table, ms.
pub fn latency_line(what: &str, p: &Percentiles) -> String {
    format!(
        "| {what} | {} | {} | {} | {} |",
        ms(p.p50_ns),
        ms(p.p99_ns),
        ms(p.p999_ns),
        ms(p.max_ns)
    )
}

/// What a log is scored on: its ticks (rebuilt from the samples of a recorder's log), the
/// settled window and the metrics. `softarm report-table` prints these and `softarm report`
/// writes them into report.md, so the two agree on every log.
#[derive(Debug, Clone)]
pub struct Scored {
    /// The ticks scored.
    pub ticks: Vec<TickRecord>,
    /// Lockstep ticks of a recorder's log with a sample missing (not scored).
    pub incomplete: u64,
    /// The settled window, s: the log header's, the window of the run as it was recorded (a
    /// pipeline run shortened by `--duration` has it shortened too).
    pub settled_window_s: (f64, f64),
    /// The metrics of the ticks over that window.
    pub metrics: Metrics,
}

/// Scores `log`: rebuilds a recorder's ticks, takes the header's settled window, computes the
/// metrics. Fails on a log without a complete tick.
pub fn score(log: &LogContents) -> anyhow::Result<Scored> {
    let (ticks, incomplete) = if log.pipeline().is_some() {
        let r = replay::rebuild(log).context("rebuilding the ticks from the samples")?;
        (r.ticks, r.incomplete)
    } else {
        (log.ticks().cloned().collect(), 0)
    };
    if ticks.is_empty() {
        bail!(
            "the log holds no complete tick of its scenario, so there are no errors to score \
             (a run stopped during its pre-roll, before the scenario's first tick, has none)"
        );
    }
    let settled_window_s = log.header.settled_window_s;
    let metrics = sim::metrics(&ticks, settled_window_s);
    Ok(Scored {
        ticks,
        incomplete,
        settled_window_s,
        metrics,
    })
}

/// The latency table of a recorder's log with settings `p` (markdown, one line each).
pub fn latency_table(log: &LogContents, p: &PipelineHeader) -> Vec<String> {
    let lat = replay::latency(log);
    let clock = if p.clock == "lockstep" {
        "simulated time"
    } else {
        "CLOCK_MONOTONIC"
    };
    vec![
        format!(
            "latency of each camera frame's first written command, ms ({clock}, {} frames):",
            lat.frames
        ),
        String::new(),
        "| hop | p50 | p99 | p99.9 | max |".into(),
        "|---|---:|---:|---:|---:|".into(),
        latency_line(
            "frame capture -> pressures written (includes the camera's delay)",
            &lat.capture_to_written,
        ),
        latency_line(
            "camera publish -> pressures written (the pipeline)",
            &lat.camera_to_written,
        ),
    ]
}

/// Runs `softarm report-table`.
pub fn run(args: &ReportTableArgs) -> anyhow::Result<()> {
    let log = softarm::record::read_log(&args.log)
        .with_context(|| format!("reading {}", args.log.display()))?;
    println!("{}", crate::export::read_summary(&args.log, &log));
    let sc = pipeline::load_scenario(&log.header.scenario)
        .with_context(|| format!("the log's scenario `{}`", log.header.scenario))?;
    let sensing = Sensing::from_name(&log.header.sensing).unwrap_or(Sensing::Camera);
    let scored = score(&log).with_context(|| args.log.display().to_string())?;
    let row = simulate::to_json(
        &sc,
        sensing,
        &log.header.preset,
        log.header.seed,
        &scored.metrics,
    );
    simulate::print_header();
    simulate::print_row(&row);
    println!(
        "ticks: {} scored{}; settled window {} .. {} s",
        scored.ticks.len(),
        if scored.incomplete > 0 {
            format!(", {} incomplete (a sample missing)", scored.incomplete)
        } else {
            String::new()
        },
        scored.settled_window_s.0,
        scored.settled_window_s.1
    );
    if let Some(p) = log.pipeline() {
        println!();
        for line in latency_table(&log, p) {
            if !line.is_empty() {
                println!("{line}");
            }
        }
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
