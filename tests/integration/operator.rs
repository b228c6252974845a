//! The operator's tools against a running pipeline (issue 16): `softarm list`, `echo`, `hz`
//! and `top --once` on a lockstep launcher run, checked against the launcher's printed pids,
//! the lockstep clock (one command per 1 ms tick) and the recorder's log; `softarm export
//! --mcap` of that log read back with the Python `mcap` package; and the clear errors of bad
//! input (unknown service, no pipeline on the prefix).
//!
//! The run is long (120 s of simulated time) and stopped with SIGTERM once the tools are done,
//! so that no tool can miss it however slow the machine is.

use std::collections::HashMap;
use std::path::PathBuf;
use std::process::Command;
use std::time::{Duration, Instant};

use softarm::msg::PressureCommand;
use softarm::record::{Record, read_log};

use crate::harness::{Run, assert_contains_all, softarm, softarm_ok};
use crate::launcher::{LAUNCH, launcher_args, spawn_launcher};

/// Whether the test needing the Python `mcap` package must be skipped: false if python3
/// imports it; else true outside CI (the reason printed), and a failure with `CI` set.
fn skip_without_python_mcap() -> bool {
    let missing = match Command::new("python3").args(["-c", "import mcap"]).output() {
        Ok(o) if o.status.success() => return false,
        Ok(o) => String::from_utf8_lossy(&o.stderr).trim().to_string(),
        Err(e) => format!("python3 not runnable: {e}"),
    };
    assert!(
        std::env::var_os("CI").is_none_or(|v| v.is_empty()),
        "CI is set, so this test must not skip, but python3 cannot import mcap ({missing}); \
         install it (`python3 -m pip install mcap`)"
    );
    println!("skipped: python3 cannot import mcap ({missing}); with CI set this fails");
    true
}

/// The stage pids the launcher printed (`softarm-launch: started NAME (pid N)`).
fn started_pids(lines: &[String]) -> HashMap<String, u32> {
    lines
        .iter()
        .filter_map(|l| {
            let rest = l.strip_prefix("softarm-launch: started ")?;
            let (name, pid) = rest.split_once(" (pid ")?;
            Some((name.to_string(), pid.trim_end_matches(')').parse().ok()?))
        })
        .collect()
}

fn text(out: &std::process::Output) -> String {
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// One `softarm hz` line: samples, span (s) and lost.
fn hz_line(line: &str) -> (u64, f64, f64, u64) {
    let num = |after: &str, upto: &str| -> String {
        let start = line.find(after).map(|i| i + after.len()).expect(after);
        let rest = &line[start..];
        rest[..rest.find(upto).expect(upto)].to_string()
    };
    let rate: f64 = num("rate ", " Hz").parse().expect("rate");
    let samples: u64 = num("Hz (", " samples").parse().expect("samples");
    let span: f64 = num("samples over ", " s of stamps").parse().expect("span");
    let lost: u64 = num("lost ", ", wall").parse().expect("lost");
    (samples, span, rate, lost)
}

/// Whether tmux runs here: with `CI` set it must (`.ci/run` installs it), else the tmux part
/// is skipped, saying so.
fn tmux_available() -> bool {
    if Command::new("tmux")
        .arg("-V")
        .output()
        .is_ok_and(|o| o.status.success())
    {
        return true;
    }
    assert!(
        std::env::var_os("CI").is_none_or(|v| v.is_empty()),
        "CI is set, so the tmux test must not skip, but tmux is not runnable (apt-get install tmux)"
    );
    println!("skipped the tmux part: tmux is not installed; with CI set this fails");
    false
}

/// `softarm top` in a detached tmux session of 110 x 45: the pane shows the frame, and `q`
/// ends it.
fn live_view_in_tmux(prefix: &str) {
    let session = format!("softarm-top-{prefix}");
    let bin = crate::harness::bin_dir().join("softarm");
    let cmd = format!("{} top --prefix {prefix} --interval 0.2", bin.display());
    let ok = Command::new("tmux")
        .args([
            "new-session",
            "-d",
            "-s",
            &session,
            "-x",
            "110",
            "-y",
            "45",
            &cmd,
        ])
        .status()
        .expect("tmux");
    assert!(ok.success(), "tmux new-session failed");
    let capture = || {
        Command::new("tmux")
            .args(["capture-pane", "-p", "-t", &session])
            .output()
            .map(|o| String::from_utf8_lossy(&o.stdout).into_owned())
            .unwrap_or_default()
    };
    let alive = || {
        Command::new("tmux")
            .args(["has-session", "-t", &session])
            .status()
            .is_ok_and(|s| s.success())
    };
    let deadline = Instant::now() + Duration::from_secs(60);
    let mut pane = capture();
    while !(pane.contains(&format!("softarm top: prefix {prefix}")) && pane.contains("p6 ")) {
        if Instant::now() > deadline {
            let _ = Command::new("tmux")
                .args(["kill-session", "-t", &session])
                .status();
            panic!("softarm top did not draw its frame in tmux:\n{pane}");
        }
        std::thread::sleep(Duration::from_millis(100));
        pane = capture();
    }
    assert_contains_all(
        &pane,
        &["softarm top (q to quit)", "softarm/command", "smc "],
    );
    let _ = Command::new("tmux")
        .args(["send-keys", "-t", &session, "q"])
        .status();
    let deadline = Instant::now() + Duration::from_secs(30);
    while alive() {
        if Instant::now() > deadline {
            let _ = Command::new("tmux")
                .args(["kill-session", "-t", &session])
                .status();
            panic!("softarm top did not leave on `q`:\n{}", capture());
        }
        std::thread::sleep(Duration::from_millis(100));
    }
}

#[test]
fn topic_tools_top_and_mcap_on_a_running_pipeline() {
    let mut run = Run::new("oper");
    let log = run.dir.join("run.log");
    let args = launcher_args(
        &run,
        &log,
        &["--scenario", "reach", "--duration", "120", "--lockstep"],
    );
    spawn_launcher(&mut run, &args);
    // Every stage started (the camera last).
    let mut lines: Vec<String> = Vec::new();
    let deadline = Instant::now() + Duration::from_secs(240);
    while !lines
        .iter()
        .any(|l| l.starts_with("softarm-launch: started camera"))
    {
        assert!(
            Instant::now() < deadline,
            "the pipeline did not start:\n{}\n{}",
            lines.join("\n"),
            run.all_stderr()
        );
        std::thread::sleep(Duration::from_millis(50));
        lines.extend(run.stdout(LAUNCH));
    }
    let pids = started_pids(&lines);
    let prefix = run.prefix().to_string();

    // list: the publishers and subscribers, with the launcher's pids.
    let list = text(&softarm_ok(["list", "--prefix", &prefix]));
    let smc = format!("smc ({})", pids["smc"]);
    let pio = format!("pressure-io ({})", pids["pressure-io"]);
    let rec = format!("recorder ({})", pids["recorder"]);
    let command_row = list
        .lines()
        .find(|l| l.starts_with("| softarm/command | PressureCommand |"))
        .unwrap_or_else(|| panic!("no softarm/command row in:\n{list}"));
    let cells: Vec<&str> = command_row.split('|').map(str::trim).collect();
    assert_eq!(cells[3], smc, "{list}");
    assert!(cells[4].contains(&pio) && cells[4].contains(&rec), "{list}");
    assert!(
        !list.contains("softarm-list"),
        "its own node listed:\n{list}"
    );

    // echo --json: five commands, one JSON object a line.
    let echo = text(&softarm_ok([
        "echo",
        "softarm/command",
        "--count",
        "5",
        "--json",
        "-",
        "--prefix",
        &prefix,
    ]));
    let echoed: Vec<PressureCommand> = echo
        .lines()
        .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("{e}: {l}")))
        .collect();
    assert_eq!(echoed.len(), 5, "{echo}");
    // The human form: a block per sample in field order.
    let human = text(&softarm_ok([
        "echo", "rig", "--count", "1", "--prefix", &prefix,
    ]));
    assert!(human.starts_with("--- softarm/rig\nseq: "), "{human}");
    assert_contains_all(&human, &["\nt_ns: ", "\ntip_position_m: [", "\nflags: 2\n"]);

    // hz: in lockstep a command per 1 ms tick of stamps.
    let hz = text(&softarm_ok([
        "hz", "command", "--window", "0.2", "--count", "2", "--prefix", &prefix,
    ]));
    let hz_lines: Vec<&str> = hz.lines().collect();
    assert_eq!(hz_lines.len(), 2, "{hz}");
    for l in hz_lines {
        assert!(l.starts_with("softarm/command: rate "), "{l}");
        let (samples, span, rate, lost) = hz_line(l);
        let ticks = (span * 1000.0).round() as u64;
        assert!(span >= 0.2, "{l}");
        assert_eq!(samples + lost, ticks, "one command a tick: {l}");
        assert!((rate - samples as f64 / span).abs() < 0.1, "{l}");
        if lost == 0 {
            assert!(l.contains("rate 1000.0 Hz"), "{l}");
        }
    }

    // top --once: the stages with the launcher's pids, rates, latency, pressures.
    let top = text(&softarm_ok(["top", "--once", "--prefix", &prefix]));
    assert_contains_all(
        &top,
        &[
            &format!("softarm top: prefix {prefix}"),
            "scenario reach (lockstep): ",
            "of 123.0 s",
            "safe state: ",
            "softarm/command",
            "tip error (rig (truth)): now ",
            "pressures, MPa (limits 0.00 .. 1.20)",
            "p6 ",
        ],
    );
    // pressure-io's latency table, or the line saying none came yet.
    assert!(
        top.contains("camera publish -> written (critical path)")
            || top.contains("latency: no summary on softarm/latency yet"),
        "{top}"
    );
    for (stage, launcher_name) in [
        ("smc", "smc"),
        ("pressure-io", "pressure-io"),
        ("estimator", "estimator"),
        ("camera-sim", "camera"),
        ("rig-sim", "rig-sim"),
        ("recorder", "recorder"),
        ("feedforward", "feedforward"),
    ] {
        let row = top
            .lines()
            .find(|l| l.trim_start_matches('│').starts_with(&format!("{stage} ")))
            .unwrap_or_else(|| panic!("no row of {stage} in:\n{top}"));
        assert!(
            row.contains(&format!(" {} ", pids[launcher_name])),
            "{stage}: pid {} not in `{row}`",
            pids[launcher_name]
        );
        assert!(!row.contains(" down "), "{row}");
    }
    let command_rate: f64 = top
        .lines()
        .find_map(|l| {
            let l = l.trim_start_matches('│');
            l.strip_prefix("softarm/command")
                .and_then(|r| r.split_whitespace().next())
                .and_then(|r| r.parse().ok())
        })
        .unwrap_or_else(|| panic!("no softarm/command rate in:\n{top}"));
    assert!(command_rate > 0.0, "{top}");

    // The live view in a real terminal (tmux): it draws the frame and leaves on `q`.
    if tmux_available() {
        live_view_in_tmux(&prefix);
    }

    // A service no stage opened (lockstep has no launcher heartbeat).
    let out = softarm(["echo", "heartbeat", "--count", "1", "--prefix", &prefix]);
    assert!(!out.status.success());
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("has opened softarm/heartbeat"),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );

    // Stop the run; the recorder's log holds what echo printed.
    let status = run.terminate(LAUNCH);
    assert_eq!(status.code(), Some(143), "{}", run.all_stderr());
    let contents = read_log(&log).expect("the recorder's log");
    let recorded: HashMap<u64, PressureCommand> = contents
        .records
        .iter()
        .filter_map(|r| match r {
            Record::Command(c) => Some((c.seq, *c)),
            _ => None,
        })
        .collect();
    for e in &echoed {
        let r = recorded
            .get(&e.seq)
            .expect("the recorder has the echoed command");
        assert_eq!(
            (e.t_ns, e.frame_seq, e.setpoint_seq, e.flags),
            (r.t_ns, r.frame_seq, r.setpoint_seq, r.flags)
        );
        for (a, b) in e.pressures_pa.iter().zip(r.pressures_pa) {
            assert!((a - b).abs() <= 1e-9 * b.abs().max(1.0), "{a} vs {b}");
        }
    }

    // export --mcap, read back with Python's mcap.
    let mcap = run.dir.join("run.mcap");
    let out = softarm_ok([
        "export",
        log.to_str().unwrap_or_default(),
        "--mcap",
        mcap.to_str().unwrap_or_default(),
    ]);
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("messages to"),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    if skip_without_python_mcap() {
        return;
    }
    let script = crate::harness::workspace_root().join("tests/integration/python/read_mcap.py");
    let out = Command::new("python3")
        .arg(&script)
        .arg(&mcap)
        .output()
        .expect("python3");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("JSON");
    let count = |kind: fn(&Record) -> bool| contents.records.iter().filter(|r| kind(r)).count();
    let want = [
        (
            "softarm/marker",
            "MarkerSample",
            count(|r| matches!(r, Record::Marker(_))),
        ),
        (
            "softarm/state",
            "StateEstimate",
            count(|r| matches!(r, Record::State(_))),
        ),
        (
            "softarm/setpoint",
            "Setpoint",
            count(|r| matches!(r, Record::Setpoint(_))),
        ),
        ("softarm/command", "PressureCommand", recorded.len()),
        (
            "softarm/applied",
            "AppliedPressure",
            count(|r| matches!(r, Record::Applied(_))),
        ),
        (
            "softarm/rig",
            "RigState",
            count(|r| matches!(r, Record::Rig(_))),
        ),
    ];
    for (topic, schema, n) in want {
        let t = &v[topic];
        assert_eq!(t["schema_name"], schema, "{topic}");
        assert_eq!(t["schema_encoding"], "jsonschema", "{topic}");
        assert_eq!(t["message_encoding"], "json", "{topic}");
        assert_eq!(t["schema"]["title"], schema, "{topic}");
        assert_eq!(t["count"].as_u64(), Some(n as u64), "{topic}");
        assert!(n > 0, "{topic}");
        assert_eq!(
            t["first"]["log_time"], t["first"]["data"]["t_ns"],
            "{topic}"
        );
    }
    let first = &v["softarm/command"]["first"]["data"];
    let first_cmd = contents
        .records
        .iter()
        .find_map(|r| match r {
            Record::Command(c) => Some(*c),
            _ => None,
        })
        .expect("a command");
    assert_eq!(first["seq"].as_u64(), Some(first_cmd.seq));
    let p: Vec<f64> = first["pressures_pa"]
        .as_array()
        .expect("pressures")
        .iter()
        .filter_map(serde_json::Value::as_f64)
        .collect();
    assert_eq!(p, first_cmd.pressures_pa.to_vec());
}

/// A short reach (1 s after the pre-roll) for a log of `softarm simulate`.
const TINY_SCENARIO: &str = r#"
name = "tiny"
description = "A short reach for the export test."
paper_figure = "Fig. 7"
seed = 7
[controller]
mode = "smc"
feedforward = "static"
[trajectory]
start_m = [0.0, 0.0, 0.56]
[[trajectory.segments]]
kind = "move"
to_m = [0.08, 0.0, 0.55]
duration_s = 0.6
[[trajectory.segments]]
kind = "hold"
duration_s = 0.4
[paper]
condition = "sim"
x = { mean_abs = 0.0024, peak_abs = 0.0064 }
z = { mean_abs = 0.0054, peak_abs = 0.0081 }
"#;

#[test]
fn operator_tools_refuse_bad_input_clearly() {
    // A prefix nobody runs.
    let prefix = softarm::services::RunConfig::unique("nopipe")
        .prefix()
        .to_string();
    for args in [
        vec!["list", "--prefix", &prefix],
        vec!["echo", "softarm/command", "--prefix", &prefix],
        vec!["hz", "command", "--prefix", &prefix],
        vec!["top", "--once", "--prefix", &prefix],
    ] {
        let out = softarm(&args);
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{args:?}");
        assert!(
            err.contains(&format!(
                "no softarm pipeline is running with prefix `{prefix}`"
            )),
            "{args:?}: {err}"
        );
    }
    let out = softarm(["echo", "softarm/nope", "--prefix", &prefix]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert_contains_all(&err, &["unknown service `softarm/nope`", "softarm/marker"]);
    let out = softarm(["hz", "command", "--window", "0", "--prefix", &prefix]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--window must be"));
    let out = softarm(["top", "--interval", "50", "--prefix", &prefix]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--interval must be"));
    // No files of the prefix were made by the refused tools.
    assert!(
        softarm::services::files_of_prefix(&prefix)
            .expect("list")
            .is_empty()
    );

    // export needs --csv or --mcap; --mcap needs a file and a recorder's log.
    let out = softarm(["export", "x.log"]);
    assert!(!out.status.success());
    let dir = std::env::temp_dir().join(format!("softarm-test-{prefix}"));
    std::fs::create_dir_all(&dir).expect("dir");
    let log: PathBuf = dir.join("sim.log");
    let scenario = dir.join("tiny.toml");
    std::fs::write(&scenario, TINY_SCENARIO).expect("scenario");
    softarm_ok([
        "simulate",
        "--scenario",
        scenario.to_str().unwrap_or_default(),
        "--log",
        log.to_str().unwrap_or_default(),
    ]);
    let out = softarm([
        "export",
        log.to_str().unwrap_or_default(),
        "--mcap",
        dir.join("x.mcap").to_str().unwrap_or_default(),
    ]);
    assert!(!out.status.success());
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("export it with --csv"),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn operator_tools_help_tells_their_flags() {
    for (cmd, parts) in [
        ("list", vec!["--prefix"]),
        ("echo", vec!["SERVICE", "--count", "--json", "--prefix"]),
        ("hz", vec!["SERVICE", "--window", "--count", "--prefix"]),
        ("top", vec!["--once", "--interval", "--prefix"]),
        ("export", vec!["--csv", "--mcap"]),
    ] {
        let help = text(&softarm_ok([cmd, "--help"]));
        assert_contains_all(&help, &parts);
    }
}
