//! `--trace FILE`: every stage writes its per-tick spans to `<dir>/<name>-<pid>.spans.jsonl`
//! (`softarm::telemetry::spans`, enabled by `SOFTARM_TRACE_DIR`); at exit the launcher merges
//! them into one Chrome/Perfetto JSON trace: one track (process) per stage, timestamps on the
//! shared `CLOCK_MONOTONIC` clock counted from the run's epoch, and a flow arrow per camera
//! frame from the camera's publish through the estimator and the smc to pressure-io's write.
//! Open the file in ui.perfetto.dev (or chrome://tracing).
//!
//! Like run logs, the trace and the span files are readable and writable by their owner only
//! (mode 0600), and the span directory is the owner's only (0700).

use std::collections::BTreeMap;
use std::io::{BufRead, BufReader, BufWriter, Write as _};
use std::path::{Path, PathBuf};

use anyhow::Context;
use serde_json::{Value, json};

/// The directory of the span files of a trace written to `file`.
pub fn span_dir(file: &Path) -> PathBuf {
    let mut name = file.file_name().unwrap_or_default().to_os_string();
    name.push(".spans");
    file.with_file_name(name)
}

/// The mode of the span directory: the owner's only.
pub const SPAN_DIR_MODE: u32 = 0o700;

/// Creates the span directory `dir` afresh (what a previous run left is removed), mode
/// [`SPAN_DIR_MODE`].
pub fn create_span_dir(dir: &Path) -> std::io::Result<()> {
    use std::os::unix::fs::{DirBuilderExt as _, PermissionsExt as _};
    let _ = std::fs::remove_dir_all(dir);
    std::fs::DirBuilder::new()
        .recursive(true)
        .mode(SPAN_DIR_MODE)
        .create(dir)?;
    std::fs::set_permissions(dir, std::fs::Permissions::from_mode(SPAN_DIR_MODE))
}

/// The spans of the critical path that carry a `frame_seq`, in the frame's order of travel.
const FRAME_PATH: [&str; 4] = ["camera.publish", "estimator", "smc", "pressure-io"];

/// Per stage of [`FRAME_PATH`]: (middle of the span in us, pid, tid) of a frame's first span.
type FrameHops = [Option<(f64, u64, u64)>; FRAME_PATH.len()];

/// What [`merge`] wrote.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Merged {
    /// Processes (tracks).
    pub processes: usize,
    /// Spans.
    pub spans: usize,
    /// Frames with a flow arrow.
    pub frames: usize,
}

/// The process name of a span file `<name>-<pid>.spans.jsonl`, and its pid.
fn parse_file_name(path: &Path) -> Option<(String, u64)> {
    let stem = path.file_name()?.to_str()?.strip_suffix(".spans.jsonl")?;
    let (name, pid) = stem.rsplit_once('-')?;
    Some((name.to_string(), pid.parse().ok()?))
}

/// Merges the span files of `dir` into the Chrome trace `out`; `order` sorts the tracks (the
/// pipeline's stages), `epoch_ns` is the run's time 0.
pub fn merge(dir: &Path, out: &Path, epoch_ns: u64, order: &[&str]) -> anyhow::Result<Merged> {
    let files = span_files(dir, order)?;
    let mut events: Vec<Value> = Vec::new();
    let mut frames: BTreeMap<u64, FrameHops> = BTreeMap::new();
    let mut spans = 0;
    for (index, (name, pid, path)) in files.iter().enumerate() {
        events.push(json!({"name": "process_name", "ph": "M", "pid": pid, "args": {"name": name}}));
        events.push(
            json!({"name": "process_sort_index", "ph": "M", "pid": pid, "args": {"sort_index": index}}),
        );
        spans += read_spans(path, *pid, epoch_ns, &mut events, &mut frames)?;
    }
    let flows = push_flows(&frames, &mut events);
    let trace = json!({
        "traceEvents": events,
        "displayTimeUnit": "ns",
        "otherData": {
            "clock": "CLOCK_MONOTONIC, us since the run's epoch",
            "epoch_ns": epoch_ns,
        },
    });
    let mut w = BufWriter::new(
        softarm::record::create_log_file(out)
            .with_context(|| format!("creating {}", out.display()))?,
    );
    serde_json::to_writer(&mut w, &trace)?;
    w.flush()?;
    Ok(Merged {
        processes: files.len(),
        spans,
        frames: flows,
    })
}

/// The span files of `dir` as (stage name, pid, path), sorted by the stage's place in `order`
/// (the others after), then by pid.
fn span_files(dir: &Path, order: &[&str]) -> anyhow::Result<Vec<(String, u64, PathBuf)>> {
    let mut files: Vec<(String, u64, PathBuf)> = std::fs::read_dir(dir)
        .with_context(|| format!("listing {}", dir.display()))?
        .flatten()
        .filter_map(|e| {
            let p = e.path();
            parse_file_name(&p).map(|(n, pid)| (n, pid, p))
        })
        .collect();
    files.sort_by_key(|(n, pid, _)| {
        (
            order.iter().position(|o| o == n).unwrap_or(order.len()),
            *pid,
        )
    });
    Ok(files)
}

/// Appends the spans of the span file `path` (of process `pid`) to `events`, and the first
/// span of each frame on [`FRAME_PATH`] to `frames`; returns how many spans it read.
fn read_spans(
    path: &Path,
    pid: u64,
    epoch_ns: u64,
    events: &mut Vec<Value>,
    frames: &mut BTreeMap<u64, FrameHops>,
) -> anyhow::Result<usize> {
    let us = |ns: u64| (ns as i128 - epoch_ns as i128) as f64 * 1e-3;
    let mut spans = 0;
    let f = std::fs::File::open(path).with_context(|| format!("opening {}", path.display()))?;
    for (n, line) in BufReader::new(f).lines().enumerate() {
        let line = line.with_context(|| format!("reading {}", path.display()))?;
        if line.trim().is_empty() {
            continue;
        }
        // A process killed mid-write leaves a cut last line: skip it, keep the rest.
        let Ok(v) = serde_json::from_str::<Value>(&line) else {
            eprintln!(
                "softarm-launch: trace: {} line {}: not a span record, skipped",
                path.display(),
                n + 1
            );
            continue;
        };
        let (Some(span), Some(ts), Some(dur)) = (
            v["name"].as_str(),
            v["ts_ns"].as_u64(),
            v["dur_ns"].as_u64(),
        ) else {
            continue;
        };
        let tid = v["tid"].as_u64().unwrap_or(1);
        let ts_us = us(ts);
        let dur_us = dur as f64 * 1e-3;
        if let (Some(stage), Some(frame)) = (
            FRAME_PATH.iter().position(|p| *p == span),
            v["args"]["frame_seq"].as_u64(),
        ) && v["args"]["timer"].as_bool() != Some(true)
        {
            let slot = &mut frames.entry(frame).or_default()[stage];
            if slot.is_none() {
                *slot = Some((ts_us + dur_us * 0.5, pid, tid));
            }
        }
        events.push(json!({
            "name": span, "cat": "tick", "ph": "X", "ts": ts_us, "dur": dur_us,
            "pid": pid, "tid": tid, "args": v["args"],
        }));
        spans += 1;
    }
    Ok(spans)
}

/// Appends a flow arrow through the hops of every frame seen at two stages or more; returns
/// how many frames have one.
fn push_flows(frames: &BTreeMap<u64, FrameHops>, events: &mut Vec<Value>) -> usize {
    let mut flows = 0;
    for (frame, hops) in frames {
        let hops: Vec<_> = hops.iter().flatten().collect();
        if hops.len() < 2 {
            continue;
        }
        flows += 1;
        for (i, (ts, pid, tid)) in hops.iter().enumerate() {
            let ph = match i {
                0 => "s",
                i if i + 1 == hops.len() => "f",
                _ => "t",
            };
            events.push(json!({
                "name": "frame", "cat": "frame", "ph": ph, "id": frame, "ts": ts,
                "pid": pid, "tid": tid, "bp": "e",
            }));
        }
    }
    flows
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spans_of_two_processes_merge_into_tracks_with_a_frame_flow() {
        let dir = std::env::temp_dir().join(format!("softarm-trace-merge-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).expect("dir");
        std::fs::write(
            dir.join("estimator-12.spans.jsonl"),
            "{\"name\":\"estimator\",\"ts_ns\":2000,\"dur_ns\":500,\"tid\":1,\"args\":{\"frame_seq\":7}}\n",
        )
        .expect("write");
        std::fs::write(
            dir.join("camera-sim-11.spans.jsonl"),
            "{\"name\":\"camera.publish\",\"ts_ns\":1000,\"dur_ns\":100,\"tid\":1,\"args\":{\"frame_seq\":7}}\n{\"name\":\"cut",
        )
        .expect("write");
        let out = dir.join("trace.json");
        let m = merge(&dir, &out, 1000, &["camera-sim", "estimator"]).expect("merge");
        assert_eq!(
            m,
            Merged {
                processes: 2,
                spans: 2,
                frames: 1
            }
        );
        let v: Value = serde_json::from_slice(&std::fs::read(&out).expect("read")).expect("json");
        let ev = v["traceEvents"].as_array().expect("events");
        let names: Vec<_> = ev
            .iter()
            .filter(|e| e["name"] == "process_name")
            .map(|e| (e["pid"].as_u64(), e["args"]["name"].as_str()))
            .collect();
        assert_eq!(
            names,
            [
                (Some(11), Some("camera-sim")),
                (Some(12), Some("estimator"))
            ]
        );
        let x: Vec<_> = ev.iter().filter(|e| e["ph"] == "X").collect();
        assert_eq!(x[0]["ts"].as_f64(), Some(0.0));
        assert_eq!(x[1]["ts"].as_f64(), Some(1.0));
        assert_eq!(x[1]["dur"].as_f64(), Some(0.5));
        let flow: Vec<_> = ev.iter().filter(|e| e["cat"] == "frame").collect();
        assert_eq!(flow.len(), 2);
        assert_eq!(
            (flow[0]["ph"].as_str(), flow[1]["ph"].as_str()),
            (Some("s"), Some("f"))
        );
        let _ = std::fs::remove_dir_all(dir);
    }

    /// The trace and the span directory are the owner's only, also where a file or directory
    /// of that name existed with a looser mode.
    #[test]
    fn trace_and_span_dir_are_created_owner_only() {
        use std::os::unix::fs::PermissionsExt as _;
        let dir = std::env::temp_dir().join(format!("softarm-trace-mode-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).expect("dir");
        let spans = dir.join("t.json.spans");
        std::fs::create_dir_all(&spans).expect("old span dir");
        std::fs::set_permissions(&spans, std::fs::Permissions::from_mode(0o755)).expect("chmod");
        create_span_dir(&spans).expect("span dir");
        let mode = |p: &Path| std::fs::metadata(p).expect("meta").permissions().mode() & 0o777;
        assert_eq!(mode(&spans), 0o700);
        let out = dir.join("t.json");
        std::fs::write(&out, "old").expect("old trace");
        std::fs::set_permissions(&out, std::fs::Permissions::from_mode(0o644)).expect("chmod");
        merge(&spans, &out, 0, &[]).expect("merge");
        assert_eq!(mode(&out), 0o600);
        let _ = std::fs::remove_dir_all(dir);
    }
}
