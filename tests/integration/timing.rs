//! Timing robustness (issue 14): the watchdogs follow the configured camera rate, so a mocap at
//! 60-240 Hz runs without a safe-state outage, while a camera that really stops still sends the
//! chain to its safe state; the launcher's `--camera-rate`.

use std::process::Command;
use std::time::Duration;

use softarm::config::Params;
use softarm::msg::{AppliedPressure, PressureCommand};
use softarm::node::watchdog::Timeouts;
use softarm::scenario::Scenario;
use softarm::sim::{self, Sensing, Trace};

use crate::harness::{Run, bin_dir};
use crate::launcher::{assert_handed_to_every_stage, launch_to_end, launcher_args};

/// Episodes of the safe state in a run's trace: runs of ticks with a safe command (`FLAG_SAFE`)
/// or safe pressures written (`FLAG_SAFE_STATE`); and the ticks in it.
fn safe_episodes(trace: &Trace) -> (usize, usize) {
    let mut episodes = 0;
    let mut ticks = 0;
    let mut was = false;
    for (c, a) in trace.commands.iter().zip(&trace.applied) {
        let safe = c.flags & PressureCommand::FLAG_SAFE != 0
            || a.flags & AppliedPressure::FLAG_SAFE_STATE != 0;
        if safe {
            ticks += 1;
            if !was {
                episodes += 1;
            }
        }
        was = safe;
    }
    (episodes, ticks)
}

/// The reach run with the camera (and the controller's configured rate) at `rate_hz` and the
/// given frames lost in transport.
fn reach_at(rate_hz: f64, lost_frames: Vec<u64>) -> Trace {
    let sc = Scenario::load_named("reach").expect("reach");
    let mut spec = sim::default_spec(sc, Sensing::Camera, "default");
    let mut params = Params::default_arm();
    params.set_camera_rate(rate_hz);
    params.camera.faults.lost_frames = lost_frames;
    spec.params = params;
    sim::run_traced(&spec, true).expect("the run").1
}

/// The frame timeout is 4.5 frame periods: 75 ms at 60 Hz, 37.5 ms at 120 Hz, 18.75 ms at
/// 240 Hz (the rule of `Timeouts::for_rates`); the smc waits 2 control ticks longer; the
/// command timeout is 10 control ticks.
#[test]
fn watchdog_timeouts_follow_the_camera_rate() {
    for (hz, frame_us) in [(60.0, 75_000), (120.0, 37_500), (240.0, 18_750)] {
        let t = Timeouts::for_rates(hz, 1000.0);
        assert_eq!(t.frame, Duration::from_micros(frame_us), "{hz} Hz");
        assert_eq!(t.state, t.frame + Duration::from_millis(2), "{hz} Hz");
        assert_eq!(t.command, Duration::from_millis(10), "{hz} Hz");
        // Longer than a lost frame's gap (two periods), at every rate.
        assert!(t.frame.as_secs_f64() > 2.0 / hz);
    }
    // A camera as fast as the control loop, and one faster: at least 3 control ticks.
    assert_eq!(
        Timeouts::for_rates(1000.0, 1000.0).frame,
        Duration::from_micros(4_500)
    );
    assert_eq!(
        Timeouts::for_rates(1000.0, 100.0).frame,
        Duration::from_millis(30)
    );
}

/// Issue 14, "Timing robustness": at 60, 120 and 240 Hz a simulated run without faults has no
/// safe-state outage (before, the 12 ms timeouts tripped at every frame of a 60 Hz camera),
/// and neither has one with three frames lost in a row; a camera silent for 200 ms (its frames
/// lost in transport, `[camera.faults]`) sends the chain to its safe state once, and it comes
/// back.
#[test]
fn mocap_rates_run_without_outage_and_a_silent_camera_still_trips() {
    for hz in [60.0, 120.0, 240.0] {
        let (episodes, ticks) = safe_episodes(&reach_at(hz, Vec::new()));
        assert_eq!((episodes, ticks), (0, 0), "{hz} Hz without faults");
        // Three frames lost in a row 4 s into the run (1 s after the pre-roll).
        let first = (4.0 * hz) as u64;
        let (episodes, _) = safe_episodes(&reach_at(hz, (first..first + 3).collect()));
        assert_eq!(episodes, 0, "{hz} Hz with three frames lost in a row");
        // 200 ms of silence.
        let n = (0.2 * hz).round() as u64;
        let trace = reach_at(hz, (first..first + n).collect());
        let (episodes, ticks) = safe_episodes(&trace);
        assert_eq!(episodes, 1, "{hz} Hz with the camera silent for 200 ms");
        // In the safe state from the later of the frame timeout and the estimator's 50 ms
        // prediction limit after the last good frame until the next good frame: about
        // 200 ms + one period - that.
        let outage_after = Timeouts::for_rates(hz, 1000.0)
            .frame
            .max(softarm::node::estimator::MAX_PREDICTION);
        let expected_ms = 200.0 + 1e3 / hz - outage_after.as_secs_f64() * 1e3;
        assert!(
            (ticks as f64 - expected_ms).abs() <= 3.0,
            "{hz} Hz: {ticks} safe ticks, expected about {expected_ms:.1}"
        );
        let last = trace.commands.last().expect("commands");
        assert_eq!(
            last.flags & PressureCommand::FLAG_SAFE,
            0,
            "{hz} Hz: recovered"
        );
    }
}

/// `--camera-rate` is handed to every stage; out of 1..=1000 Hz it is refused with the range,
/// before anything starts.
#[test]
fn launcher_camera_rate_is_handed_on_and_validated() {
    let mut run = Run::new("crate");
    let log = run.dir.join("never.log");
    let a = launcher_args(&run, &log, &["--camera-rate", "60", "--dry-run"]);
    let out = launch_to_end(&mut run, &a);
    assert_handed_to_every_stage(&out, "--camera-rate 60");
    for bad in ["0", "1001", "fast"] {
        let out = Command::new(bin_dir().join("softarm-launch"))
            .args(["--camera-rate", bad, "--dry-run"])
            .output()
            .expect("running softarm-launch");
        assert!(!out.status.success(), "--camera-rate {bad} was accepted");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            err.contains("--camera-rate") && !err.contains("panicked"),
            "--camera-rate {bad}: {err}"
        );
    }
    let out = Command::new(bin_dir().join("softarm-launch"))
        .args(["--camera-rate", "1001", "--dry-run"])
        .output()
        .expect("running softarm-launch");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("within 1..=1000 Hz"), "{err}");
}
