//! One run's iceoryx2 configuration: the file prefix that isolates it from every other run on
//! the machine, and how the critical path's events are delivered ([`Events`]).

use std::sync::atomic::{AtomicU32, Ordering};
use std::time::{SystemTime, UNIX_EPOCH};

use iceoryx2::config::Config;
use iceoryx2::prelude::{FileName, SemanticString as _};

use super::{BusError, Result};

/// How the events of the critical path's services ([`ServiceSpec::CRITICAL_PATH`](super::ServiceSpec::CRITICAL_PATH):
/// `softarm/marker`, `softarm/state`, `softarm/command`) are delivered in a run: every end of
/// those event services must use the same mechanism, so the run's [`RunConfig`] carries it and
/// every [`Bus`](super::Bus) opens their notifiers and listeners with it. Every other service's events are
/// always sockets ([`Ipc`](super::Ipc)): their stages (recorder, feedforward, rig-sim) wait on WaitSets
/// with timers and other file descriptors, and the Python client opens `ipc::Service` only.
///
/// The critical path's stages wait the same way with either mechanism: one blocking wait on
/// their one listener, their deadlines notified to it by a [`crate::pipeline::alarm::Alarm`]
/// (a semaphore has no file descriptor, so a WaitSet cannot wait on it).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum Events {
    /// Semaphore events ([`Sem`](super::Sem)): a notification posts a process-shared semaphore, the
    /// listener sleeps in `sem_wait` (a futex). The faster (`softarm bench`), the default.
    #[default]
    Semaphore,
    /// `ipc::Service`'s events: a datagram on a Unix socket.
    Socket,
}

impl Events {
    /// The name used on the command line (`--events`) and in reports.
    pub const fn name(self) -> &'static str {
        match self {
            Events::Semaphore => "semaphore",
            Events::Socket => "socket",
        }
    }
}

/// Environment variable through which a launcher hands the run's prefix to its processes.
pub const PREFIX_ENV: &str = "SOFTARM_IOX2_PREFIX";
/// Prefix used when none is given: isolates softarm from other iceoryx2 users on the machine.
pub const DEFAULT_PREFIX: &str = "softarm_";

/// The iceoryx2 configuration of one run: above all its file prefix, which isolates the run's
/// services from every other run on the machine.
#[derive(Debug, Clone)]
pub struct RunConfig {
    iceoryx: Config,
    prefix: String,
    events: Events,
}

impl RunConfig {
    /// A configuration with the prefix `prefix` (ASCII letters, digits, `_`, `-`; 1 to 64 bytes)
    /// and iceoryx2's defaults otherwise.
    pub fn with_prefix(prefix: &str) -> Result<Self> {
        let invalid = |reason| BusError::InvalidPrefix {
            prefix: prefix.to_string(),
            reason,
        };
        if prefix.is_empty() || prefix.len() > 64 {
            return Err(invalid("length must be 1 to 64 bytes"));
        }
        if !prefix
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-')
        {
            return Err(invalid(
                "contains a character other than a-z, A-Z, 0-9, `_`, `-`",
            ));
        }
        let name = FileName::new(prefix.as_bytes())
            .map_err(|_| invalid("iceoryx2 refuses it as a file name"))?;
        let mut iceoryx = Config::default();
        iceoryx.global.prefix = name;
        Ok(Self {
            iceoryx,
            prefix: prefix.to_string(),
            events: Events::default(),
        })
    }

    /// A prefix no other run uses: `tag` (letters and digits, at most 8 kept), the process id,
    /// a per-process counter and the wall-clock time, e.g. `rt_3f2a_0_k9x2ab_`.
    pub fn unique(tag: &str) -> Self {
        static COUNTER: AtomicU32 = AtomicU32::new(0);
        let mut tag: String = tag
            .chars()
            .filter(char::is_ascii_alphanumeric)
            .take(8)
            .collect::<String>()
            .to_ascii_lowercase();
        if tag.is_empty() {
            tag.push_str("sa");
        }
        let n = COUNTER.fetch_add(1, Ordering::Relaxed);
        let micros = SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .map_or(0, |d| d.as_micros());
        // Six base-36 digits of the microsecond clock: wraps every 2.2e9 us (36 min).
        let time = base36((micros % 36u128.pow(6)) as u64);
        let prefix = format!("{tag}_{:x}_{n:x}_{time}_", std::process::id());
        match Self::with_prefix(&prefix) {
            Ok(cfg) => cfg,
            // Built from [a-z0-9_] only and at most 8 + 1 + 8 + 1 + 8 + 1 + 6 + 1 bytes.
            Err(e) => unreachable!("generated prefix is invalid: {e}"),
        }
    }

    /// The prefix named by the environment variable [`PREFIX_ENV`], or [`DEFAULT_PREFIX`].
    pub fn from_env() -> Result<Self> {
        match std::env::var(PREFIX_ENV) {
            Ok(p) => Self::with_prefix(&p),
            Err(_) => Self::with_prefix(DEFAULT_PREFIX),
        }
    }

    /// The run's prefix.
    pub fn prefix(&self) -> &str {
        &self.prefix
    }

    /// This configuration with the critical path's events on `events` (default
    /// [`Events::Semaphore`]).
    pub fn with_events(mut self, events: Events) -> Self {
        self.events = events;
        self
    }

    /// How the critical path's events are delivered in this run.
    pub fn events(&self) -> Events {
        self.events
    }

    /// The iceoryx2 configuration (`global.prefix` is the run's prefix).
    pub fn iceoryx(&self) -> &Config {
        &self.iceoryx
    }
}

fn base36(mut v: u64) -> String {
    const DIGITS: &[u8; 36] = b"0123456789abcdefghijklmnopqrstuvwxyz";
    let mut out = Vec::new();
    loop {
        out.push(DIGITS[(v % 36) as usize]);
        v /= 36;
        if v == 0 {
            break;
        }
    }
    out.reverse();
    String::from_utf8_lossy(&out).into_owned()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::services::files_of_prefix;

    #[test]
    fn unique_prefixes_differ_and_are_valid() {
        let a = RunConfig::unique("Test-1!");
        let b = RunConfig::unique("Test-1!");
        assert_ne!(a.prefix(), b.prefix());
        assert!(a.prefix().starts_with("test1_"), "{}", a.prefix());
        assert!(a.prefix().len() <= 40, "{}", a.prefix());
        assert_eq!(a.iceoryx().global.prefix.to_string(), a.prefix());
        assert!(RunConfig::unique("").prefix().starts_with("sa_"));
    }

    #[test]
    fn invalid_prefixes_are_refused() {
        for bad in ["", "a/b", "x y", &"p".repeat(65)] {
            let e = RunConfig::with_prefix(bad).expect_err(bad);
            assert!(e.to_string().contains("invalid iceoryx2 prefix"), "{e}");
        }
        assert!(files_of_prefix("").expect("empty prefix").is_empty());
    }
}
