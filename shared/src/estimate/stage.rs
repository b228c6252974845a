//! The estimator as a stage: camera frames in, the tip state estimate out (the `estimator`
//! process and the in-process simulation both run this).

use nalgebra::Vector3;

use super::tip_filter::{TipFilter, TipFilterParams, UpdateOutcome};
use crate::control::controller::TipState;

/// The estimator stage: the tip filter and its latest estimate.
#[derive(Debug, Clone)]
pub struct Estimator {
    filter: TipFilter,
    latest: Option<TipState>,
    accepted: u64,
    rejected: u64,
}

impl Estimator {
    /// An estimator with the filter settings `params`.
    pub fn new(params: TipFilterParams) -> Self {
        Self {
            filter: TipFilter::new(params),
            latest: None,
            accepted: 0,
            rejected: 0,
        }
    }

    /// Takes a frame captured at `t_capture` (s) that arrived at `t_now` (s). Returns the
    /// filter's outcome; an accepted frame updates [`Estimator::latest`] to the filtered state
    /// at the capture time.
    pub fn on_frame(
        &mut self,
        t_now: f64,
        t_capture: f64,
        position: Vector3<f64>,
        velocity: Option<Vector3<f64>>,
    ) -> UpdateOutcome {
        let outcome = self.filter.update_at(t_now, t_capture, position, velocity);
        if outcome.is_accepted() {
            self.accepted += 1;
            if let Some(e) = self.filter.predict_at(t_capture) {
                self.latest = Some(TipState {
                    t_s: t_capture,
                    position_m: e.position,
                    velocity_m_s: e.velocity,
                });
            }
        } else {
            self.rejected += 1;
        }
        outcome
    }

    /// The latest estimate (valid at its own time), if any frame was accepted.
    pub fn latest(&self) -> Option<TipState> {
        self.latest
    }

    /// True if the last accepted frame is older than the filter's staleness limit at `t`.
    pub fn is_stale(&self, t: f64) -> bool {
        self.filter.is_stale(t)
    }

    /// Frames accepted and rejected so far.
    pub fn counts(&self) -> (u64, u64) {
        (self.accepted, self.rejected)
    }
}
