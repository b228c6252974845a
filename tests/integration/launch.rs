//! The launch script as a user runs it: `launch/softarm-launch --profile sim --scenario reach
//! --duration 10`, in real time and in lockstep, exits 0, prints the error table, and leaves no
//! file of the run's prefix in /dev/shm.

use std::time::Duration;

use crate::harness::{Run, assert_contains_all};
use crate::launcher::{launcher_args, launcher_output, spawn_launch_script};

fn launch(lockstep: bool) {
    let mut run = Run::new(if lockstep { "lls" } else { "lrt" });
    let log = run.dir.join("run.log");
    let mut extra = vec![
        "--profile",
        "sim",
        "--scenario",
        "reach",
        "--duration",
        "10",
    ];
    if lockstep {
        extra.push("--lockstep");
    }
    let args = launcher_args(&run, &log, &extra);
    spawn_launch_script(&mut run, &args);
    let out = launcher_output(&mut run, Duration::from_secs(240));
    assert_contains_all(
        &out,
        &[
            "| scenario | sensing |",
            "| reach | camera | default |",
            "p50",
            "p99",
        ],
    );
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
