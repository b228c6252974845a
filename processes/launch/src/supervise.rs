//! Starting the stages in order, supervising them until the run ends (restarts, signals, the
//! run's duration or, in lockstep, every stage done), and stopping them in order (restart.rs).

use std::time::{Duration, Instant};

use softarm::msg::LauncherHeartbeat;

use crate::latency::LatencyMonitor;
use crate::plan::Plan;
use crate::restart::{self, MAX_RESTARTS};
use crate::signals::{self, Heartbeat};
use crate::stage::{self, Running};

/// Starts the plan's stages in order, each once the previous is ready; stops at the first
/// that fails to start. Returns the stages started and whether all were.
pub fn start_all(plan: &Plan, heartbeat: &mut Heartbeat) -> (Vec<Running>, bool) {
    let mut stages = Vec::new();
    for s in &plan.stages {
        match stage::spawn(plan, s, heartbeat) {
            Ok(child) => {
                println!("softarm-launch: started {} (pid {})", s.name, child.id());
                stages.push(Running {
                    plan: s.clone(),
                    child,
                    status: None,
                    restarts: 0,
                });
            }
            Err(e) => {
                eprintln!("softarm-launch: {e:#}");
                return (stages, false);
            }
        }
    }
    (stages, true)
}

/// What the supervisor found a stage doing.
enum Check {
    /// Running (or just restarted).
    Running,
    /// Done: a lockstep stage that finished its run.
    Done,
    /// Exited and not recovered: the run fails.
    Failed,
}

/// Supervises the stages until the end of the run (real time: its duration; lockstep: every
/// stage done), a signal, or a stage that fails and is not recovered by a restart; polls the
/// latency summaries and beats the heartbeat meanwhile. Returns whether a stage failed.
pub fn supervise(
    plan: &Plan,
    stages: &mut [Running],
    monitor: &mut LatencyMonitor,
    heartbeat: &mut Heartbeat,
) -> anyhow::Result<bool> {
    let end = Instant::now() + Duration::from_secs_f64(plan.run_s);
    let mut failed = false;
    while !failed && !signals::stop_requested() {
        let mut all_done = true;
        for s in stages.iter_mut() {
            match check(plan, s, heartbeat)? {
                Check::Running => all_done = false,
                Check::Done => {}
                Check::Failed => {
                    failed = true;
                    break;
                }
            }
        }
        if (plan.lockstep() && all_done) || (!plan.lockstep() && Instant::now() >= end) {
            break;
        }
        monitor.poll()?;
        heartbeat.sleep(Duration::from_millis(LauncherHeartbeat::PERIOD_MS));
    }
    Ok(failed)
}

/// Looks at stage `s`: still running, done (lockstep), restarted after an early exit (real
/// time, at most [`MAX_RESTARTS`] times), or failed.
fn check(plan: &Plan, s: &mut Running, heartbeat: &mut Heartbeat) -> anyhow::Result<Check> {
    if s.status.is_none() {
        s.status = s.child.try_wait()?;
    }
    let Some(status) = s.status else {
        return Ok(Check::Running);
    };
    if plan.lockstep() && status.success() {
        return Ok(Check::Done);
    }
    eprintln!("softarm-launch: stage {} exited: {status}", s.name());
    if s.plan.restartable && s.restarts < MAX_RESTARTS && restart(plan, s, heartbeat) {
        return Ok(Check::Running);
    }
    Ok(Check::Failed)
}

/// Restarts stage `s` (the recorder appending to its log); returns whether it is ready again.
fn restart(plan: &Plan, s: &mut Running, heartbeat: &mut Heartbeat) -> bool {
    s.restarts += 1;
    eprintln!(
        "softarm-launch: restarting {} ({}/{MAX_RESTARTS})",
        s.name(),
        s.restarts
    );
    s.plan.args = restart::restart_args(s.name(), &s.plan.args);
    match stage::spawn(plan, &s.plan, heartbeat) {
        Ok(child) => {
            println!(
                "softarm-launch: restarted {} (pid {})",
                s.name(),
                child.id()
            );
            s.child = child;
            s.status = None;
            true
        }
        Err(e) => {
            eprintln!("softarm-launch: {e:#}");
            false
        }
    }
}

/// Stops the stages (restart.rs): the control chain first, so pressure-io sees its commands
/// stop and goes to safe pressures (its deadline is 10 ms) while the recorder still records;
/// then pressure-io, rig-sim, and the recorder last.
pub fn stop_all(stages: &mut [Running], heartbeat: &mut Heartbeat) {
    for name in restart::stop_first() {
        if let Some(s) = stages.iter_mut().find(|s| s.name() == name) {
            stage::stop(s, heartbeat);
        }
    }
    heartbeat.sleep(Duration::from_millis(150));
    for name in restart::stop_last() {
        if let Some(s) = stages.iter_mut().find(|s| s.name() == name) {
            stage::stop(s, heartbeat);
        }
    }
}
