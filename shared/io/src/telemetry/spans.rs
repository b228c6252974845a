//! The span trace: a `tracing` layer that writes every closed span of the target
//! [`TICK_TARGET`] (one per tick per stage, made with [`crate::tick_span!`]) as one JSON line
//! with its `CLOCK_MONOTONIC` start and duration, so that the launcher can merge the files of
//! all processes into one Chrome/Perfetto trace on the shared clock (`softarm-launch --trace`).
//!
//! The hot path only takes two clock readings and sends a small record over a channel; a writer
//! thread wakes every 50 ms to format, write and flush the lines, so a span costs well under a
//! microsecond with the trace on and a few nanoseconds with it off (the callsite is disabled:
//! `softarm bench` measures both).
//!
//! Line format (one object per span):
//! `{"name":"smc","ts_ns":<start>,"dur_ns":<duration>,"tid":<thread>,"args":{<fields>}}`.

use std::cell::Cell;
use std::fmt::Write as _;
use std::io::{BufWriter, Write as _};
use std::path::Path;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc;
use std::time::Duration;

use tracing::field::{Field, Visit};
use tracing::span::{Attributes, Id, Record};
use tracing::{Level, Subscriber};
use tracing_subscriber::filter::{Filtered, Targets};
use tracing_subscriber::layer::{Context, Layer, SubscriberExt as _};
use tracing_subscriber::registry::LookupSpan;

/// How often the writer thread writes out the spans closed since its last turn.
const WRITE_PERIOD: Duration = Duration::from_millis(50);

/// The `tracing` target of the per-tick spans written to the trace.
pub const TICK_TARGET: &str = "softarm::tick";

/// A closed span, sent to the writer thread.
struct SpanRecord {
    name: &'static str,
    start_ns: u64,
    dur_ns: u64,
    tid: u64,
    args: String,
}

enum Msg {
    Span(SpanRecord),
    Sync(mpsc::SyncSender<()>),
}

/// Start time and recorded fields of an open span (kept in the span's extensions).
struct Open {
    start_ns: u64,
    args: String,
}

/// Appends the fields of a span as JSON members (`"k":v`, comma-separated).
struct JsonArgs<'a>(&'a mut String);

impl JsonArgs<'_> {
    fn key(&mut self, field: &Field) {
        if !self.0.is_empty() {
            self.0.push(',');
        }
        let _ = write!(self.0, "\"{}\":", field.name());
    }
}

impl Visit for JsonArgs<'_> {
    fn record_u64(&mut self, field: &Field, value: u64) {
        self.key(field);
        let _ = write!(self.0, "{value}");
    }
    fn record_i64(&mut self, field: &Field, value: i64) {
        self.key(field);
        let _ = write!(self.0, "{value}");
    }
    fn record_bool(&mut self, field: &Field, value: bool) {
        self.key(field);
        let _ = write!(self.0, "{value}");
    }
    fn record_f64(&mut self, field: &Field, value: f64) {
        self.key(field);
        if value.is_finite() {
            let _ = write!(self.0, "{value}");
        } else {
            self.0.push_str("null");
        }
    }
    fn record_str(&mut self, field: &Field, value: &str) {
        self.key(field);
        push_json_string(self.0, value);
    }
    fn record_debug(&mut self, field: &Field, value: &dyn std::fmt::Debug) {
        self.key(field);
        push_json_string(self.0, &format!("{value:?}"));
    }
}

/// Appends `s` as a JSON string literal.
fn push_json_string(out: &mut String, s: &str) {
    out.push('"');
    for c in s.chars() {
        match c {
            '"' => out.push_str("\\\""),
            '\\' => out.push_str("\\\\"),
            c if (c as u32) < 0x20 => {
                let _ = write!(out, "\\u{:04x}", c as u32);
            }
            c => out.push(c),
        }
    }
    out.push('"');
}

/// A small per-thread number for the `tid` of the trace (1 for the first thread that traces).
fn thread_number() -> u64 {
    static NEXT: AtomicU64 = AtomicU64::new(1);
    thread_local!(static TID: Cell<u64> = const { Cell::new(0) });
    TID.with(|t| {
        if t.get() == 0 {
            t.set(NEXT.fetch_add(1, Ordering::Relaxed));
        }
        t.get()
    })
}

/// The layer writing the span trace; build it with [`span_trace`].
pub struct SpanTrace {
    tx: mpsc::Sender<Msg>,
}

/// Flushes the span trace's file (see [`TraceHandle::flush`]).
#[derive(Clone)]
pub struct TraceHandle {
    tx: mpsc::Sender<Msg>,
}

impl TraceHandle {
    /// Waits (up to 2 s) until every span closed before this call is written and flushed.
    /// Returns false if the writer did not confirm (it failed, or is gone).
    pub fn flush(&self) -> bool {
        let (ack_tx, ack_rx) = mpsc::sync_channel(1);
        self.tx.send(Msg::Sync(ack_tx)).is_ok()
            && ack_rx.recv_timeout(Duration::from_secs(2)).is_ok()
    }
}

impl<S> Layer<S> for SpanTrace
where
    S: Subscriber + for<'a> LookupSpan<'a>,
{
    fn on_new_span(&self, attrs: &Attributes<'_>, id: &Id, ctx: Context<'_, S>) {
        let mut args = String::new();
        attrs.record(&mut JsonArgs(&mut args));
        if let Some(span) = ctx.span(id) {
            span.extensions_mut().insert(Open { start_ns: 0, args });
        }
    }

    fn on_record(&self, id: &Id, values: &Record<'_>, ctx: Context<'_, S>) {
        if let Some(span) = ctx.span(id)
            && let Some(open) = span.extensions_mut().get_mut::<Open>()
        {
            values.record(&mut JsonArgs(&mut open.args));
        }
    }

    fn on_enter(&self, id: &Id, ctx: Context<'_, S>) {
        if let Some(span) = ctx.span(id)
            && let Some(open) = span.extensions_mut().get_mut::<Open>()
            && open.start_ns == 0
        {
            open.start_ns = crate::clock::monotonic_ns();
        }
    }

    fn on_close(&self, id: Id, ctx: Context<'_, S>) {
        let end_ns = crate::clock::monotonic_ns();
        let Some(span) = ctx.span(&id) else { return };
        let Some(open) = span.extensions_mut().remove::<Open>() else {
            return;
        };
        // A span never entered has no duration to show.
        if open.start_ns == 0 {
            return;
        }
        // A closed writer (disk full, ...) only loses the trace, never the process.
        let _ = self.tx.send(Msg::Span(SpanRecord {
            name: span.name(),
            start_ns: open.start_ns,
            dur_ns: end_ns.saturating_sub(open.start_ns),
            tid: thread_number(),
            args: open.args,
        }));
    }
}

fn write_line(out: &mut impl std::io::Write, r: &SpanRecord) -> std::io::Result<()> {
    let mut name = String::new();
    push_json_string(&mut name, r.name);
    writeln!(
        out,
        "{{\"name\":{name},\"ts_ns\":{},\"dur_ns\":{},\"tid\":{},\"args\":{{{}}}}}",
        r.start_ns, r.dur_ns, r.tid, r.args
    )
}

/// The layer writing the spans of [`TICK_TARGET`] to `path` (created or truncated, mode 0600), filtered
/// to that target, with the handle that flushes it. The writer is a thread of its own.
pub fn span_trace<S>(path: &Path) -> std::io::Result<(Filtered<SpanTrace, Targets, S>, TraceHandle)>
where
    S: Subscriber + for<'a> LookupSpan<'a>,
{
    // Owner-only, like the run logs (`crate::record::LOG_MODE`).
    let mut out = BufWriter::new(crate::record::create_log_file(path)?);
    let (tx, rx) = mpsc::channel::<Msg>();
    std::thread::Builder::new()
        .name("span-trace".into())
        .spawn(move || {
            // Wakes every WRITE_PERIOD, not per span: a wake-up per span would compete with
            // the pipeline's own on a 2-core machine.
            let mut failed = false;
            loop {
                std::thread::sleep(WRITE_PERIOD);
                let mut acks = Vec::new();
                let closed = loop {
                    match rx.try_recv() {
                        Ok(Msg::Span(r)) => failed |= write_line(&mut out, &r).is_err(),
                        Ok(Msg::Sync(ack)) => acks.push(ack),
                        Err(mpsc::TryRecvError::Empty) => break false,
                        Err(mpsc::TryRecvError::Disconnected) => break true,
                    }
                };
                failed |= out.flush().is_err();
                if !failed {
                    for ack in acks {
                        let _ = ack.send(());
                    }
                }
                if closed {
                    return;
                }
            }
        })?;
    let filter = Targets::new().with_target(TICK_TARGET, Level::TRACE);
    Ok((
        SpanTrace { tx: tx.clone() }.with_filter(filter),
        TraceHandle { tx },
    ))
}

/// A subscriber that only writes the span trace to `path` (for `softarm bench` and tests,
/// with `tracing::subscriber::with_default`).
pub fn span_trace_only(
    path: &Path,
) -> std::io::Result<(impl Subscriber + Send + Sync, TraceHandle)> {
    let (layer, handle) = span_trace(path)?;
    Ok((tracing_subscriber::registry().with(layer), handle))
}

/// A span of [`TICK_TARGET`] (level TRACE): `tick_span!("smc", frame_seq = c.frame_seq)`.
/// Enter it for the tick's work (`let _span = tick_span!(...).entered();`). Costs a few
/// nanoseconds when no span trace is installed.
#[macro_export]
macro_rules! tick_span {
    ($name:literal $(, $($fields:tt)*)?) => {
        $crate::telemetry::__tracing::trace_span!(
            target: "softarm::tick", $name $(, $($fields)*)?
        )
    };
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spans_of_the_tick_target_are_written_with_their_fields() {
        let dir = std::env::temp_dir().join(format!("softarm-spans-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("dir");
        let path = dir.join("t.jsonl");
        let (sub, handle) = span_trace_only(&path).expect("trace");
        tracing::subscriber::with_default(sub, || {
            for k in 0..3u64 {
                let _s = crate::tick_span!("smc", frame_seq = k, timer = k == 1, note = "a\"b")
                    .entered();
                std::hint::black_box(k);
            }
            // Another target is not written.
            let _other = tracing::trace_span!("other").entered();
        });
        assert!(handle.flush(), "the writer confirms the flush");
        let text = std::fs::read_to_string(&path).expect("read");
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.len(), 3, "{text}");
        assert!(
            lines[1].starts_with("{\"name\":\"smc\",\"ts_ns\":"),
            "{}",
            lines[1]
        );
        assert!(
            lines[1].ends_with("\"args\":{\"frame_seq\":1,\"timer\":true,\"note\":\"a\\\"b\"}}"),
            "{}",
            lines[1]
        );
        let _ = std::fs::remove_dir_all(dir);
    }
}
