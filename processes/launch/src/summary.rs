//! The end of a run, once every stage stopped: how the stages ended and which were restarted,
//! the removal of the run's shared-memory files, the timing line, the scenario's error table
//! (`softarm report-table` on the recorder's log), the latency table and the merged trace.

use std::process::Command;
use std::time::Duration;

use anyhow::Context;
use softarm::pipeline;
use softarm::services::{cleanup_prefix, files_of_prefix};

use crate::latency::{self, LatencyMonitor};
use crate::plan::Plan;
use crate::profile::Profile;
use crate::signals;
use crate::stage::Running;
use crate::trace;

/// When the run's phases ended, from the launcher's start of the first stage.
pub struct Times {
    /// Every stage ready.
    pub ready: Duration,
    /// The end of the supervision.
    pub wall: Duration,
    /// The signal that ended the run early, if one did.
    pub interrupted: Option<i32>,
}

/// Reports the end of the run and removes its files; `failed` says whether starting or
/// supervising failed. Returns whether the run failed. `monitor` is dropped before the
/// cleanup, which must find no live node of the run.
pub fn summarise(
    plan: &Plan,
    stages: &[Running],
    mut monitor: LatencyMonitor,
    times: &Times,
    mut failed: bool,
) -> anyhow::Result<bool> {
    failed |= !ended_cleanly(stages);
    // pressure-io published its final summary when it stopped.
    monitor.poll()?;
    let summary = monitor.last().copied();
    drop(monitor);
    report_restarts(stages);
    let run = (times.wall - times.ready).as_secs_f64();
    if let Some(sig) = times.interrupted {
        println!(
            "softarm-launch: run interrupted by {} after {run:.2} s of its {:.1} s",
            signals::name(sig),
            plan.run_s
        );
    }
    let removed = cleanup_prefix(plan.prefix())?;
    let left = files_of_prefix(plan.prefix())?;
    if !left.is_empty() {
        eprintln!("softarm-launch: files of the run left behind: {left:?}");
        failed = true;
    }
    println!(
        "softarm-launch: stages ready after {:.2} s; run took {run:.2} s wall ({:.2} simulated s per wall s); removed {removed} shared-memory files",
        times.ready.as_secs_f64(),
        if plan.lockstep() {
            plan.run_s / run.max(1e-9)
        } else {
            1.0
        }
    );
    failed |= !error_table(plan, times.interrupted.is_some())?;
    match summary {
        Some(s) => println!("\n{}", latency::table(&s, plan.lockstep())),
        None => eprintln!("softarm-launch: pressure-io published no latency summary"),
    }
    failed |= !merge_trace(plan);
    Ok(failed)
}

/// Whether every stage ended with exit 0 (SIGTERM ends a stage cleanly); names the others.
fn ended_cleanly(stages: &[Running]) -> bool {
    let mut clean = true;
    for s in stages {
        match s.status {
            Some(st) if st.success() => {}
            Some(st) => {
                eprintln!("softarm-launch: stage {} ended with {st}", s.name());
                clean = false;
            }
            None => clean = false,
        }
    }
    clean
}

/// Names the stages restarted after a crash, with how often.
fn report_restarts(stages: &[Running]) {
    let restarted: Vec<String> = stages
        .iter()
        .filter(|s| s.restarts > 0)
        .map(|s| format!("{} {}", s.name(), s.restarts))
        .collect();
    if !restarted.is_empty() {
        println!(
            "softarm-launch: stages restarted after a crash: {}",
            restarted.join(", ")
        );
    }
}

/// Prints the scenario's error table from the recorder's log; returns false if there is no
/// log, or if the table fails in the sim profile (on the rig there is no true tip, which the
/// table needs, so its absence is no failure of the run). A run `interrupted` before its
/// scenario's first tick (in its pre-roll) has no table: that is said, and is no failure
/// either (the run exits with the signal's code).
fn error_table(plan: &Plan, interrupted: bool) -> anyhow::Result<bool> {
    if !plan.log.exists() {
        eprintln!("softarm-launch: no log at {}", plan.log.display());
        return Ok(false);
    }
    let status = Command::new(plan.bin_dir.join("softarm"))
        .arg("report-table")
        .arg(&plan.log)
        .status()
        .context("running softarm report-table")?;
    if !status.success() && interrupted {
        println!(
            "softarm-launch: no error table for the interrupted run (softarm report-table, above, says why)"
        );
        return Ok(true);
    }
    if !status.success() && plan.cli.profile == Profile::Sim {
        eprintln!("softarm-launch: softarm report-table failed ({status})");
        return Ok(false);
    }
    Ok(true)
}

/// Merges the stages' spans into the `--trace` file, if asked for; returns false if that
/// failed.
fn merge_trace(plan: &Plan) -> bool {
    let (Some(file), Some(dir)) = (&plan.cli.trace, &plan.span_dir) else {
        return true;
    };
    // The critical path first, in the frame's order of travel, then the others.
    use pipeline::Stage as S;
    let order = [
        S::Camera(pipeline::CameraSource::Sim),
        S::Estimator,
        S::Smc,
        S::PressureIo,
        S::RigSim,
        S::Feedforward,
        S::Recorder,
    ]
    .map(S::binary);
    match trace::merge(dir, file, plan.epoch_ns, &order) {
        Ok(m) => {
            println!(
                "trace: {} ({} processes, {} spans, {} frames with a flow); open it in \
                 ui.perfetto.dev",
                file.display(),
                m.processes,
                m.spans,
                m.frames
            );
            let _ = std::fs::remove_dir_all(dir);
            true
        }
        Err(e) => {
            eprintln!("softarm-launch: writing the trace: {e:#}");
            false
        }
    }
}
