//! The launcher as the tests start it: the flags that tie a run to the test's prefix and log,
//! the launcher binary or the `launch/softarm-launch` script started under a [`Run`] on the
//! harness's binaries, and its whole printed output once it has exited.

use std::path::Path;
use std::time::Duration;

use crate::harness::{Run, bin_dir, workspace_root};

/// The name of the launcher's stage in a [`Run`].
pub const LAUNCH: &str = "launch";

/// The launcher's flags for `run`: its prefix and the recorder's `log`, then `extra` (the
/// binaries' directory is added by [`spawn_launcher`] and [`spawn_launch_script`]).
pub fn launcher_args(run: &Run, log: &Path, extra: &[&str]) -> Vec<String> {
    let log = log.display().to_string();
    let mut a = crate::harness::args(&["--prefix", run.prefix(), "--log", &log]);
    a.extend(extra.iter().map(ToString::to_string));
    a
}

/// Starts the launcher binary of [`bin_dir`] with `--bin-dir` [`bin_dir`] and `args` as the
/// run's stage [`LAUNCH`]; returns at once.
pub fn spawn_launcher(run: &mut Run, args: &[String]) {
    let mut a = vec!["--bin-dir".to_string(), bin_dir().display().to_string()];
    a.extend_from_slice(args);
    run.spawn(LAUNCH, &bin_dir().join("softarm-launch"), &a, &[]);
}

/// Starts the script `launch/softarm-launch` with `args`, as a user runs it, as the run's
/// stage [`LAUNCH`], on the binaries of [`bin_dir`] (`SOFTARM_BIN_DIR`, no build); returns at
/// once.
pub fn spawn_launch_script(run: &mut Run, args: &[String]) {
    let bins = bin_dir().display().to_string();
    run.spawn(
        LAUNCH,
        &workspace_root().join("launch/softarm-launch"),
        args,
        &[("SOFTARM_NO_BUILD", "1"), ("SOFTARM_BIN_DIR", &bins)],
    );
}

/// Waits up to `timeout` for the launcher and whatever else `run` started to exit; returns
/// the launcher's whole stdout. Panics with it and every stderr if any of them failed.
pub fn launcher_output(run: &mut Run, timeout: Duration) -> String {
    let statuses = run.wait_all(timeout);
    let out = run
        .stdout_to_end(LAUNCH, Duration::from_secs(10))
        .join("\n");
    assert!(
        statuses.iter().all(|(_, s)| s.success()),
        "launcher failed: {statuses:?}\nstdout:\n{out}\nstderr:\n{}",
        run.all_stderr()
    );
    out
}

/// Hang guard of [`launch_to_end`].
const LAUNCH_TIMEOUT: Duration = Duration::from_secs(300);

/// Asserts that the `--dry-run` line of each of the critical path's stages and rig-sim in
/// `out` holds `flags` (the flags handed on to every stage).
pub fn assert_handed_to_every_stage(out: &str, flags: &str) {
    for stage in ["camera", "estimator", "smc", "pressure-io", "rig-sim"] {
        let line = out
            .lines()
            .find(|l| l.contains(&format!(". {stage}: ")))
            .unwrap_or_else(|| panic!("no {stage} line in:\n{out}"));
        assert!(line.contains(flags), "{line}");
    }
}

/// Runs the launcher binary with `args` ([`spawn_launcher`]) and whatever `run` already
/// started to the end ([`launcher_output`], hang guard 300 s); the launcher's stdout.
pub fn launch_to_end(run: &mut Run, args: &[String]) -> String {
    spawn_launcher(run, args);
    launcher_output(run, LAUNCH_TIMEOUT)
}

/// The scheduling policy and priority of process `pid` as chrt(1) reports them (an
/// independent reading of what the launcher reports from /proc).
fn chrt_of(pid: u32) -> Option<(String, u32)> {
    let out = std::process::Command::new("chrt")
        .args(["-p", &pid.to_string()])
        .output()
        .ok()?;
    let text = String::from_utf8_lossy(&out.stdout).to_string();
    let policy = text
        .lines()
        .find_map(|l| l.split_once("scheduling policy: "))?
        .1
        .trim()
        .to_string();
    let prio = text
        .lines()
        .find_map(|l| l.split_once("scheduling priority: "))?
        .1
        .trim()
        .parse()
        .ok()?;
    Some((policy, prio))
}

/// Issue 15, item 3: `--realtime` in the sim profile. Where this machine grants SCHED_FIFO
/// (`chrt -f 1 true` succeeds), camera, estimator, smc, pressure-io and rig-sim run on it at
/// their documented priorities (read with chrt while the run goes on), the recorder and the
/// feedforward stay SCHED_OTHER, and the launcher prints each stage's policy; where it refuses
/// it, each of those stages warns with the errno and what to do, and the run still completes.
/// Not a timing test: what a run under load achieves is `softarm bench --only load`.
#[test]
fn realtime_flag_puts_the_critical_stages_on_sched_fifo() {
    let granted = std::process::Command::new("chrt")
        .args(["-f", "1", "true"])
        .status()
        .is_ok_and(|s| s.success());
    let mut run = Run::new("lrt");
    let log = run.dir.join("run.log");
    let args = launcher_args(
        &run,
        &log,
        &["--scenario", "reach", "--duration", "2", "--realtime"],
    );
    spawn_launcher(&mut run, &args);
    let mut seen: Vec<String> = Vec::new();
    let deadline = std::time::Instant::now() + Duration::from_secs(90);
    while !seen.iter().any(|l| l.contains("started camera (pid")) {
        seen.extend(run.stdout(LAUNCH));
        assert!(
            std::time::Instant::now() < deadline,
            "the pipeline did not start:\n{}\n{}",
            seen.join("\n"),
            run.all_stderr()
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    let pids: Vec<(String, u32)> = seen
        .iter()
        .filter_map(|l| {
            let (name, pid) = l
                .strip_prefix("softarm-launch: started ")?
                .split_once(" (pid ")?;
            Some((name.to_string(), pid.trim_end_matches(')').parse().ok()?))
        })
        .collect();
    assert_eq!(pids.len(), 7, "{pids:?}");
    let expected = [
        ("pressure-io", 49),
        ("smc", 47),
        ("estimator", 45),
        ("camera", 43),
        ("rig-sim", 41),
    ];
    if granted {
        for (name, pid) in &pids {
            let sched = chrt_of(*pid).unwrap_or_else(|| panic!("chrt -p {pid} ({name})"));
            match expected.iter().find(|(n, _)| n == name) {
                Some((_, prio)) => {
                    assert_eq!(sched, ("SCHED_FIFO".to_string(), *prio), "{name}")
                }
                None => assert_eq!(sched.0, "SCHED_OTHER", "{name} stays normal"),
            }
        }
    }
    let out = launcher_output(&mut run, Duration::from_secs(120));
    let out = format!("{}\n{out}", seen.join("\n"));
    let err = crate::harness::strip_ansi(&run.all_stderr());
    assert!(
        out.contains("(--realtime: SCHED_FIFO, memory locked)"),
        "{out}"
    );
    for (name, prio) in expected {
        if granted {
            assert!(
                out.contains(&format!(
                    "softarm-launch: real time: {name} SCHED_FIFO {prio}"
                )),
                "{name}:\n{out}"
            );
        } else {
            assert!(
                out.contains(&format!("softarm-launch: real time refused for {name}")),
                "{name}:\n{out}"
            );
        }
    }
    if !granted {
        assert!(
            err.contains("SCHED_FIFO priority 49 refused: EPERM") && err.contains("ulimit -r"),
            "{err}"
        );
    }
    assert!(!out.contains("real time: recorder") && !out.contains("real time: feedforward"));
    assert_eq!(run.leftovers(), Vec::<std::path::PathBuf>::new());
}

/// `--realtime` with `--lockstep` is refused with a reason (SCHED_FIFO processes computing
/// flat out would starve the machine).
#[test]
fn realtime_is_refused_in_lockstep() {
    let out = std::process::Command::new(bin_dir().join("softarm-launch"))
        .args(["--lockstep", "--realtime", "--dry-run"])
        .output()
        .expect("running softarm-launch");
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("--realtime is for real-time runs"), "{err}");
}
