//! A stage under the launcher: the kernel's parent-death signal, the orphan check, and the
//! cleanup of the run's shared memory by the last stage when the launcher is gone.
//!
//! The launcher puts its process id in [`LAUNCHER_PID_ENV`] of every stage it starts. A stage
//! that finds it there ([`watch_launcher`], called first thing by [`super::main_with`]) asks
//! the kernel for SIGTERM when its parent dies (`prctl(PR_SET_PDEATHSIG)`, set in the stage
//! itself: the launcher cannot set it between fork and exec without `unsafe`), then checks that
//! its parent is still the launcher (`getppid`): a launcher that died before the `prctl` would
//! send nothing, so that stage stops at once. SIGTERM ends a stage as the launcher's own stop
//! does (pressure-io writes its safe pressures first). Linux sends the signal when the
//! *thread* that started the child exits: the launcher starts every stage from its main
//! thread, which lives until the process ends.
//!
//! With the launcher dead nobody removes the run's files, so an orphaned stage, once its own
//! ports and node are gone, removes them if no live node of the run is left
//! ([`cleanup_if_last`]). The recorder, stopped last by the launcher, also stays last here: it
//! records until pressure-io's final (safe) write has come.
//!
//! A stage run by hand has no [`LAUNCHER_PID_ENV`]: none of this applies to it.

use std::sync::OnceLock;

use nix::sys::signal::Signal;
use nix::unistd::{Pid, getppid};

use crate::services::{RunConfig, cleanup_prefix, live_nodes};

/// Environment variable in which the launcher hands its process id to the stages it starts.
pub const LAUNCHER_PID_ENV: &str = "SOFTARM_LAUNCHER_PID";

static LAUNCHER: OnceLock<Option<i32>> = OnceLock::new();

/// The launcher's pid of [`LAUNCHER_PID_ENV`], if this process was started by one.
pub fn launcher_pid() -> Option<i32> {
    *LAUNCHER.get_or_init(|| {
        std::env::var(LAUNCHER_PID_ENV)
            .ok()
            .and_then(|v| v.trim().parse::<i32>().ok())
            .filter(|p| *p > 1)
    })
}

/// What [`watch_launcher`] found.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Watch {
    /// Not started by the launcher: nothing watched.
    NoLauncher,
    /// The kernel sends SIGTERM when the launcher dies.
    Watching,
    /// The launcher was already gone (the process stops at once).
    LauncherGone,
}

/// Under a launcher ([`LAUNCHER_PID_ENV`] set): applies the real-time scheduling the launcher
/// asked for (`--realtime`: [`super::affinity::REALTIME_ENV`]), requests SIGTERM at the
/// launcher's death and checks that it is still alive; if it is not, requests the stop at once (see the module
/// docs). Call it first thing in `main`, after the signal handler is installed.
pub fn watch_launcher() -> Watch {
    let Some(pid) = launcher_pid() else {
        return Watch::NoLauncher;
    };
    // `--realtime`: memory locked and SCHED_FIFO before any thread starts (they inherit it).
    if let Some(priority) = super::affinity::realtime_priority_from_env() {
        for w in super::affinity::apply_realtime(priority) {
            eprintln!("warning: {w}");
        }
    }
    if let Err(e) = nix::sys::prctl::set_pdeathsig(Signal::SIGTERM) {
        // Cannot happen on Linux with a valid signal; the heartbeat still covers pressure-io.
        eprintln!("warning: cannot set the parent-death signal: {e}");
    }
    // Closes the race: the launcher may have died between our fork and the prctl.
    if getppid() == Pid::from_raw(pid) {
        Watch::Watching
    } else {
        eprintln!("the launcher (pid {pid}) is gone: stopping");
        super::request_stop();
        Watch::LauncherGone
    }
}

/// Whether this process was started by the launcher and the launcher is gone (its parent is
/// another process now).
pub fn orphaned() -> bool {
    launcher_pid().is_some_and(|pid| getppid() != Pid::from_raw(pid))
}

/// How long an orphaned stage waits, after its own node is gone, for the other stages' nodes
/// to go, so that it can remove the run's files.
pub const ORPHAN_CLEANUP_WAIT: std::time::Duration = std::time::Duration::from_secs(2);

/// With the launcher gone: waits up to [`ORPHAN_CLEANUP_WAIT`] until no live node of the run
/// is left, then removes the run's files (`cleanup_prefix`); returns how many files were
/// removed (0 when a stage still runs after the wait, or another stage removed them first).
/// Every stage waits: the parent-death signal stops them all at once, and two stages that
/// each checked once, while the other's node was still there, left every file behind. Call
/// it after this process's own node is dropped.
pub fn cleanup_if_last() -> usize {
    if !orphaned() {
        return 0;
    }
    let Ok(run) = RunConfig::from_env() else {
        return 0;
    };
    let end = std::time::Instant::now() + ORPHAN_CLEANUP_WAIT;
    while !matches!(live_nodes(&run), Ok(0)) && std::time::Instant::now() < end {
        std::thread::sleep(std::time::Duration::from_millis(10));
    }
    match live_nodes(&run) {
        Ok(0) => match cleanup_prefix(run.prefix()) {
            // Another stage removed them first.
            Ok(0) => 0,
            Ok(n) => {
                eprintln!(
                    "the launcher is gone: removed the run's {n} shared-memory files (prefix {})",
                    run.prefix()
                );
                n
            }
            Err(e) => {
                eprintln!("the launcher is gone: cannot remove the run's files: {e}");
                0
            }
        },
        _ => 0,
    }
}

/// pressure-io's watch of the launcher's heartbeat (`softarm/heartbeat`): lost once no
/// heartbeat has come for longer than the timeout, counted from the watch's start until the
/// first one.
#[derive(Debug, Clone, Copy)]
pub struct HeartbeatWatch {
    timeout_ns: u64,
    last_ns: u64,
    beats: u64,
}

impl HeartbeatWatch {
    /// A watch started at `now_ns` that is lost after `timeout` of silence.
    pub fn new(timeout: std::time::Duration, now_ns: u64) -> Self {
        Self {
            timeout_ns: u64::try_from(timeout.as_nanos()).unwrap_or(u64::MAX),
            last_ns: now_ns,
            beats: 0,
        }
    }

    /// A heartbeat was received at `now_ns`.
    pub fn beat(&mut self, now_ns: u64) {
        self.last_ns = self.last_ns.max(now_ns);
        self.beats += 1;
    }

    /// Whether the launcher is lost at `now_ns`: silent for longer than the timeout.
    pub fn lost(&self, now_ns: u64) -> bool {
        now_ns.saturating_sub(self.last_ns) > self.timeout_ns
    }

    /// Heartbeats received.
    pub fn beats(&self) -> u64 {
        self.beats
    }

    /// How long it has been silent at `now_ns`, ms.
    pub fn silent_ms(&self, now_ns: u64) -> f64 {
        now_ns.saturating_sub(self.last_ns) as f64 * 1e-6
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;

    const MS: u64 = 1_000_000;

    /// The watch trips only after more than the timeout of silence, from its start until the
    /// first beat and from the last beat after it.
    #[test]
    fn heartbeat_watch_trips_after_the_timeout_of_silence() {
        let mut w = HeartbeatWatch::new(Duration::from_millis(100), 1_000 * MS);
        assert!(!w.lost(1_100 * MS), "start grace: exactly the timeout");
        assert!(w.lost(1_101 * MS), "no beat since the start");
        w.beat(1_050 * MS);
        assert!(!w.lost(1_150 * MS));
        for k in 0..100 {
            w.beat((1_150 + 10 * k) * MS);
            assert!(!w.lost((1_155 + 10 * k) * MS));
        }
        let last = (1_150 + 990) * MS;
        assert!(!w.lost(last + 100 * MS));
        assert!(w.lost(last + 100 * MS + 1));
        // A beat stamped late (out of order) never moves the last beat back.
        w.beat(last - 50 * MS);
        assert!(w.lost(last + 101 * MS));
        assert_eq!(w.beats(), 102);
    }

    #[test]
    fn no_launcher_no_orphan() {
        // The test binary is not started by the launcher.
        if std::env::var_os(LAUNCHER_PID_ENV).is_none() {
            assert_eq!(launcher_pid(), None);
            assert!(!orphaned());
            assert_eq!(watch_launcher(), Watch::NoLauncher);
            assert_eq!(cleanup_if_last(), 0);
        }
    }
}
