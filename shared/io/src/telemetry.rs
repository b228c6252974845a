//! Process-wide logging: `tracing` with `tracing-subscriber`'s `EnvFilter`, to stderr.
//!
//! `RUST_LOG` selects what is printed (default `info`), e.g. `RUST_LOG=softarm=debug` or
//! `RUST_LOG=debug`. Colours only on a terminal ([`colour_stderr`]). iceoryx2's own log is routed into `tracing` (feature `tracing` of the
//! crate, target `iceoryx2_bb_loggers::tracing`); iceoryx2 filters by its own level before
//! that, so [`init`] sets it to the most verbose level the filter lets through. That is how
//! iceoryx2's debug-level reasons (e.g. why a service's types are incompatible) become visible
//! with `RUST_LOG=debug`. Those records carry an `origin` field holding a full `Debug` dump of
//! the iceoryx2 builder (kilobytes each); `RUST_LOG=debug,iceoryx2_bb_loggers=info` keeps them
//! out.
//!
//! With [`TRACE_DIR_ENV`] set (the launcher's `--trace` sets it), [`init`] also installs the
//! span trace ([`spans`]): every per-tick span made with [`crate::tick_span!`] is written to
//! `<dir>/<name>-<pid>.spans.jsonl` on the `CLOCK_MONOTONIC` clock; [`flush`] (called by
//! `pipeline::main_with` at exit) makes sure the file is complete.

pub mod spans;

use std::sync::OnceLock;

use iceoryx2::prelude::LogLevel;
use tracing::level_filters::LevelFilter;
use tracing_subscriber::EnvFilter;
use tracing_subscriber::layer::{Layer as _, SubscriberExt as _};
use tracing_subscriber::util::SubscriberInitExt as _;

#[doc(hidden)]
pub use tracing as __tracing;

/// Filter used when `RUST_LOG` is unset or invalid.
pub const DEFAULT_FILTER: &str = "info";

/// Environment variable naming the directory of the span trace files (unset: no trace).
pub const TRACE_DIR_ENV: &str = "SOFTARM_TRACE_DIR";

/// The span trace of this process, if [`init`] installed one.
static TRACE: OnceLock<spans::TraceHandle> = OnceLock::new();

/// Whether the log on standard error is coloured: only on a terminal, and not with `NO_COLOR`
/// set (to anything but the empty string; <https://no-color.org>). A log piped to a file or
/// captured by the launcher has no escape sequences.
pub fn colour_stderr() -> bool {
    use std::io::IsTerminal as _;
    std::io::stderr().is_terminal() && std::env::var_os("NO_COLOR").is_none_or(|v| v.is_empty())
}

/// Installs the global subscriber for the process `name`; later calls do nothing (safe in
/// tests, where every test may call it). Returns whether this call installed it.
pub fn init(name: &str) -> bool {
    static INSTALLED: OnceLock<bool> = OnceLock::new();
    let mut first = false;
    INSTALLED.get_or_init(|| {
        first = true;
        let filter =
            EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new(DEFAULT_FILTER));
        iceoryx2::prelude::set_log_level(iceoryx_level(filter.max_level_hint()));
        let fmt = tracing_subscriber::fmt::layer()
            .with_writer(std::io::stderr)
            .with_ansi(colour_stderr())
            .with_filter(filter);
        let mut trace_error = None;
        let trace = std::env::var_os(TRACE_DIR_ENV).and_then(|dir| {
            let dir = std::path::PathBuf::from(dir);
            let path = dir.join(format!("{name}-{}.spans.jsonl", std::process::id()));
            match std::fs::create_dir_all(&dir).and_then(|()| spans::span_trace(&path)) {
                Ok((layer, handle)) => {
                    let _ = TRACE.set(handle);
                    Some(layer)
                }
                Err(e) => {
                    trace_error = Some(format!("{}: {e}", path.display()));
                    None
                }
            }
        });
        let installed = tracing_subscriber::registry()
            .with(fmt)
            .with(trace)
            .try_init()
            .is_ok();
        if installed {
            tracing::debug!(process = name, "telemetry initialised");
        }
        if let Some(e) = trace_error {
            tracing::warn!(error = e, "span trace disabled: cannot write its file");
        }
        installed
    });
    first
}

/// Writes out the span trace, if there is one (call before the process exits).
pub fn flush() {
    if let Some(h) = TRACE.get()
        && !h.flush()
    {
        tracing::warn!("the span trace could not be flushed: it may be incomplete");
    }
}

/// The iceoryx2 log level that forwards everything `hint` would print.
fn iceoryx_level(hint: Option<LevelFilter>) -> LogLevel {
    match hint {
        Some(LevelFilter::TRACE) | None => LogLevel::Trace,
        Some(LevelFilter::DEBUG) => LogLevel::Debug,
        Some(LevelFilter::INFO) => LogLevel::Info,
        Some(LevelFilter::WARN) => LogLevel::Warn,
        Some(LevelFilter::ERROR) => LogLevel::Error,
        Some(_) => LogLevel::Fatal,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn init_twice_is_harmless() {
        init("test-a");
        assert!(!init("test-b"), "the second call must not install again");
    }

    #[test]
    fn iceoryx_level_follows_the_filter() {
        assert_eq!(iceoryx_level(Some(LevelFilter::DEBUG)), LogLevel::Debug);
        assert_eq!(iceoryx_level(Some(LevelFilter::WARN)), LogLevel::Warn);
        assert_eq!(iceoryx_level(Some(LevelFilter::OFF)), LogLevel::Fatal);
    }
}
