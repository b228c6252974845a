//! The estimator as a node: marker samples in, tip state estimates out.
//!
//! Every marker passes the guard first ([`crate::estimate::guard`]: non-finite values,
//! positions outside the workspace, stamps from the future or too old, repeated or reordered
//! frames and, in real time, a frozen camera are refused and counted), then the tip filter
//! ([`crate::estimate::Estimator`]). The frame watchdog is fed only by frames that pass both,
//! so silence, a frozen camera and a stream of broken frames end the same way: after the
//! timeout the estimate is predicted across the gap (published flagged predicted: the last
//! accepted state, which the controller extrapolates at its velocity), for at most
//! [`MAX_PREDICTION`] after the last good frame; after that it is published flagged stale (its
//! last value, not extrapolated) until a good frame arrives, and the smc goes to its safe
//! state. A late or lost frame thus never sends the chain to its safe state; an outage does. Before the first accepted frame the node publishes the start pose's tip
//! at rest, flagged stale.
//!
//! When it publishes: in lockstep once per tick, on the sample flagged "tick complete"; in
//! real time on every marker sample and at each missed frame deadline while tripped.
//!
//! q^ is projected after the tip estimate is published (off the critical path): the q and qd
//! of an estimate are those of the frame before. In lockstep the node projects right after
//! publishing; in real time the driver calls [`EstimatorNode::on_quiet`] once the smc and
//! pressure-io are done with the frame.

use std::time::Duration;

use super::watchdog::Watchdog;
use crate::config::Params;
use crate::control::ControlConfig;
use crate::control::controller::TipState;
use crate::estimate::Estimator;
use crate::estimate::guard::{MarkerFault, MarkerGuard};
use crate::msg::{CONTROLLER_COORDS, MarkerSample, StateEstimate, service_names};
use crate::time::Clock;

/// A short frame timeout, 12 ms, for the node's own tests. A run takes its frame timeout from
/// its configured camera rate ([`crate::node::watchdog::Timeouts::for_rates`]: 37.5 ms at
/// 120 Hz), in the simulation and in the processes alike.
pub const DEFAULT_FRAME_TIMEOUT: Duration = Duration::from_millis(12);

/// How long after the last good frame the estimator predicts across a gap of frames before it
/// flags the estimate stale: 50 ms, six frames at 120 Hz and three at 60 Hz. Over 50 ms a tip
/// moving at 0.2 m/s with a velocity error of 0.02 m/s drifts 1 mm from the constant-velocity
/// prediction; longer gaps are outages (shared/docs/model.md, section 2.9). The prediction
/// starts when the frame watchdog trips (4.5 frame periods: 37.5 ms at 120 Hz,
/// [`crate::node::watchdog::Timeouts::for_rates`]); below 90 Hz that is after 50 ms, and the
/// estimate goes from fresh to stale at the timeout.
pub const MAX_PREDICTION: Duration = Duration::from_millis(50);

/// How long after a frame a real-time driver waits before the deferred work
/// ([`EstimatorNode::on_quiet`]): by then the smc and pressure-io, woken by the estimate on
/// the same core, are done with the frame (the critical path takes about 0.1 ms).
pub const QUIET: Duration = Duration::from_millis(1);

/// The estimator node (see the module docs).
#[derive(Debug, Clone)]
pub struct EstimatorNode {
    estimator: Estimator,
    guard: MarkerGuard,
    dog: Watchdog,
    start: TipState,
    clock: Clock,
    /// The last accepted frame and the time it was received, for the trace stamps.
    fused: Option<(MarkerSample, u64)>,
    rejected: bool,
    seq: u64,
}

impl EstimatorNode {
    /// The estimator of `params` with the tip filter of `control`, holding `start` before the
    /// first frame, its watchdog tripping after `frame_timeout` without a good frame.
    pub fn new(
        params: &Params,
        control: &ControlConfig,
        start: TipState,
        frame_timeout: Duration,
        clock: Clock,
    ) -> Self {
        // Frozen-camera detection in real time only: a noise-free simulated camera repeats
        // values.
        let guard = MarkerGuard::for_arm(
            params.arm.sections,
            params.arm.section_natural_length_m,
            control.tip_filter.stale_after_s,
            (!clock.is_lockstep()).then_some(3),
        );
        Self {
            estimator: Estimator::with_configuration(control.tip_filter.clone(), params)
                .deferring_configuration(),
            guard,
            dog: Watchdog::new(
                service_names::MARKER,
                frame_timeout.max(Duration::from_millis(1)),
            ),
            start,
            clock,
            fused: None,
            rejected: false,
            seq: 0,
        }
    }

    /// The frame timeout (the deadline a real-time driver attaches to the marker listener).
    pub fn timeout(&self) -> Duration {
        self.dog.timeout()
    }

    /// Takes marker sample `m` received at `now_ns`; returns the estimate to publish, if one
    /// is due (see the module docs).
    pub fn on_marker(&mut self, m: &MarkerSample, now_ns: u64) -> Option<StateEstimate> {
        let checked = m.is_valid().then(|| self.guard.check(m, now_ns));
        if let Some(Err(fault)) = checked
            && self.guard.count(fault) == 1
        {
            tracing::warn!(
                fault = fault.name(),
                "marker refused (further ones are counted)"
            );
        }
        if let Some(Ok(())) = checked {
            let outcome = self.estimator.on_frame(
                self.clock.secs(now_ns),
                self.clock.secs(m.t_capture_ns),
                m.position(),
                m.velocity(),
            );
            self.rejected = !outcome.is_accepted();
            if outcome.is_accepted() {
                self.fused = Some((*m, now_ns));
                self.dog.feed(now_ns);
            }
        }
        let lockstep = self.clock.is_lockstep();
        if lockstep && !m.completes_tick() {
            return None;
        }
        let silent = self.dog.check(now_ns);
        let estimate = self.estimate(now_ns, silent);
        if lockstep {
            self.estimator.update_configuration();
        }
        Some(estimate)
    }

    /// The frame deadline passed at `now_ns` without a marker (real time): the stale estimate
    /// if the watchdog is armed.
    pub fn on_deadline(&mut self, now_ns: u64) -> Option<StateEstimate> {
        self.dog
            .deadline_missed(now_ns)
            .then(|| self.estimate(now_ns, true))
    }

    /// The deferred work once the frame has passed down the critical path: q^ and q'^ follow
    /// the latest accepted frame.
    pub fn on_quiet(&mut self) {
        self.estimator.update_configuration();
    }

    /// The estimate at `now_ns` (stale if `silent`), numbered and stamped.
    fn estimate(&mut self, now_ns: u64, silent: bool) -> StateEstimate {
        let t_now = self.clock.secs(now_ns);
        let latest = self.estimator.latest();
        let tip = latest.unwrap_or(self.start);
        let mut flags = 0;
        // A gap of frames no longer than MAX_PREDICTION after the last good one: predicted.
        let gap_ns = self
            .fused
            .map_or(u64::MAX, |(_, received)| now_ns.saturating_sub(received));
        let predictable = gap_ns <= MAX_PREDICTION.as_nanos() as u64;
        if latest.is_none() || self.estimator.is_stale(t_now) || (silent && !predictable) {
            flags |= StateEstimate::FLAG_STALE;
        } else if silent {
            flags |= StateEstimate::FLAG_PREDICTED;
        }
        if self.rejected {
            flags |= StateEstimate::FLAG_REJECTED;
        }
        if !self.estimator.configuration_projected() {
            flags |= StateEstimate::FLAG_FXG;
        }
        let (q, qd) = self.configuration_arrays();
        let (frame, frame_received_ns) = self.fused.unwrap_or_default();
        let s = StateEstimate {
            seq: self.seq,
            t_ns: now_ns,
            frame_seq: frame.frame_seq,
            t_capture_ns: frame.t_capture_ns,
            t_camera_publish_ns: frame.t_ns,
            t_estimator_receive_ns: frame_received_ns,
            t_estimator_publish_ns: now_ns,
            t_state_ns: self.clock.ns(tip.t_s),
            tip_position_m: [tip.position_m.x, tip.position_m.y, tip.position_m.z],
            tip_velocity_m_s: [tip.velocity_m_s.x, tip.velocity_m_s.y, tip.velocity_m_s.z],
            q,
            qd,
            innovation_m: self.estimator.innovation_m(),
            flags,
            ..StateEstimate::default()
        };
        self.seq += 1;
        s
    }

    /// q^ and q'^ as the sample's arrays (zero without a configuration estimate).
    fn configuration_arrays(&self) -> ([f64; CONTROLLER_COORDS], [f64; CONTROLLER_COORDS]) {
        let mut q = [0.0; CONTROLLER_COORDS];
        let mut qd = [0.0; CONTROLLER_COORDS];
        if let Some((cq, cqd)) = self.estimator.configuration() {
            for (d, s) in q.iter_mut().zip(cq.iter()) {
                *d = *s;
            }
            for (d, s) in qd.iter_mut().zip(cqd.iter()) {
                *d = *s;
            }
        }
        (q, qd)
    }

    /// Logs the node's counters (at stop).
    pub fn log_summary(&self) {
        let (accepted, rejected) = self.estimator.counts();
        let refused: Vec<_> = MarkerFault::ALL
            .iter()
            .zip(self.guard.counts())
            .filter(|(_, n)| *n > 0)
            .map(|(f, n)| format!("{}: {n}", f.name()))
            .collect();
        tracing::info!(
            accepted,
            rejected,
            refused = ?refused,
            camera_restarts = self.guard.camera_restarts(),
            watchdog_events = self.dog.events(),
            published = self.seq,
            "estimator stopped"
        );
    }

    /// Frame watchdog events so far.
    pub fn watchdog_events(&self) -> u64 {
        self.dog.events()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::time::TickPlan;
    use nalgebra::Vector3;

    const MS: u64 = 1_000_000;

    fn node() -> EstimatorNode {
        let params = Params::default_arm();
        let control = ControlConfig::default_control();
        let start = TipState {
            t_s: 0.0,
            position_m: Vector3::new(0.0, 0.0, 0.56),
            velocity_m_s: Vector3::zeros(),
        };
        let clock = Clock::Lockstep(TickPlan::new(1000.0, 1.0));
        EstimatorNode::new(&params, &control, start, DEFAULT_FRAME_TIMEOUT, clock)
    }

    fn frame(seq: u64, t_ms: u64) -> MarkerSample {
        let mut m = MarkerSample::new(seq, t_ms * MS, seq, (t_ms - 8) * MS, [0.0, 0.0, 0.56]);
        m.flags |= MarkerSample::FLAG_TICK_COMPLETE;
        m
    }

    /// In simulated time too: the start pose is published stale before the first frame, fresh
    /// estimates follow good frames, a gap beyond the frame timeout is predicted across (flagged
    /// predicted, not stale) up to MAX_PREDICTION, and a longer one flags the estimate stale
    /// until the next good frame.
    #[test]
    fn a_gap_beyond_the_frame_timeout_flags_the_estimate_stale() {
        let mut n = node();
        let s = n
            .on_marker(&MarkerSample::no_frame(0, 0), 0)
            .expect("one per tick");
        assert!(s.is_stale(), "the start pose before the first frame");
        let mut seq = 0;
        for t in (10..=60).step_by(8) {
            seq += 1;
            let s = n.on_marker(&frame(seq, t), t * MS).expect("estimate");
            assert!(!s.is_stale(), "frame at {t} ms");
        }
        // No frame for 13 ms after the last at 58 ms: predicted across the gap, usable.
        let s = n
            .on_marker(&MarkerSample::no_frame(99, 71 * MS), 71 * MS)
            .expect("estimate");
        assert!(!s.is_stale() && s.is_predicted(), "{:#b}", s.flags);
        assert_eq!(n.watchdog_events(), 1);
        // Up to 50 ms after the last good frame: still predicted; 51 ms: stale.
        let s = n
            .on_marker(&MarkerSample::no_frame(100, 108 * MS), 108 * MS)
            .expect("estimate");
        assert!(!s.is_stale() && s.is_predicted(), "{:#b}", s.flags);
        let s = n
            .on_marker(&MarkerSample::no_frame(101, 109 * MS), 109 * MS)
            .expect("estimate");
        assert!(s.is_stale() && !s.is_predicted(), "{:#b}", s.flags);
        let s = n
            .on_marker(&frame(seq + 1, 110), 110 * MS)
            .expect("estimate");
        assert!(
            !s.is_stale() && !s.is_predicted(),
            "recovered with the next good frame"
        );
    }
}
