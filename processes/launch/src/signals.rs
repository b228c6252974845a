//! The launcher's stop signals and its heartbeat.
//!
//! Signals. iceoryx2's signal handler keeps one signal in one slot, and any signal it catches
//! later overwrites it: `timeout -s INT` sends SIGCONT right after SIGINT, which erased the
//! SIGINT before the supervision loop had read it (the run went on to its end in 3 of 4
//! tries). So the launcher blocks SIGINT, SIGTERM and SIGHUP in every thread (first thing in
//! `main`, before any thread exists: threads inherit the mask) and reads them from a signalfd,
//! where each one stays pending until read; each wait of the launcher polls it. A child
//! inherits the mask of the thread that starts it, so SIGINT and SIGTERM are unblocked while
//! a stage is started ([`unblocked_for_child`]). SIGHUP (a closed terminal, a lost ssh
//! session) stops the run as SIGTERM does.
//!
//! Heartbeat. In a real-time run the launcher publishes a `LauncherHeartbeat` on
//! `softarm/heartbeat` every [`LauncherHeartbeat::PERIOD_MS`] ms from every wait of its main
//! thread (starting the stages, supervising, stopping), and starts pressure-io with
//! `--launcher-heartbeat-ms` [`HEARTBEAT_TIMEOUT_MS`]: a launcher that is stopped or hung puts
//! pressure-io in its safe state and ends it.

use std::sync::OnceLock;
use std::time::{Duration, Instant};

use anyhow::Context as _;
use nix::sys::signal::{SigSet, Signal};
use nix::sys::signalfd::{SfdFlags, SignalFd};
use softarm::msg::LauncherHeartbeat;
use softarm::pipeline;
use softarm::services::{Bus, HeartbeatService, Sender};

/// The signals that stop a run.
const STOP_SIGNALS: [Signal; 3] = [Signal::SIGINT, Signal::SIGTERM, Signal::SIGHUP];

/// pressure-io's heartbeat timeout in a launched real-time run, ms: ten missed beats.
pub const HEARTBEAT_TIMEOUT_MS: u64 = 100;

static FD: OnceLock<SignalFd> = OnceLock::new();

/// Blocks the stop signals in the calling thread (call it first in `main`, before any thread
/// is started) and opens the signalfd that [`stop_requested`] reads.
pub fn block() -> anyhow::Result<()> {
    let mut set = SigSet::empty();
    for s in STOP_SIGNALS {
        set.add(s);
    }
    set.thread_block()
        .context("blocking SIGINT, SIGTERM and SIGHUP")?;
    let fd = SignalFd::with_flags(&set, SfdFlags::SFD_NONBLOCK | SfdFlags::SFD_CLOEXEC)
        .context("opening a signalfd for SIGINT, SIGTERM and SIGHUP")?;
    let _ = FD.set(fd);
    Ok(())
}

/// Runs `f` (starting a child) with SIGINT and SIGTERM unblocked in this thread: a child
/// inherits the signal mask of the thread that starts it, and a stage with SIGTERM blocked
/// would never see the launcher's stop. SIGHUP stays blocked (a stage runs in its own process
/// group: no terminal hang-up reaches it). A stop signal arriving meanwhile goes to iceoryx2's
/// handler, whose latch [`stop_requested`] also reads.
pub fn unblocked_for_child<T>(f: impl FnOnce() -> T) -> T {
    let mut set = SigSet::empty();
    set.add(Signal::SIGINT);
    set.add(Signal::SIGTERM);
    let _ = set.thread_unblock();
    let r = f();
    let _ = set.thread_block();
    r
}

/// Reads every pending stop signal (the first one is kept, see
/// [`pipeline::record_stop_signal`]); true once the run must stop.
pub fn stop_requested() -> bool {
    if let Some(fd) = FD.get() {
        while let Ok(Some(info)) = fd.read_signal() {
            if let Ok(sig) = i32::try_from(info.ssi_signo) {
                pipeline::record_stop_signal(sig);
            }
        }
    }
    pipeline::stop_requested()
}

/// The name of a stop signal.
pub fn name(sig: i32) -> String {
    Signal::try_from(sig).map_or_else(|_| format!("signal {sig}"), |s| s.as_str().to_string())
}

/// The launcher's exit code after stop signal `sig`: 128 + its number (130 SIGINT, 143
/// SIGTERM, 129 SIGHUP), as a shell reports a process the signal ended.
pub fn exit_code(sig: i32) -> u8 {
    u8::try_from(128 + sig).unwrap_or(u8::MAX)
}

/// The launcher's heartbeat publisher (real time; nothing in lockstep).
pub struct Heartbeat {
    tx: Option<Sender<HeartbeatService>>,
    seq: u64,
    last: Option<Instant>,
}

impl Heartbeat {
    /// A heartbeat on `bus` if `on` (a real-time run), else one that publishes nothing.
    pub fn open(bus: &Bus, on: bool) -> anyhow::Result<Self> {
        Ok(Self {
            tx: if on {
                Some(bus.open_sender::<HeartbeatService>()?)
            } else {
                None
            },
            seq: 0,
            last: None,
        })
    }

    /// Publishes a heartbeat if one is due (every [`LauncherHeartbeat::PERIOD_MS`]).
    pub fn beat(&mut self) {
        let Some(tx) = &self.tx else {
            return;
        };
        let period = Duration::from_millis(LauncherHeartbeat::PERIOD_MS);
        if self.last.is_some_and(|t| t.elapsed() < period) {
            return;
        }
        self.last = Some(Instant::now());
        let hb = LauncherHeartbeat {
            seq: self.seq,
            t_ns: pipeline::monotonic_ns(),
            launcher_pid: std::process::id(),
            _pad: [0; 4],
        };
        self.seq += 1;
        if let Err(e) = tx.send(hb) {
            eprintln!("softarm-launch: cannot publish the heartbeat: {e}");
        }
    }

    /// Sleeps `d`, beating on time.
    pub fn sleep(&mut self, d: Duration) {
        let end = Instant::now() + d;
        let step = Duration::from_millis(LauncherHeartbeat::PERIOD_MS / 2);
        loop {
            self.beat();
            let now = Instant::now();
            if now >= end {
                return;
            }
            std::thread::sleep(step.min(end - now));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exit_codes_are_128_plus_the_signal() {
        assert_eq!(exit_code(Signal::SIGINT as i32), 130);
        assert_eq!(exit_code(Signal::SIGTERM as i32), 143);
        assert_eq!(exit_code(Signal::SIGHUP as i32), 129);
        assert_eq!(name(Signal::SIGINT as i32), "SIGINT");
    }
}
