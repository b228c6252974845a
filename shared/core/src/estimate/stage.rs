//! The estimator as a stage: camera frames in, the tip state estimate and the configuration
//! estimate out (the `estimator` process and the in-process simulation both run this).
//!
//! Per frame: the tip filter fuses it (gating, re-initialisation: [`super::tip_filter`]); on
//! an accepted frame the estimate at its capture time becomes the latest, and q^, q'^ of the
//! controller's model follow it ([`super::configuration`]).

use nalgebra::{DVector, Vector3};

use super::TipState;
use super::configuration::ConfigurationEstimate;
use super::tip_filter::{TipFilter, TipFilterParams, UpdateOutcome};
use crate::config::Params;

/// The estimator stage: the tip filter, the configuration estimate and the latest estimate.
#[derive(Debug, Clone)]
pub struct Estimator {
    filter: TipFilter,
    latest: Option<TipState>,
    accepted: u64,
    rejected: u64,
    configuration: Option<ConfigurationEstimate>,
    /// Whether q^ follows an accepted frame only on [`Estimator::update_configuration`].
    defer_configuration: bool,
    /// Whether an accepted frame is waiting for its q^ update (deferred mode).
    configuration_due: bool,
    innovation_m: f64,
}

impl Estimator {
    /// An estimator with the filter settings `params` only (no configuration estimate).
    pub fn new(params: TipFilterParams) -> Self {
        Self {
            filter: TipFilter::new(params),
            latest: None,
            accepted: 0,
            rejected: 0,
            configuration: None,
            defer_configuration: false,
            configuration_due: false,
            innovation_m: 0.0,
        }
    }

    /// An estimator that also estimates q^ and q'^ of the controller's model of `params`.
    pub fn with_configuration(tip_filter: TipFilterParams, params: &Params) -> Self {
        Self {
            configuration: Some(ConfigurationEstimate::new(params)),
            ..Self::new(tip_filter)
        }
    }

    /// Takes a frame captured at `t_capture` (s) that arrived at `t_now` (s). Returns the
    /// filter's outcome; an accepted frame updates [`Estimator::latest`] to the filtered state
    /// at the capture time (and q^, q'^ to it).
    pub fn on_frame(
        &mut self,
        t_now: f64,
        t_capture: f64,
        position: Vector3<f64>,
        velocity: Option<Vector3<f64>>,
    ) -> UpdateOutcome {
        if let Some(prior) = self.filter.predict_at(t_capture)
            && position.iter().all(|v| v.is_finite())
        {
            self.innovation_m = (position - prior.position).norm();
        }
        let outcome = self.filter.update_at(t_now, t_capture, position, velocity);
        if outcome.is_accepted() {
            self.accepted += 1;
            if let Some(e) = self.filter.predict_at(t_capture) {
                self.latest = Some(TipState {
                    t_s: t_capture,
                    position_m: e.position,
                    velocity_m_s: e.velocity,
                });
                self.configuration_due = true;
                if !self.defer_configuration {
                    self.update_configuration();
                }
            }
        } else {
            self.rejected += 1;
        }
        outcome
    }

    /// The same estimator, with q^ and q'^ updated only when [`Estimator::update_configuration`]
    /// is called: the `estimator` process publishes the tip estimate first and projects q^
    /// after, off the critical path (the f_xg projection costs tens of microseconds, the tip
    /// filter well under one).
    pub fn deferring_configuration(mut self) -> Self {
        self.defer_configuration = true;
        self
    }

    /// Brings q^ and q'^ to the latest accepted frame (nothing if they are there already, or
    /// without a configuration estimate).
    pub fn update_configuration(&mut self) {
        if !self.configuration_due {
            return;
        }
        self.configuration_due = false;
        if let (Some(c), Some(e)) = (&mut self.configuration, self.latest) {
            c.update(&e.position_m, &e.velocity_m_s);
        }
    }

    /// The latest estimate (valid at its own time), if any frame was accepted.
    pub fn latest(&self) -> Option<TipState> {
        self.latest
    }

    /// q^ and q'^ of the controller's model for the latest estimate (the straight start pose
    /// at rest before any frame); `None` for an estimator without them.
    pub fn configuration(&self) -> Option<(&DVector<f64>, &DVector<f64>)> {
        self.configuration.as_ref().map(|c| (c.q(), c.qd()))
    }

    /// False if the last projection of q^ onto the estimate failed (q^ is then the previous
    /// one).
    pub fn configuration_projected(&self) -> bool {
        self.configuration
            .as_ref()
            .is_none_or(ConfigurationEstimate::projected)
    }

    /// Norm of the last usable frame's innovation (its position minus the filter's prediction
    /// at its capture time, gated frames included), m; 0 before the second frame.
    pub fn innovation_m(&self) -> f64 {
        self.innovation_m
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::kinematics::tip_position;

    /// The estimator fills q^ (its model tip on the estimate), q'^ and the innovation.
    #[test]
    fn estimator_fills_configuration_and_innovation() {
        let params = Params::default_arm();
        let mut e = Estimator::with_configuration(TipFilterParams::default(), &params);
        assert_eq!(e.innovation_m(), 0.0);
        for k in 0..30 {
            let t = k as f64 / 120.0;
            let x = Vector3::new(0.1 * t, 0.0, 0.56);
            assert!(e.on_frame(t + 0.008, t, x, None).is_accepted());
        }
        let latest = e.latest().expect("estimate");
        let (q, qd) = e.configuration().expect("configuration");
        assert!((tip_position(q) - latest.position_m).norm() < 1e-9);
        assert!(qd.norm() > 0.0 && e.configuration_projected());
        // A frame 3 mm off the track: the innovation reports it.
        let t = 30.0 / 120.0;
        e.on_frame(t + 0.008, t, Vector3::new(0.1 * t + 0.003, 0.0, 0.56), None);
        assert!(
            (e.innovation_m() - 0.003).abs() < 5e-4,
            "{}",
            e.innovation_m()
        );
    }

    /// Deferred q^ (the estimator process): q^ stays that of the frame before until
    /// updated, then equals the immediate estimator's bit for bit.
    #[test]
    fn deferred_configuration_equals_the_immediate_one_once_updated() {
        let params = Params::default_arm();
        let mut now = Estimator::with_configuration(TipFilterParams::default(), &params);
        let mut later = Estimator::with_configuration(TipFilterParams::default(), &params)
            .deferring_configuration();
        let q_of = |e: &Estimator| e.configuration().map(|(q, qd)| (q.clone(), qd.clone()));
        for k in 0..10 {
            let t = k as f64 / 120.0;
            let x = Vector3::new(0.05 * t, 0.0, 0.56);
            let before = q_of(&later);
            now.on_frame(t + 0.008, t, x, None);
            later.on_frame(t + 0.008, t, x, None);
            assert_eq!(
                q_of(&later),
                before,
                "frame {k}: q^ moved before the update"
            );
            later.update_configuration();
            assert_eq!(q_of(&later), q_of(&now), "frame {k}");
        }
    }
}
