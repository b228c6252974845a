//! State estimation: from delayed, noisy camera frames to the tip state the controller uses
//! (the estimate `X^`, `X'^` of shared/docs/model.md, section 2.9, in the "camera" sensing
//! condition of the README's "Sensing conditions").
//!
//! - [`tip_filter`]: a Kalman filter of the tip position and velocity with innovation gating,
//!   re-initialisation and latency compensation by prediction to the control tick. Its design
//!   is documented in the module.
//! - [`configuration`]: q^ and q'^ of the controller's model for the tip estimate
//!   (shared/docs/model.md, section 2.9).

pub mod configuration;
pub mod guard;
pub mod stage;
pub mod tip_filter;

pub use stage::Estimator;

pub use tip_filter::{
    InitCause, RejectReason, TipEstimate, TipFilter, TipFilterParams, UpdateOutcome,
};

use nalgebra::Vector3;

/// A tip state estimate valid at a time: the estimator's output, the controller's input.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TipState {
    /// Time the estimate refers to, s.
    pub t_s: f64,
    /// Tip position, m.
    pub position_m: Vector3<f64>,
    /// Tip velocity, m/s.
    pub velocity_m_s: Vector3<f64>,
}

impl TipState {
    /// The estimate extrapolated to time `t` at constant velocity.
    pub fn at(&self, t: f64) -> Vector3<f64> {
        self.position_m + self.velocity_m_s * (t - self.t_s)
    }
}
