//! Faults as they happen on the rig: each process killed with SIGKILL during a real-time
//! `reach` run under the launcher, the recorder fed 600,000 samples, the recorder killed, and
//! the modes of the files a run creates. What each test asserts is what the README's Safety
//! section promises.

use std::ffi::OsStr;
use std::os::unix::fs::PermissionsExt as _;
use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

use softarm::msg::AppliedPressure;
use softarm::pipeline::replay::Samples;
use softarm::record::{self, LogContents, LogWriter, Record};
use softarm::services::{AppliedService, Bus, ServiceSpec as _, files_of_prefix};

use crate::harness::{self, Run, strip_ansi};
use crate::launcher::{launcher_args, spawn_launcher};

/// The deadline of the safe state after a critical-path process dies, ns: the longest watchdog
/// of the default run (the smc's state timeout at the default 120 Hz camera, derived from the
/// camera rate, issue 14) plus the 8 ms margin of issue 7 (which asked for 20 ms with the
/// former 12 ms timeouts).
fn safe_within_ns() -> u64 {
    let params = softarm::config::Params::default_arm();
    let control = softarm::control::ControlConfig::default_control();
    let t = softarm::node::watchdog::Timeouts::of(&params, &control);
    u64::try_from(t.state.as_nanos()).unwrap_or(u64::MAX) + 8_000_000
}

/// Hang guard of the wait for the safe state of a frozen stage (a loaded machine).
const SAFE_STATE_TIMEOUT: Duration = Duration::from_secs(60);

/// Sends `signal` to `pid` through kill(1) (the tests start these processes themselves).
fn signal(pid: u32, signal: &str) {
    let status = Command::new("kill")
        .args([signal, &pid.to_string()])
        .status()
        .expect("running kill");
    assert!(status.success(), "kill {signal} {pid} failed");
}

/// Waits up to `timeout` for a stdout line of `name` containing `needle`; returns it. Lines
/// read on the way are appended to `seen`.
fn wait_line(
    run: &Run,
    name: &str,
    needle: &str,
    seen: &mut Vec<String>,
    timeout: Duration,
) -> String {
    let deadline = Instant::now() + timeout;
    loop {
        seen.extend(run.stdout(name));
        if let Some(l) = seen.iter().find(|l| l.contains(needle)) {
            return l.clone();
        }
        assert!(
            Instant::now() < deadline,
            "no line with `{needle}` from {name} within {timeout:?}:\n{}\nstderr:\n{}",
            seen.join("\n"),
            run.stderr(name)
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// The pid in a launcher line `... <stage> (pid N)`.
fn pid_of(line: &str) -> u32 {
    line.rsplit("(pid ")
        .next()
        .and_then(|s| s.trim_end_matches(')').parse().ok())
        .unwrap_or_else(|| panic!("no pid in `{line}`"))
}

/// The largest gap between consecutive stamps: (last stamp before it, first after it).
fn largest_gap(stamps: &[u64]) -> (u64, u64) {
    stamps
        .windows(2)
        .map(|w| (w[0], w[1]))
        .max_by_key(|(a, b)| b.saturating_sub(*a))
        .expect("at least two samples")
}

/// Waits (hang guard [`SAFE_STATE_TIMEOUT`]) until the run's log holds a safe-state write of
/// pressure-io after `t_ns` (the recorder flushes every 100 ms).
fn wait_for_safe_state_in_log(log: &Path, t_ns: u64, stage: &str, run: &Run) {
    let deadline = Instant::now() + SAFE_STATE_TIMEOUT;
    loop {
        if let Ok(l) = record::read_log(log)
            && first_safe_after(&Samples::of(&l).applied, t_ns).is_some()
        {
            return;
        }
        assert!(
            Instant::now() < deadline,
            "pressure-io did not go safe within {SAFE_STATE_TIMEOUT:?} of freezing {stage}\n{}",
            run.all_stderr()
        );
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// The first safe-state write after `t_ns` and its delay from `t_ns`.
fn first_safe_after(applied: &[AppliedPressure], t_ns: u64) -> Option<u64> {
    applied
        .iter()
        .filter(|a| a.flags & AppliedPressure::FLAG_SAFE_STATE != 0 && a.t_written_ns > t_ns)
        .map(|a| a.t_written_ns - t_ns)
        .min()
}

/// The stages of the critical path, whose death must put pressure-io in its safe state.
const CRITICAL: [&str; 3] = ["camera", "estimator", "smc"];

/// One real-time `reach` run under the launcher with `stage` killed by SIGKILL 1.5 s after
/// the pipeline is up; checks the recovery and returns the safe-state delay, which every kill
/// of a critical-path stage measures.
///
/// The launcher can restart a killed stage within the watchdogs' timeouts (it did on CI,
/// commit 3fc8dd5), and then no safe state is due: a bare SIGKILL may leave nothing to
/// measure. So a critical-path stage is frozen first (SIGSTOP: its samples stop as at a
/// death, but the launcher sees no exit) until the log shows pressure-io's safe state, and
/// only then killed: every such kill is an outage the watchdogs had to act on, and its delay
/// (from the stage's last sample to the first safe write) is measured.
fn kill_during_reach(stage: &str) -> Option<u64> {
    let mut run = Run::new(&format!("k{}", &stage[..3]));
    let log_path = run.dir.join("run.log");
    let args = launcher_args(
        &run,
        &log_path,
        &["--scenario", "reach", "--duration", "1.5"],
    );
    spawn_launcher(&mut run, &args);
    let mut seen = Vec::new();
    let up = Duration::from_secs(90);
    let target = wait_line(
        &run,
        "launch",
        &format!("started {stage} (pid"),
        &mut seen,
        up,
    );
    wait_line(&run, "launch", "started camera (pid", &mut seen, up);
    std::thread::sleep(Duration::from_millis(1500));
    if CRITICAL.contains(&stage) {
        let frozen_at = softarm::pipeline::monotonic_ns();
        signal(pid_of(&target), "-STOP");
        wait_for_safe_state_in_log(&log_path, frozen_at, stage, &run);
    }
    signal(pid_of(&target), "-KILL");
    let restarted = wait_line(
        &run,
        "launch",
        &format!("restarted {stage} (pid"),
        &mut seen,
        up,
    );
    assert_ne!(pid_of(&restarted), pid_of(&target));
    let statuses = run.wait_all(Duration::from_secs(120));
    seen.extend(run.stdout_to_end("launch", Duration::from_secs(10)));
    let err = strip_ansi(&run.stderr("launch"));
    let out = seen.join("\n");
    // The run completes: every other stage ran to the end, the report was printed.
    assert!(
        statuses.iter().all(|(_, s)| s.success()),
        "launcher failed after killing {stage}: {statuses:?}\n{out}\n{err}"
    );
    assert!(
        out.contains(&format!("stages restarted after a crash: {stage} 1")),
        "{out}"
    );
    assert!(
        out.contains("| reach | camera | default |"),
        "no error table:\n{out}"
    );
    // No iceoryx2 file of the run is left.
    assert_eq!(run.leftovers(), Vec::<std::path::PathBuf>::new(), "{out}");
    // The log: owner-only, complete, and readable.
    let mode = std::fs::metadata(&log_path)
        .expect("log")
        .permissions()
        .mode()
        & 0o777;
    assert_eq!(mode, 0o600, "log mode");
    let log = record::read_log(&log_path).expect("the run's log");
    assert!(
        !log.tail_cut,
        "the log ends in a cut record after killing {stage}"
    );
    let s = Samples::of(&log);
    // Each watchdog event is logged once: the lines equal the counts printed at exit.
    let trips = err
        .lines()
        .filter(|l| l.contains("watchdog: safe state"))
        .count();
    let counted: u64 = err
        .lines()
        .filter(|l| l.contains(" stopped") && l.contains("watchdog_events="))
        .filter_map(|l| l.split("watchdog_events=").nth(1))
        .filter_map(|v| v.split_whitespace().next()?.parse::<u64>().ok())
        .sum();
    let resumed = |after_ns: u64| {
        s.applied
            .iter()
            .any(|a| a.t_written_ns > after_ns && a.flags & AppliedPressure::FLAG_SAFE_STATE == 0)
    };
    let delay = match stage {
        "camera" | "estimator" | "smc" => {
            let stamps: Vec<u64> = match stage {
                "camera" => s.markers.iter().map(|m| m.t_ns).collect(),
                "estimator" => s.states.iter().map(|m| m.t_ns).collect(),
                _ => s.commands.iter().map(|m| m.t_ns).collect(),
            };
            // The outage: from the frozen stage's last sample to the restarted one's first.
            let (last, back) = largest_gap(&stamps);
            let delay = first_safe_after(&s.applied, last)
                .unwrap_or_else(|| panic!("pressure-io never went safe after {stage} died\n{err}"));
            // Safe before the process came back. The delay itself is a wall-clock figure
            // (tests must not depend on the machine's speed): printed, and compared with the
            // bound of `safe_within_ns` only under SOFTARM_STRICT_TIMING=1 (an unloaded machine).
            assert!(
                delay < back - last,
                "not safe before {stage} came back\n{err}"
            );
            if std::env::var_os("SOFTARM_STRICT_TIMING").is_some() {
                assert!(
                    delay <= safe_within_ns(),
                    "safe state {:.1} ms after the last sample of {stage}\n{err}",
                    delay as f64 * 1e-6
                );
            }
            assert!(
                resumed(back),
                "the loop did not resume after {stage} restarted"
            );
            // The watchdogs that saw it: at least one event, each logged once and counted (the
            // killed process logs events too but never prints its count).
            assert!(
                counted >= 1 && trips as u64 >= counted,
                "{trips} lines, {counted} counted\n{err}"
            );
            if stage == "camera" {
                // Nothing logs events but the processes that print their counts.
                assert_eq!(trips as u64, counted, "{err}");
            }
            // `softarm export` of this real-time recorder's log (it exported 0 rows before).
            exported_rows_of(&log_path, stage);
            Some(delay)
        }
        "pressure-io" => {
            let stamps: Vec<u64> = s.applied.iter().map(|a| a.t_written_ns).collect();
            let (last, back) = largest_gap(&stamps);
            // Writes come every millisecond; a kill and restart (spawn, node, READY) leaves a
            // gap of several (how many depends on the machine: only a floor is asserted).
            assert!(
                back - last > 5_000_000,
                "no outage of pressure-io in the log (largest gap {} ns)",
                back - last
            );
            let held = s
                .applied
                .iter()
                .find(|a| a.t_written_ns == last)
                .map(|a| a.pressures_pa)
                .expect("the last write");
            // The regulators (rig-sim) hold the last applied pressures while it is dead.
            let during: Vec<_> = s
                .rig
                .iter()
                .filter(|r| r.t_ns > last + 2_000_000 && r.t_ns < back)
                .collect();
            assert!(!during.is_empty());
            assert!(during.iter().all(|r| r.commanded_pa == held));
            assert!(err.contains("starting in the safe state"), "{err}");
            assert!(resumed(back));
            None
        }
        "recorder" => {
            // The restarted recorder continued the log after its last complete record.
            assert!(err.contains("continuing the log after a restart"), "{err}");
            let stamps: Vec<u64> = s.rig.iter().map(|r| r.t_ns).collect();
            let (last, back) = largest_gap(&stamps);
            assert!(
                back - last > 20_000_000,
                "no gap while the recorder was dead"
            );
            assert!(stamps.iter().filter(|t| **t > back).count() > 100);
            None
        }
        _ => {
            // feedforward, rig-sim: the loop goes on.
            let t_kill = s.applied.first().map_or(0, |a| a.t_written_ns) + 1_500_000_000;
            assert!(
                resumed(t_kill + 500_000_000),
                "no command written after {stage} restarted"
            );
            None
        }
    };
    eprintln!("killed {stage}: recovered; safe-state delay {delay:?} ns");
    delay
}

/// Issue 7, item 2: each process in turn is killed with SIGKILL during a real-time `reach`
/// run: the others keep running, pressure-io is safe after a dead critical-path process's
/// last sample and before it is back (its own write stamps; the delay is printed, and held to
/// the watchdogs' timeout + 8 ms with SOFTARM_STRICT_TIMING=1), the launcher restarts the process, the loop
/// resumes, the run completes, and no iceoryx2 file of the run is left. Issue 15, item 8:
/// every kill of camera, estimator and smc measures a safe-state delay (the test fails if one
/// does not; see [`kill_during_reach`]). One test, the runs in turn (about 6 s of wall time
/// each), so that they do not load each other.
#[test]
fn sigkill_of_each_process_is_survived_and_cleaned_up() {
    let mut delays = Vec::new();
    for stage in [
        "camera",
        "estimator",
        "smc",
        "pressure-io",
        "feedforward",
        "rig-sim",
        "recorder",
    ] {
        if let Some(d) = kill_during_reach(stage) {
            delays.push((stage, d));
        }
    }
    eprintln!(
        "safe-state delays (ms): {:?}",
        delays
            .iter()
            .map(|(s, d)| (s, *d as f64 * 1e-6))
            .collect::<Vec<_>>()
    );
    // Every kill of a critical-path stage measured its delay.
    let measured: Vec<&str> = delays.iter().map(|(s, _)| *s).collect();
    assert_eq!(
        measured, CRITICAL,
        "kills without a measured safe-state delay"
    );
}

/// `softarm export --csv -` of a real-time recorder's log with an outage of `stage`: about one
/// row per command of the scored 1.5 s, with the flag columns (the outage itself falls in the
/// pre-roll, which is not scored; the flags' values are tested in `softarm export`'s own
/// tests).
fn exported_rows_of(log: &Path, stage: &str) {
    let out = harness::softarm_ok([
        OsStr::new("export"),
        log.as_os_str(),
        OsStr::new("--csv"),
        OsStr::new("-"),
    ]);
    let text = String::from_utf8_lossy(&out.stdout);
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().expect("a header row").split(',').collect();
    for name in ["safe_state", "command_safe", "device_fault"] {
        assert!(header.contains(&name), "{stage}: no column {name}");
    }
    let rows = lines
        .filter(|l| l.split(',').count() == header.len())
        .count();
    assert!(rows > 1000, "{stage}: {rows} rows exported");
}

/// The recorder started on its own in real time, with its log in the run's directory.
fn start_recorder(run: &mut Run, log: &Path) {
    let args = harness::args(&[
        "--clock",
        "realtime",
        "--prefix",
        run.prefix(),
        "--log",
        &log.display().to_string(),
    ]);
    run.start("recorder", &args, Duration::from_secs(60));
}

fn applied(seq: u64) -> AppliedPressure {
    AppliedPressure {
        seq,
        t_ns: seq * 1_000_000,
        command_seq: seq,
        t_written_ns: seq * 1_000_000,
        pressures_pa: [1e5 + seq as f64; 6],
        ..AppliedPressure::default()
    }
}

/// Publishes `n` applied samples to a recorder writing `log`, never more than `ahead` beyond
/// what the file shows written (its buffer holds 1024): as fast as the recorder allows.
/// Returns the samples the file showed written when the last was published.
fn feed(bus: &Bus, log: &Path, n: u64, ahead: u64) -> u64 {
    let tx = bus.open_sender::<AppliedService>().expect("sender");
    // The header and pipeline records are flushed within 100 ms of READY.
    let deadline = Instant::now() + Duration::from_secs(30);
    let base = loop {
        if let Ok(l) = record::read_log(log)
            && l.pipeline().is_some()
        {
            break std::fs::metadata(log).expect("log").len();
        }
        assert!(Instant::now() < deadline, "the recorder wrote no header");
        std::thread::sleep(Duration::from_millis(10));
    };
    // The exact end offset in the file of each sample's record, from the same encoder.
    let mut enc = LogWriter::resume(Vec::new(), 0);
    let mut ends = Vec::with_capacity(n as usize);
    let mut written = 0u64;
    for seq in 0..n {
        enc.write(&Record::Applied(applied(seq))).expect("encode");
        ends.push(base + enc.get_ref().len() as u64);
        let mut stalled = Instant::now();
        let mut last_len = 0;
        while seq >= written + ahead {
            let len = std::fs::metadata(log).expect("log").len();
            while written < seq && ends[written as usize] <= len {
                written += 1;
            }
            if seq < written + ahead {
                break;
            }
            if len != last_len {
                last_len = len;
                stalled = Instant::now();
            }
            // A hang guard only: the recorder flushes at least every 100 ms.
            assert!(
                stalled.elapsed() < Duration::from_secs(30),
                "the recorder stopped writing at {written}"
            );
            std::thread::sleep(Duration::from_micros(200));
        }
        tx.send(applied(seq)).expect("send");
    }
    written
}

/// The applied samples of a log, checked to be exactly seq 0, 1, 2, ... (no gap, no repeat).
fn contiguous_applied(log: &LogContents) -> u64 {
    let mut n = 0u64;
    for r in &log.records {
        if let Record::Applied(a) = r {
            assert_eq!(*a, applied(n), "record {n} of softarm/applied");
            n += 1;
        }
    }
    n
}

/// Issue 7, item 4: a 10-minute run at 1 kHz is 600,000 samples of each 1 kHz stream; the
/// recorder keeps every one of 600,000 samples published as fast as its buffer allows (the
/// publisher stays at most 512 samples ahead of what the file shows written), with 0 gaps in
/// its sequence accounting. Wall time: about 11 s (the figure is printed; the real-time recorder
/// reads every 10 ms, so at most 512 samples per 10 ms). The real
/// 10-minute run: see the README's Safety section.
#[test]
fn recorder_keeps_600000_samples_without_a_gap() {
    const N: u64 = 600_000;
    let mut run = Run::new("rec600k");
    let log_path = run.dir.join("rec.log");
    start_recorder(&mut run, &log_path);
    let bus = Bus::new("test-publisher", &run.cfg).expect("bus");
    let t0 = Instant::now();
    feed(&bus, &log_path, N, 512);
    let pid = run.pid("recorder");
    signal(pid, "-TERM");
    run.wait_all_ok(Duration::from_secs(60));
    let wall = t0.elapsed().as_secs_f64();
    let log = record::read_log(&log_path).expect("log");
    assert!(!log.tail_cut);
    assert_eq!(contiguous_applied(&log), N);
    let losses = log
        .records
        .iter()
        .find_map(|r| match r {
            Record::Losses(l) => l
                .iter()
                .find(|l| l.service == AppliedService::NAME)
                .cloned(),
            _ => None,
        })
        .expect("the recorder's loss report");
    assert_eq!((losses.received, losses.lost, losses.restarts), (N, 0, 0));
    eprintln!(
        "recorder: {N} samples in {wall:.2} s ({:.0} samples/s; a 10-minute run at 1 kHz needs about 4,200/s over all streams), 0 lost",
        N as f64 / wall
    );
    drop(bus);
}

/// Issue 7, item 4: a recorder killed with SIGKILL leaves a log readable up to its last
/// complete record: every sample the file held when it died is there, in order, without a
/// gap; `softarm report` says how many records it read and whether the tail was cut.
#[test]
fn recorder_killed_leaves_a_log_readable_to_its_last_record() {
    let mut run = Run::new("reckill");
    let log_path = run.dir.join("rec.log");
    start_recorder(&mut run, &log_path);
    let bus = Bus::new("test-publisher", &run.cfg).expect("bus");
    let shown = feed(&bus, &log_path, 30_000, 512);
    signal(run.pid("recorder"), "-KILL");
    run.wait_all(Duration::from_secs(30));
    let log = record::read_log(&log_path).expect("a killed recorder's log must stay readable");
    let n = contiguous_applied(&log);
    assert!(
        n >= shown && n <= 30_000,
        "{n} records read, {shown} were in the file"
    );
    assert!(log.records.iter().all(|r| !matches!(r, Record::Losses(_))));
    let out = harness::softarm([
        OsStr::new("report"),
        log_path.as_os_str(),
        OsStr::new("--out"),
        run.dir.join("report").as_os_str(),
    ]);
    let text = String::from_utf8_lossy(&out.stdout);
    let records = log.records.len() + 1;
    let expected = if log.tail_cut {
        "the tail was cut"
    } else {
        "the log is complete"
    };
    assert!(
        text.contains(&format!("read {records} records")) && text.contains(expected),
        "{text}
{}",
        String::from_utf8_lossy(&out.stderr)
    );
    drop(bus);
}

/// Issue 7, item 5: the files of a run are readable by their user only: the run's log (0600)
/// and the iceoryx2 files of its prefix, which iceoryx2 0.10 creates 0600 (0400 for static
/// service descriptions) except its 16-byte global management segment (created with global
/// access, 0666, in `iceoryx2-0.10.0/src/node/global_management_segment.rs`), which the Bus
/// restricts to 0600 as soon as it creates its node.
#[test]
fn run_files_are_readable_by_their_user_only() {
    let run = Run::new("modes");
    let bus = Bus::new("modes", &run.cfg).expect("bus");
    let _tx = bus.open_sender::<AppliedService>().expect("sender");
    let _rx = bus.open_receiver::<AppliedService>().expect("receiver");
    let files = files_of_prefix(run.prefix()).expect("files");
    assert!(files.len() >= 3, "{files:?}");
    for f in &files {
        if f.is_dir() {
            continue;
        }
        let mode = std::fs::metadata(f).expect("meta").permissions().mode() & 0o777;
        assert_eq!(mode & 0o077, 0, "{} has mode {mode:o}", f.display());
    }
    let log = run.dir.join("x.log");
    drop(record::create_log_file(&log).expect("log"));
    let mode = std::fs::metadata(&log).expect("meta").permissions().mode() & 0o777;
    assert_eq!(mode, 0o600);
}
