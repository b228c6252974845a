//! Latency as a user sees it: pressure-io's summary on `softarm/latency` (what a monitor
//! subscribes to), the launcher's `--trace` file (what a user opens in ui.perfetto.dev) and its
//! latency table, and `softarm bench --quick --json` (every field the issue names).

use std::time::{Duration, Instant};

use softarm::msg::{LatencyStage, LatencySummary};
use softarm::services::{Bus, LatencyService};

use crate::harness::{
    Run, STAGES, assert_contains_all, bin_dir, lockstep_args, softarm_ok, strip_ansi,
};
use crate::launcher::{
    LAUNCH, assert_handed_to_every_stage, launch_to_end, launcher_args, launcher_output,
    spawn_launch_script, spawn_launcher,
};

/// A lockstep run publishes summaries every 2 simulated seconds and a final one: they decode,
/// count every command of the run, and show the camera's transport delay end to end (the
/// stamps are tick times, so the figures are exact and the same on every machine).
#[test]
fn latency_summary_is_published_and_decodes() {
    let mut run = Run::new("lat");
    let bus = Bus::new("latency-test", &run.cfg).expect("node");
    let rx = bus.open_receiver::<LatencyService>().expect("subscriber");
    let log = run.dir.join("run.log");
    let mut args = lockstep_args(&run, "reach");
    args.extend(["--duration".to_string(), "1".to_string()]);
    run.start_stages(&STAGES, &args, &log);
    // Receive while the run goes on: a subscriber maps a publisher's samples when it first
    // receives from it, so a monitor that only looks after pressure-io exited sees nothing.
    let mut got: Vec<LatencySummary> = Vec::new();
    let deadline = Instant::now() + Duration::from_secs(300);
    while got.last().is_none_or(|s| s.count < 4001) && Instant::now() < deadline {
        while let Some(s) = rx.try_receive().expect("receive") {
            got.push(s);
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    run.wait_all_ok(Duration::from_secs(300));
    while let Some(s) = rx.try_receive().expect("receive") {
        got.push(s);
    }
    // 4 s at 1 kHz: ticks 0..=4000; summaries after ticks 1999 and 3999, and the final one.
    assert_eq!(got.len(), 3, "{got:?}");
    assert_eq!(
        got.iter().map(|s| s.seq).collect::<Vec<_>>(),
        [0, 1, 2],
        "one publisher, numbered from 0"
    );
    let last = got[2];
    assert_eq!(got[0].count, 2000);
    assert_eq!(last.count, 4001, "every command of the run");
    let e2e = last.stage(LatencyStage::EndToEnd);
    // The camera's 8 ms transport delay, on the 1 ms ticks.
    assert!(
        (8_000_000..=10_000_000).contains(&e2e.p50_ns),
        "capture -> written p50 {e2e:?}"
    );
    assert!(
        e2e.p50_ns <= e2e.p99_ns && e2e.p99_ns <= e2e.max_ns,
        "{e2e:?}"
    );
    // Within a tick every hop is instantaneous in simulated time.
    assert_eq!(last.stage(LatencyStage::CriticalPath).max_ns, 0);
    assert_eq!(last.lost_frames, 0);
    drop(rx);
    drop(bus);
}

/// `softarm-launch --trace FILE` writes one Chrome/Perfetto JSON trace: a track (process) per
/// stage, named, with per-tick spans ("X" events with a start and a duration in us) of every
/// stage of the loop; and the launcher prints pressure-io's latency table.
#[test]
fn launch_trace_has_a_track_per_process_and_spans_for_ticks() {
    let mut run = Run::new("trc");
    let trace = run.dir.join("run.trace.json");
    let log = run.dir.join("run.log");
    let trace_arg = trace.display().to_string();
    let args = launcher_args(
        &run,
        &log,
        &[
            "--profile",
            "sim",
            "--scenario",
            "reach",
            "--duration",
            "0.5",
            "--lockstep",
            "--trace",
            &trace_arg,
        ],
    );
    spawn_launch_script(&mut run, &args);
    let out = launcher_output(&mut run, Duration::from_secs(240));
    assert_contains_all(
        &out,
        &[
            "latency of the critical path",
            "| camera publish -> written (critical path) |",
            "| smc compute |",
            "missed deadlines:",
            "trace: ",
        ],
    );
    let v: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&trace).expect("the trace file")).expect("JSON");
    let events = v["traceEvents"].as_array().expect("traceEvents");
    let mut tracks: Vec<(u64, String)> = events
        .iter()
        .filter(|e| e["ph"] == "M" && e["name"] == "process_name")
        .map(|e| {
            (
                e["pid"].as_u64().expect("pid"),
                e["args"]["name"].as_str().expect("name").to_string(),
            )
        })
        .collect();
    tracks.sort_by(|a, b| a.1.cmp(&b.1));
    let mut names: Vec<&str> = tracks.iter().map(|(_, n)| n.as_str()).collect();
    names.dedup();
    assert_eq!(
        names,
        [
            "camera-sim",
            "estimator",
            "feedforward",
            "pressure-io",
            "recorder",
            "rig-sim",
            "smc"
        ],
        "one track per process"
    );
    for (stage, span) in [
        ("camera-sim", "camera"),
        ("estimator", "estimator"),
        ("smc", "smc"),
        ("pressure-io", "pressure-io"),
        ("rig-sim", "rig-sim"),
    ] {
        let pid = tracks.iter().find(|(_, n)| n == stage).map(|(p, _)| *p);
        let spans: Vec<_> = events
            .iter()
            .filter(|e| e["ph"] == "X" && e["name"] == span && e["pid"].as_u64() == pid)
            .collect();
        // 3.5 s of 1 ms ticks: one span per tick (the camera's and the estimator's per
        // marker sample, also one per tick in lockstep).
        assert!(
            spans.len() >= 3500,
            "{stage}: {} `{span}` spans",
            spans.len()
        );
        for e in &spans[..10] {
            assert!(
                e["ts"].as_f64().is_some() && e["dur"].as_f64().is_some_and(|d| d >= 0.0),
                "{e}"
            );
        }
    }
    assert!(
        !run.dir.join("run.trace.json.spans").exists(),
        "the span files are removed after the merge"
    );
}

/// `softarm bench --quick --json F` writes every field the issue names (a quick run: the
/// figures are not checked, only that they are there and are numbers).
#[test]
fn bench_quick_json_has_every_field() {
    let dir = std::env::temp_dir().join(format!("softarm-bench-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("dir");
    let json = dir.join("bench.json");
    let json_arg = json.display().to_string();
    let out = softarm_ok(["bench", "--quick", "--json", &json_arg]);
    let v: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&json).expect("bench.json")).expect("JSON");
    assert!(v["machine"].as_str().is_some_and(|m| !m.is_empty()), "{v}");
    for key in [
        "critical_path_us",
        "critical_path_window_us",
        "bare_iceoryx2_us",
        "bare_semaphore_us",
        "bare_semaphore_window_us",
        "uds_us",
    ] {
        for p in ["p50", "p99", "p999", "max"] {
            assert!(
                v[key][p].as_f64().is_some_and(|x| x > 0.0),
                "{key}.{p}: {v}"
            );
        }
    }
    for key in [
        "ratio_p50_vs_bare",
        "lockstep_realtime_factor",
        "tracing.span_off_ns",
        "tracing.span_on_ns",
        "compute_us.estimator_tick",
        "compute_us.smc_tick",
        "compute_us.ff_warm",
        "compute_us.ff_contact",
        "compute_us.plant_step",
    ] {
        let x = key.split('.').fold(&v, |v, k| &v[k]);
        assert!(x.as_f64().is_some_and(|x| x > 0.0), "{key}: {v}");
    }
    let scaling = v["scaling"].as_array().expect("scaling");
    assert_eq!(
        scaling
            .iter()
            .map(|s| s["segments"].as_u64())
            .collect::<Vec<_>>(),
        [Some(2), Some(4), Some(8), Some(16)]
    );
    for s in scaling {
        for key in ["smc_tick_us", "ff_warm_us"] {
            assert!(s[key].as_f64().is_some(), "{key}: {s}");
        }
        // A plant that diverges at a segment count is reported as null, not hidden.
        assert!(
            s["plant_step_us"].is_null() || s["plant_step_us"].as_f64().is_some(),
            "{s}"
        );
    }
    let table = String::from_utf8_lossy(&out.stdout);
    assert_contains_all(
        &table,
        &[
            "| pipeline critical path (real time, sim backends, default events) |",
            "| bare iceoryx2 chain",
            "| pipeline --events | --wait | --cpus |",
            "| Unix domain socket chain",
            "ratio p50 pipeline / bare iceoryx2",
        ],
    );
    let _ = std::fs::remove_dir_all(dir);
}

/// `--wait block|window` and `--wait-window-us` of the launcher: its `--help` and every
/// critical stage's say what they do, the flags are handed to every stage (absent at their
/// defaults), and a bad value or a window of more than half the frame period is refused before
/// anything starts.
#[test]
fn launcher_wait_window_is_handed_on_and_validated() {
    let launcher = |args: &[&str]| {
        std::process::Command::new(bin_dir().join("softarm-launch"))
            .arg("--bin-dir")
            .arg(bin_dir())
            .args(args)
            .output()
            .expect("running softarm-launch")
    };
    let help = String::from_utf8_lossy(&launcher(&["--help"]).stdout).to_string();
    assert_contains_all(
        &help,
        &[
            "--wait <block|window>",
            "--wait-window-us <BEFORE:AFTER>",
            "[default: block]",
            "[default: 200:200]",
            "polls the listener, yielding the CPU between polls",
        ],
    );
    for stage in ["estimator", "smc", "pressure-io"] {
        let out = std::process::Command::new(bin_dir().join(stage))
            .arg("--help")
            .output()
            .expect("running the stage");
        let help = String::from_utf8_lossy(&out.stdout);
        assert!(
            help.contains("--wait <block|window>") && help.contains("--wait-window-us"),
            "{stage}:\n{help}"
        );
    }
    let mut run = Run::new("wwin");
    let log = run.dir.join("never.log");
    let a = launcher_args(
        &run,
        &log,
        &[
            "--wait",
            "window",
            "--wait-window-us",
            "150:80",
            "--dry-run",
        ],
    );
    let out = launch_to_end(&mut run, &a);
    assert_handed_to_every_stage(&out, "--wait window --wait-window-us 150:80");
    let default = launcher(&["--dry-run"]);
    assert!(default.status.success());
    assert!(
        !String::from_utf8_lossy(&default.stdout).contains("--wait"),
        "the default is handed on as no flag"
    );
    for (bad, why) in [
        (&["--wait", "spin"][..], "invalid value 'spin'"),
        (&["--wait-window-us", "6000"], "more than the 5000 us"),
        (&["--wait-window-us", "1:x"], "not a whole number"),
        (
            &["--wait", "window", "--wait-window-us", "3000:2000"],
            "at most half the camera's frame period",
        ),
    ] {
        let mut a = bad.to_vec();
        a.push("--dry-run");
        let out = launcher(&a);
        assert!(!out.status.success(), "{bad:?} was accepted");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            err.contains(why) && !err.contains("panicked"),
            "{bad:?}: {err}"
        );
    }
}

/// A real-time launcher run with `--wait window` completes, prints the latency table, and each
/// critical stage reports its window's polls at exit, with samples taken in them.
#[test]
fn a_realtime_run_with_the_wait_window_completes() {
    let mut run = Run::new("wrun");
    let log = run.dir.join("run.log");
    let args = launcher_args(
        &run,
        &log,
        &["--scenario", "reach", "--duration", "1", "--wait", "window"],
    );
    spawn_launcher(&mut run, &args);
    let out = launcher_output(&mut run, std::time::Duration::from_secs(240));
    assert_contains_all(
        &out,
        &[
            "latency of the critical path",
            "| camera publish -> written (critical path) |",
            "| reach | camera | default |",
        ],
    );
    let err = strip_ansi(&run.stderr(LAUNCH));
    for service in ["softarm/marker", "softarm/state", "softarm/command"] {
        let line = err
            .lines()
            .find(|l| l.contains("wait window") && l.contains(service))
            .unwrap_or_else(|| panic!("no wait window line of {service}:\n{err}"));
        let caught: u64 = line
            .split("caught=")
            .nth(1)
            .and_then(|v| v.split_whitespace().next()?.parse().ok())
            .unwrap_or_else(|| panic!("{line}"));
        assert!(caught > 0, "{line}");
    }
    assert_eq!(run.leftovers(), Vec::<std::path::PathBuf>::new());
}
