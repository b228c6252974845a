//! The frame watchdog of the estimator (real time; see `softarm::pipeline::watchdog`): a
//! WaitSet deadline on `softarm/marker`. The watchdog is fed only by frames that pass the
//! marker guard (`softarm::estimate::guard`) and the filter, so silence, a frozen camera and a
//! stream of broken frames all end the same way: after the timeout the estimator publishes
//! its last estimate flagged stale (not extrapolated), once per missed deadline and with
//! every further marker, until a good frame arrives.

use std::time::Duration;

use softarm::msg::MarkerSample;
use softarm::pipeline;
use softarm::services::{MarkerService, Receiver};

/// What the real-time loop hands the estimator.
#[derive(Debug, Clone, Copy)]
pub enum Input {
    /// A marker sample.
    Frame(MarkerSample),
    /// The frame deadline passed without one.
    Silence,
    /// [`QUIET`] passed since the last frame: time for the deferred work (q^).
    Quiet,
}

/// How long after a frame the estimator waits before the deferred work: by then the smc and
/// pressure-io, woken by its estimate on the same core, are done with the frame (the critical
/// path takes about 0.1 ms; frames come every 8.3 ms).
pub const QUIET: Duration = Duration::from_millis(1);

/// Runs the real-time loop: `on_input(Frame(m))` for every marker, `Silence` when the deadline
/// passed without one, `Quiet` once [`QUIET`] after a wake-up; until a signal or an error.
pub fn run_realtime(
    markers: &Receiver<MarkerService>,
    timeout: Duration,
    mut on_input: impl FnMut(Input) -> pipeline::Result<bool>,
) -> pipeline::Result<()> {
    let waitset = pipeline::waitset()?;
    let guard = waitset
        .attach_deadline(markers.listener(), timeout)
        .map_err(pipeline::attach_error("softarm/marker"))?;
    pipeline::run_waitset_quiet(&waitset, Some(QUIET), |id| {
        let Some(id) = id else {
            on_input(Input::Quiet)?;
            return Ok(true);
        };
        if id.has_event_from(&guard) {
            markers.drain_notifications()?;
            while let Some(m) = markers.try_receive()? {
                on_input(Input::Frame(m))?;
            }
        } else if id.has_missed_deadline(&guard) {
            on_input(Input::Silence)?;
        }
        Ok(true)
    })
}
