//! The frame watchdog of the estimator (real time; see `softarm::pipeline::watchdog`): a
//! WaitSet deadline on `softarm/marker`. The watchdog is fed only by frames that pass the
//! marker guard (`softarm::estimate::guard`) and the filter, so silence, a frozen camera and a
//! stream of broken frames all end the same way: after the timeout the estimator publishes
//! its last estimate flagged stale (not extrapolated), once per missed deadline and with
//! every further marker, until a good frame arrives.

use softarm::msg::MarkerSample;
use softarm::pipeline;
use softarm::services::{MarkerService, Receiver};

/// Runs the real-time loop: `on_input(Some(m))` for every marker, `on_input(None)` when the
/// deadline passed without one; until a signal or an error.
pub fn run_realtime(
    markers: &Receiver<MarkerService>,
    timeout: std::time::Duration,
    mut on_input: impl FnMut(Option<MarkerSample>) -> pipeline::Result<bool>,
) -> pipeline::Result<()> {
    let waitset = pipeline::waitset()?;
    let guard = waitset
        .attach_deadline(markers.listener(), timeout)
        .map_err(pipeline::attach_error("softarm/marker"))?;
    pipeline::run_waitset(&waitset, |id| {
        if id.has_event_from(&guard) {
            markers.drain_notifications()?;
            while let Some(m) = markers.try_receive()? {
                on_input(Some(m))?;
            }
        } else if id.has_missed_deadline(&guard) {
            on_input(None)?;
        }
        Ok(true)
    })
}
