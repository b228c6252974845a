//! The multiprocess pipeline against the in-process simulation: a lockstep run through the
//! seven processes must publish the samples of `softarm::sim::run_traced` with the same seed
//! and the camera in the loop, bit for bit and flag for flag: both run the same nodes
//! (`softarm::node`), the processes over iceoryx2, the simulation through in-memory queues.

use std::fmt::Debug;
use std::path::Path;
use std::time::Duration;

use softarm::config::Params;
use softarm::msg::{AppliedPressure, PressureCommand, StateEstimate};
use softarm::pipeline::replay::{self, Samples};
use softarm::record::read_log;
use softarm::scenario::Scenario;
use softarm::services::{
    AppliedService, CommandService, MarkerService, RigService, ServiceSpec, SetpointService,
    StateService,
};
use softarm::sim::{self, Sensing, TickRecord, Trace};

use crate::harness::{Run, STAGES, lockstep_args, workspace_root};

/// Runs `scenario` in lockstep through the processes with the extra flags `extra`; returns
/// the recorder's samples and its rebuilt ticks.
pub fn lockstep_run(run: &mut Run, scenario: &str, extra: &[String]) -> (Samples, Vec<TickRecord>) {
    let log = run.dir.join("run.log");
    let mut args = lockstep_args(run, scenario);
    args.extend_from_slice(extra);
    run.start_stages(&STAGES, &args, &log);
    run.wait_all_ok(Duration::from_secs(300));
    let contents = read_log(&log).expect("the recorder's log");
    assert!(!contents.tail_cut, "the log ends in an incomplete record");
    let rebuilt = replay::rebuild(&contents).expect("rebuild the ticks");
    assert_eq!(rebuilt.incomplete, 0, "ticks with a missing sample");
    let samples = Samples::of(&contents);
    assert!(
        !samples.losses.is_empty(),
        "the recorder wrote no loss report"
    );
    for l in &samples.losses {
        assert_eq!((l.lost, l.restarts), (0, 0), "{}: {l:?}", l.service);
    }
    (samples, rebuilt.ticks)
}

fn bits(v: &[f64]) -> Vec<u64> {
    v.iter().map(|x| x.to_bits()).collect()
}

/// Every sample of one service, compared as printed (`{:?}` of an `f64` is its shortest
/// round-trip form, so equal text is equal bits), sequence numbers, stamps and flags included.
fn same_samples<T: Debug>(service: &str, piped: &[T], in_process: &[T]) {
    assert_eq!(
        piped.len(),
        in_process.len(),
        "{service}: number of samples"
    );
    for (i, (p, r)) in piped.iter().zip(in_process).enumerate() {
        let (p, r) = (format!("{p:?}"), format!("{r:?}"));
        assert_eq!(
            p, r,
            "{service} sample {i} differs: pipeline\n{p}\nin process\n{r}"
        );
    }
}

/// The recorder's log of a lockstep run holds exactly the samples of the in-process run.
pub fn same_trace(piped: &Samples, trace: &Trace) {
    same_samples(RigService::NAME, &piped.rig, &trace.rig);
    same_samples(SetpointService::NAME, &piped.setpoints, &trace.setpoints);
    same_samples(MarkerService::NAME, &piped.markers, &trace.markers);
    same_samples(StateService::NAME, &piped.states, &trace.states);
    same_samples(CommandService::NAME, &piped.commands, &trace.commands);
    same_samples(AppliedService::NAME, &piped.applied, &trace.applied);
}

fn same_ticks(piped: &[TickRecord], reference: &[TickRecord]) {
    assert_eq!(piped.len(), reference.len(), "number of scored ticks");
    for (k, (p, r)) in piped.iter().zip(reference).enumerate() {
        let fields: [(&str, Vec<u64>, Vec<u64>); 8] = [
            ("t_s", bits(&[p.t_s]), bits(&[r.t_s])),
            ("tip_m", bits(&p.tip_m), bits(&r.tip_m)),
            ("command_pa", bits(&p.command_pa), bits(&r.command_pa)),
            ("desired_m", bits(&p.desired_m), bits(&r.desired_m)),
            (
                "feedforward_pa",
                bits(&p.feedforward_pa),
                bits(&r.feedforward_pa),
            ),
            ("chamber_pa", bits(&p.chamber_pa), bits(&r.chamber_pa)),
            ("q_plant", bits(&p.q_plant), bits(&r.q_plant)),
            ("estimate_m", bits(&p.estimate_m), bits(&r.estimate_m)),
        ];
        for (name, a, b) in fields {
            assert_eq!(
                a, b,
                "tick {k} (t = {} s): {name} differs: pipeline {p:?}\nin process {r:?}",
                r.t_s
            );
        }
        assert_eq!(p.saturated, r.saturated, "tick {k}: saturated");
        assert_eq!(p.contact, r.contact, "tick {k}: contact");
    }
}

/// Lockstep equivalence: every sample of every service (values as bit patterns, sequence
/// numbers, stamps and flags), and the tip trajectory, the pressure commands, the setpoints,
/// the chamber pressures and the plant configuration of every scored tick are those of the
/// in-process run (every value crosses shared memory as the same `f64`, and every time is
/// rebuilt from its tick index as `k * dt`).
#[test]
fn lockstep_pipeline_reproduces_the_in_process_simulation_bit_for_bit() {
    let mut run = Run::new("equiv");
    let (samples, piped) = lockstep_run(&mut run, "reach", &[]);
    assert!(
        run.leftovers()
            .iter()
            .all(|p| !p.starts_with("/dev/shm") || p.to_string_lossy().contains("global_mgmt")),
        "only the global_mgmt file may be left before cleanup: {:?}",
        run.leftovers()
    );
    drop(run);

    let scenario = Scenario::load_named("reach").expect("reach");
    let spec = sim::default_spec(scenario, Sensing::Camera, "default");
    let (reference, trace) = sim::run_traced(&spec, true).expect("in-process run");
    same_ticks(&piped, &reference.ticks);
    same_trace(&samples, &trace);
}

/// The default parameters with four camera frames lost in a row (400-403, from 3.33 s: just
/// after the pre-roll; 42 ms between good frames, beyond the 37.5 ms frame timeout of the
/// 120 Hz camera, within the 50 ms prediction limit), a frame 35 ms late (430, at 3.58 s) and
/// an outage of eight lost frames (450-457, from 3.75 s: 75 ms between good frames), written
/// to `dir`.
fn faulty_camera_params(dir: &Path) -> std::path::PathBuf {
    let mut text =
        std::fs::read_to_string(workspace_root().join("launch/arm.toml")).expect("launch/arm.toml");
    text.push_str(
        "\n[camera.faults]\nlost_frames = [400, 401, 402, 403, 450, 451, 452, 453, 454, 455, 456, \
         457]\nlate_frames = [430]\nlate_by_s = 0.035\n",
    );
    let path = dir.join("faulty-camera.toml");
    std::fs::write(&path, text).expect("write the parameter file");
    path
}

/// Four frames lost in a row (a 42 ms gap, past the 37.5 ms frame timeout at 120 Hz), a frame
/// 35 ms late and an outage (eight frames lost in a row, 75 ms) play out the same in the
/// simulation and through the processes in lockstep: across the short gap the estimator
/// predicts (estimates flagged predicted, no safe command); in the outage,
/// once the gap passes the estimator's 50 ms prediction limit, it flags its estimate stale, the
/// smc sends safe commands, pressure-io holds its last pressures, and the chain recovers with
/// the next good frame; the samples of both runs are equal, flags included.
#[test]
fn a_lost_and_a_late_frame_play_out_the_same_in_simulation_and_processes() {
    let mut run = Run::new("fault-eq");
    let params = faulty_camera_params(&run.dir);
    let extra = [
        "--config".to_string(),
        params.display().to_string(),
        "--duration".to_string(),
        "1".to_string(),
    ];
    let (samples, piped) = lockstep_run(&mut run, "reach", &extra);
    let faulty = Params::load(&params).expect("the faulty parameters");
    drop(run);

    let mut scenario = Scenario::load_named("reach").expect("reach");
    scenario.duration_s = 1.0;
    let mut spec = sim::default_spec(scenario, Sensing::Camera, "default");
    spec.params = faulty;
    let (reference, trace) = sim::run_traced(&spec, true).expect("in-process run");

    // The faults played out: predicted estimates across the short gaps, then stale estimates,
    // safe commands and held pressures in the outage only; and the chain came back.
    let first_fresh = trace
        .states
        .iter()
        .position(|s| !s.is_stale())
        .expect("a fresh estimate");
    let episodes = |flag: u32, flags: &mut dyn Iterator<Item = u32>| {
        let mut n = 0;
        let mut on = false;
        for f in flags {
            let now = f & flag != 0;
            n += usize::from(now && !on);
            on = now;
        }
        n
    };
    let states = &trace.states[first_fresh..];
    let predicted = episodes(
        StateEstimate::FLAG_PREDICTED,
        &mut states.iter().map(|s| s.flags),
    );
    let stale = episodes(
        StateEstimate::FLAG_STALE,
        &mut states.iter().map(|s| s.flags),
    );
    let safe = trace
        .commands
        .iter()
        .filter(|c| c.flags & PressureCommand::FLAG_SAFE != 0)
        .count();
    let safe_episodes = episodes(
        PressureCommand::FLAG_SAFE,
        &mut trace.commands.iter().map(|c| c.flags),
    );
    let held = trace
        .applied
        .iter()
        .filter(|a| a.flags & AppliedPressure::FLAG_SAFE_STATE != 0)
        .count();
    assert!(predicted >= 2, "predicted gaps: {predicted}");
    assert_eq!(stale, 1, "one stale episode: the outage");
    assert_eq!(safe_episodes, 1, "one safe-state episode: the outage");
    assert!(
        safe >= 2 && held == safe,
        "safe commands {safe}, safe pressures {held}"
    );
    let last = trace.commands.last().expect("commands");
    assert_eq!(last.flags & PressureCommand::FLAG_SAFE, 0, "recovered");

    same_ticks(&piped, &reference.ticks);
    same_trace(&samples, &trace);
}
