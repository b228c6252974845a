//! The start from vented valves through the launcher (issue 15 item 4): `softarm-launch
//! --profile sim --vented-start` starts rig-sim's arm hanging under vented valves, as the
//! rig's valve controller powers up, and the stages run the start sequence of
//! `softarm::node::start`: the ramp to the start pose's feedforward, the settle on the
//! camera's tip, then the closed loop.

use std::time::Duration;

use softarm::config::Params;
use softarm::msg::{AppliedPressure, PressureCommand, StateEstimate};
use softarm::pipeline::replay::Samples;
use softarm::record::{LogContents, read_log};
use softarm::scenario::Scenario;
use softarm::sim::{self, PREROLL_S, Sensing};

use crate::harness::Run;
use crate::launcher::{launcher_args, launcher_output, spawn_launcher};

/// What every vented start must show in its log: the arm hanging at the wiring guide's tip at
/// first; the start's commands first, then the law's, the loop closed before the trajectory
/// starts; no start command stepping faster than `[start] ramp_rate_pa_per_s` (each step
/// against the time between the two commands' ticks), and pressure-io writing those commands
/// unchanged until the loop closes; no frame rejected by the tip filter's gate; no safe command and no safe state. Returns the index of the first
/// command of the law.
fn check_vented_start(s: &Samples, strict_timing: bool) -> usize {
    let rate = Params::default_arm().start.ramp_rate_pa_per_s;
    let z0 = s.rig.first().expect("rig states").tip_position_m[2];
    assert!((z0 - 0.468).abs() < 0.003, "the arm starts at z = {z0} m");
    let is_start = |c: &PressureCommand| c.flags & PressureCommand::FLAG_START != 0;
    let closed = s
        .commands
        .iter()
        .position(|c| !is_start(c))
        .expect("the loop closes");
    assert!(closed > 0 && s.commands[..closed].iter().all(is_start));
    assert!(!s.commands[closed..].iter().any(is_start));
    let t0 = s.commands[0].t_tick_ns;
    let close_s = (s.commands[closed].t_tick_ns - t0) as f64 * 1e-9;
    assert!(
        close_s < PREROLL_S,
        "the loop closed {close_s} s after the start"
    );
    // The ramp: each start command steps by at most rate * the time since the previous one.
    for w in s.commands[..closed].windows(2) {
        let dt = (w[1].t_tick_ns - w[0].t_tick_ns) as f64 * 1e-9;
        for (a, b) in w[1].pressures_pa.iter().zip(&w[0].pressures_pa) {
            assert!(
                (a - b).abs() <= rate * dt * (1.0 + 1e-9) + 1e-9,
                "{b} -> {a} Pa in {dt} s: beyond {rate} Pa/s"
            );
        }
    }
    assert_eq!(
        s.commands[0].pressures_pa, [0.0; 6],
        "the ramp starts vented"
    );
    // What pressure-io wrote until the loop closed is those commands, unchanged.
    let first_law = s.commands[closed].seq;
    // (Up to the first write of the law: pressure-io's safe write at its stop carries
    // command_seq 0 too.)
    let written: Vec<&AppliedPressure> = s
        .applied
        .iter()
        .take_while(|a| a.command_seq < first_law)
        .filter(|a| {
            a.was_written()
                && a.flags & (AppliedPressure::FLAG_SAFE_STATE | AppliedPressure::FLAG_RAMP) == 0
        })
        .collect();
    assert!(
        written.len() > 100,
        "{} writes before the close",
        written.len()
    );
    for a in &written {
        let c = s
            .commands
            .iter()
            .find(|c| c.seq == a.command_seq)
            .expect("the written command is in the log");
        assert_eq!(a.pressures_pa, c.pressures_pa, "command {}", c.seq);
    }
    assert!(
        !s.states
            .iter()
            .any(|e| e.flags & StateEstimate::FLAG_REJECTED != 0),
        "a frame was rejected"
    );
    if !strict_timing {
        // Real time on a shared machine: a late tick can trip a watchdog (a timing, not the
        // start's behaviour); held only under SOFTARM_STRICT_TIMING=1.
        return closed;
    }
    assert!(
        !s.commands
            .iter()
            .any(|c| c.flags & PressureCommand::FLAG_SAFE != 0),
        "a safe command"
    );
    // Until the last command is written (then the run stops, and pressure-io with it).
    let last = s.commands.last().expect("commands").seq;
    let running = s
        .applied
        .iter()
        .rposition(|a| a.command_seq == last)
        .expect("the last command written");
    assert!(
        !s.applied[..=running]
            .iter()
            .any(|a| a.flags & AppliedPressure::FLAG_SAFE_STATE != 0),
        "a safe state"
    );
    closed
}

/// Runs the launcher with a vented start (sim profile, reach, plus `extra`) under the prefix
/// `name`, checks that it announced the start, and returns the run and its recorder's log.
fn vented_launch(name: &str, extra: &[&str], timeout_s: u64) -> (Run, LogContents) {
    let mut run = Run::new(name);
    let log = run.dir.join("run.log");
    let mut flags = vec!["--profile", "sim", "--scenario", "reach", "--vented-start"];
    flags.extend_from_slice(extra);
    let args = launcher_args(&run, &log, &flags);
    spawn_launcher(&mut run, &args);
    let out = launcher_output(&mut run, Duration::from_secs(timeout_s));
    assert!(out.contains("vented start: ramp"), "{out}");
    let contents = read_log(&log).expect("the recorder's log");
    (run, contents)
}

/// Lockstep: the checks of a vented start on the launcher's log, and every sample of the log
/// is that of the in-process simulation's vented start (`softarm::sim` with `vented_start`):
/// the same nodes run the start in both.
#[test]
fn a_vented_lockstep_launch_ramps_settles_and_closes_the_loop() {
    let (run, contents) = vented_launch("vls", &["--duration", "2", "--lockstep"], 300);
    let s = Samples::of(&contents);
    check_vented_start(&s, true);
    drop(run);

    let mut scenario = Scenario::load_named("reach").expect("reach");
    scenario.duration_s = 2.0;
    let mut spec = sim::default_spec(scenario, Sensing::Camera, "default");
    spec.vented_start = true;
    let (_, trace) = sim::run_traced(&spec, true).expect("in-process run");
    crate::pipeline::same_trace(&s, &trace);
}

/// Real time (what the rig runs): the checks of a vented start on the launcher's log, the
/// pressure steps measured against the wall-clock time between the smc's ticks (the writes
/// outside a safe state and its ramps are the commands); no safe command or state only with
/// `SOFTARM_STRICT_TIMING=1` (an unloaded machine: a late tick of a loaded one trips the
/// command watchdog whatever the start does).
#[test]
fn a_vented_real_time_launch_ramps_settles_and_closes_the_loop() {
    let (_run, contents) = vented_launch("vrt", &["--duration", "1"], 120);
    let strict = std::env::var_os("SOFTARM_STRICT_TIMING").is_some();
    check_vented_start(&Samples::of(&contents), strict);
}
