//! The launch script as a user runs it: `launch/softarm-launch --profile sim --scenario reach
//! --duration 10`, in real time and in lockstep, exits 0, prints the error table, and leaves no
//! file of the run's prefix in /dev/shm.

use std::time::Duration;

use crate::harness::{Run, bin_dir, workspace_root};

fn launch(lockstep: bool) {
    let mut run = Run::new(if lockstep { "lls" } else { "lrt" });
    let script = workspace_root().join("launch/softarm-launch");
    let log = run.dir.join("run.log");
    let mut args: Vec<String> = [
        "--profile",
        "sim",
        "--scenario",
        "reach",
        "--duration",
        "10",
        "--prefix",
        run.prefix(),
        "--log",
    ]
    .iter()
    .map(ToString::to_string)
    .collect();
    args.push(log.display().to_string());
    if lockstep {
        args.push("--lockstep".into());
    }
    let bins = bin_dir().display().to_string();
    run.spawn(
        "launch",
        &script,
        &args,
        &[("SOFTARM_NO_BUILD", "1"), ("SOFTARM_BIN_DIR", &bins)],
    );
    let statuses = run.wait_all(Duration::from_secs(240));
    let out = run.stdout("launch").join("\n");
    assert!(
        statuses.iter().all(|(_, s)| s.success()),
        "launcher failed: {statuses:?}\nstdout:\n{out}\nstderr:\n{}",
        run.stderr("launch")
    );
    for part in [
        "| scenario | sensing |",
        "| reach | camera | default |",
        "p50",
        "p99",
    ] {
        assert!(out.contains(part), "`{part}` missing in the output:\n{out}");
    }
    let shm: Vec<_> = std::fs::read_dir("/dev/shm")
        .expect("/dev/shm")
        .flatten()
        .filter(|e| e.file_name().to_string_lossy().starts_with(run.prefix()))
        .map(|e| e.path())
        .collect();
    assert!(shm.is_empty(), "files of the run left in /dev/shm: {shm:?}");
}

/// Real time: 13 s of wall time (3 s pre-roll and 10 s of `reach`).
#[test]
fn launch_script_runs_reach_in_real_time_and_cleans_up() {
    launch(false);
}

/// Lockstep: the same run in simulated time.
#[test]
fn launch_script_runs_reach_in_lockstep_and_cleans_up() {
    launch(true);
}
