//! The launcher's restart and stop policy.
//!
//! Real time: every stage that exits before the end of the run (crashed, killed, or ended on
//! its own) is restarted, at most [`MAX_RESTARTS`] times per stage; a recovered crash is
//! reported but is no failure of the run. The recorder restarts with `--append`, continuing
//! its log after the last complete record. Lockstep: nothing is restarted (the run is
//! deterministic; a lost stage means a lost tick), and any failure ends the run.
//!
//! Stop: the control chain first (camera, estimator, smc, feedforward), so that pressure-io
//! sees the commands stop and writes its safe pressures; then pressure-io, then rig-sim, and
//! the recorder last, so that it records the safe pressures and every last sample.

use softarm::pipeline::Stage;

/// How often a stage is restarted at most.
pub const MAX_RESTARTS: u32 = 3;

/// The stages stopped first, in order (`Stage::stops_first`).
pub fn stop_first() -> impl Iterator<Item = &'static str> {
    Stage::STOP_ORDER
        .into_iter()
        .filter(|s| s.stops_first())
        .map(Stage::name)
}

/// The stages stopped after a pause, in order (the recorder last).
pub fn stop_last() -> impl Iterator<Item = &'static str> {
    Stage::STOP_ORDER
        .into_iter()
        .filter(|s| !s.stops_first())
        .map(Stage::name)
}

/// Whether stage `name` is restarted when it exits early.
pub fn restartable(_name: &str, lockstep: bool) -> bool {
    !lockstep
}

/// The arguments of a restart of stage `name` first started with `args`.
pub fn restart_args(name: &str, args: &[String]) -> Vec<String> {
    let mut a = args.to_vec();
    if name == Stage::Recorder.name() && !a.iter().any(|x| x == "--append") {
        a.push("--append".into());
    }
    a
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_recorder_appends_after_a_restart() {
        let args = vec!["--log".to_string(), "x.log".to_string()];
        assert_eq!(
            restart_args("recorder", &args).last().map(String::as_str),
            Some("--append")
        );
        assert_eq!(
            restart_args("recorder", &restart_args("recorder", &args)).len(),
            3
        );
        assert_eq!(restart_args("smc", &args), args);
    }

    #[test]
    fn the_recorder_stops_last_and_pressure_io_after_the_control_chain() {
        assert_eq!(stop_last().last(), Some("recorder"));
        assert_eq!(stop_last().next(), Some("pressure-io"));
        assert_eq!(
            stop_first().collect::<Vec<_>>(),
            ["camera", "estimator", "smc", "feedforward"]
        );
        assert!(restartable("pressure-io", false));
        assert!(!restartable("camera", true));
    }
}
