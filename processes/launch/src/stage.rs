//! One stage's process: started with the run's environment and placement, waited for until it
//! prints READY (its later output forwarded, tagged with its name), and stopped with SIGTERM,
//! then SIGKILL after a grace time.

use std::io::{BufRead, BufReader};
use std::os::unix::process::CommandExt as _;
use std::process::{Child, ChildStdout, Command, ExitStatus, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use softarm::msg::LauncherHeartbeat;
use softarm::pipeline::affinity;

use crate::plan::Plan;
use crate::profile::StagePlan;
use crate::signals::{self, Heartbeat};

/// Time a stage gets to exit after SIGTERM before SIGKILL.
const STOP_GRACE: Duration = Duration::from_secs(5);

/// A supervised stage: what was started, its process, and how it ended.
pub struct Running {
    /// Its name, program and arguments (the arguments of its last restart).
    pub plan: StagePlan,
    /// Its process.
    pub child: Child,
    /// Its exit status, once it exited.
    pub status: Option<ExitStatus>,
    /// How often it was restarted.
    pub restarts: u32,
}

impl Running {
    /// The stage's name.
    pub fn name(&self) -> &'static str {
        self.plan.name
    }
}

/// Starts `stage` (with its `--realtime` SCHED_FIFO priority, if any), places it on its CPUs
/// (if any: before it opens anything, all its threads, so the ones it starts later inherit
/// the placement) and waits for its READY line; forwards its later stdout to ours.
pub fn spawn(plan: &Plan, stage: &StagePlan, heartbeat: &mut Heartbeat) -> anyhow::Result<Child> {
    let name = stage.name;
    let (cpus, realtime) = plan.placement(name);
    let mut cmd = Command::new(&stage.program);
    cmd.args(&stage.args)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        // Its own process group: Ctrl-C reaches the launcher only, which stops the stages in
        // order.
        .process_group(0);
    for (k, v) in &plan.env {
        cmd.env(k, v);
    }
    // `--realtime`: the stage locks its memory and takes SCHED_FIFO first thing.
    if let Some(p) = realtime {
        cmd.env(affinity::REALTIME_ENV, p.to_string());
    }
    let mut child = signals::unblocked_for_child(|| cmd.spawn())
        .with_context(|| format!("starting {name} ({})", stage.program.display()))?;
    affinity::place_child(&mut child, cpus).with_context(|| format!("placing {name} (--cpus)"))?;
    let stdout = child.stdout.take().context("the stage's stdout")?;
    let ready = forward(stdout, name);
    wait_ready(&mut child, &ready, name, plan.ready_timeout, heartbeat)?;
    if realtime.is_some() {
        report_realtime(name, &child);
    }
    Ok(child)
}

/// Forwards the stage's standard output to ours, each line tagged `[name]`, from a thread;
/// its READY line is not printed but reported on the returned channel.
fn forward(stdout: ChildStdout, name: &str) -> mpsc::Receiver<()> {
    let (tx, rx) = mpsc::channel();
    let tag = name.to_string();
    std::thread::spawn(move || {
        let mut ready_sent = false;
        for line in BufReader::new(stdout).lines().map_while(Result::ok) {
            if !ready_sent && line.starts_with("READY ") {
                ready_sent = true;
                let _ = tx.send(());
            } else {
                println!("[{tag}] {line}");
            }
        }
    });
    rx
}

/// Waits (beating the heartbeat) for the stage's READY line on `ready`; errors if it exits
/// first, and kills it if it stays silent for `timeout` or the launcher is asked to stop.
fn wait_ready(
    child: &mut Child,
    ready: &mpsc::Receiver<()>,
    name: &str,
    timeout: Duration,
    heartbeat: &mut Heartbeat,
) -> anyhow::Result<()> {
    let deadline = Instant::now() + timeout;
    loop {
        heartbeat.beat();
        match ready.recv_timeout(Duration::from_millis(LauncherHeartbeat::PERIOD_MS / 2)) {
            Ok(()) => return Ok(()),
            Err(mpsc::RecvTimeoutError::Disconnected) => {
                let status = child.wait()?;
                bail!("{name} exited before it was ready ({status})");
            }
            Err(mpsc::RecvTimeoutError::Timeout) => {}
        }
        if signals::stop_requested() || Instant::now() > deadline {
            let _ = child.kill();
            let _ = child.wait();
            if signals::stop_requested() {
                bail!("interrupted while starting {name}");
            }
            bail!("{name} printed no READY line within {timeout:?}");
        }
    }
}

/// Prints the scheduling the kernel reports for a `--realtime` stage once it is ready (it set
/// it before its READY line, or warned why not).
fn report_realtime(name: &str, child: &Child) {
    match affinity::scheduling_of(child.id()) {
        Some(s) if s.policy == 1 => println!("softarm-launch: real time: {name} {s}"),
        Some(s) => println!(
            "softarm-launch: real time refused for {name} ({s}): see its warning; it runs on \
             without it"
        ),
        None => {}
    }
}

/// Sends SIGTERM (through kill(1), so no `unsafe`), waits, and SIGKILLs after the grace time.
pub fn stop(stage: &mut Running, heartbeat: &mut Heartbeat) {
    if stage.status.is_some() {
        return;
    }
    let _ = Command::new("kill")
        .args(["-TERM", &stage.child.id().to_string()])
        .status();
    let deadline = Instant::now() + STOP_GRACE;
    loop {
        if let Ok(Some(s)) = stage.child.try_wait() {
            stage.status = Some(s);
            return;
        }
        if Instant::now() > deadline {
            eprintln!(
                "softarm-launch: {} did not stop within {STOP_GRACE:?}: SIGKILL",
                stage.name()
            );
            let _ = stage.child.kill();
            stage.status = stage.child.wait().ok();
            return;
        }
        heartbeat.sleep(Duration::from_millis(5));
    }
}
