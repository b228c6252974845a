//! Kalman filter of the tip position and velocity from camera frames, with innovation gating
//! and latency compensation by prediction to the control tick.
//!
//! # State and model
//!
//! The state is the tip position `p` and velocity `v` in the base frame {0} (m, m/s), under a
//! constant-velocity model driven by white acceleration noise of power spectral density `q`
//! ([`TipFilterParams::acceleration_noise_m2_s3`], m^2/s^3) and by an optional known
//! acceleration input `a` (m/s^2, see below). Over a horizon `h`, per axis:
//!
//! ```text
//! [p]    [1 h] [p]   [h^2/2]            [h^3/3  h^2/2]
//! [v] <- [0 1] [v] + [  h  ] a,    Q = q [h^2/2    h  ]
//! ```
//!
//! A constant-velocity model was chosen over constant acceleration: the arm's accelerations
//! change quickly (its modes, the pressure loop), so a third state would mostly carry noise,
//! and a model-based estimate of the acceleration can enter as the input instead.
//!
//! `q` sets the trade between smoothing and lag. Its default, 0.02 m^2/s^3, was chosen on
//! simulated runs of the default camera with a 1 kHz tick (the tests of this module), RMS
//! position error of the prediction at the tick (3-D, mm; one seed, others differ by a few
//! 0.01 mm), against 0.87 mm for a raw frame:
//!
//! | track | `q` = 0.01 | 0.02 | 0.05 | 0.2 | last frame |
//! |---|---|---|---|---|---|
//! | constant velocity, 0.12 m/s | 0.65 | 0.73 | 0.86 | 1.12 | 1.61 |
//! | quintic legs, 0.16 m in 2 s | 0.66 | 0.74 | 0.87 | 1.12 | 1.47 |
//! | 5 mm at 3 Hz (1.8 m/s^2) | 1.13 | 1.02 | 1.00 | 1.17 | 1.17 |
//!
//! Below 0.02 the filter lags an oscillating or pushed tip and the gate starts to reject good
//! frames; above it the velocity noise, amplified over the 8 to 16 ms prediction, dominates. On a
//! track known to be smooth a much smaller `q` does better (1e-4: 0.33 mm on the constant
//! velocity track).
//!
//! The three axes have the same model and the same noises, and every update measures all
//! three, so the 6x6 covariance is `P (x) I_3` with one 2x2 per-axis covariance `P`: the filter
//! keeps that `P` and updates the three axes with the same gain. Covariance updates use the
//! Joseph form, so `P` stays symmetric positive definite.
//!
//! # Measurements
//!
//! A frame gives the position `z` with noise `sigma` per axis
//! ([`TipFilterParams::measurement_noise_m`]) and optionally a velocity. The velocity is fused
//! only if [`TipFilterParams::use_velocity`] is set, with noise
//! [`TipFilterParams::velocity_noise_m_per_s`]. It is off by default: the simulated camera's
//! velocity is a finite difference of its own noisy positions, correlated with them and
//! carrying no information beyond them; fusing it as independent would make the filter
//! overconfident. Switch it on only for an independent velocity measurement.
//!
//! # Gating and recovery
//!
//! A frame is rejected, and leaves the state untouched, if
//!
//! - its time or position is not finite, or a coordinate exceeds 1e6 m ([`RejectReason::NonFinite`]);
//!   a non-finite or absurd velocity alone only drops the velocity;
//! - its capture time is not after the last accepted frame ([`RejectReason::OutOfOrder`]);
//! - it is older than [`TipFilterParams::stale_after_s`] when it arrives, if the arrival time is
//!   given ([`TipFilter::update_at`], [`RejectReason::Stale`]);
//! - the squared Mahalanobis distance `d^2 = |z - p^|^2 / (P_pp + sigma^2)` of its position
//!   innovation exceeds [`TipFilterParams::gate_chi2`], a chi-square quantile with 3 degrees of
//!   freedom (default 16.27: a consistent filter rejects 0.1 % of good frames)
//!   ([`RejectReason::Gated`]). A fused velocity is gated the same way on its own; a velocity
//!   that fails its gate is dropped and the position is still used (a position outlier spoils
//!   the finite-difference velocity of the next frame too).
//!
//! So that a real jump of the tip (a knock, a marker re-detected elsewhere) is not rejected
//! forever, a frame that fails the gate re-initialises the filter instead of being rejected
//! ([`InitCause::AfterRejections`]; one that passes is fused as usual) once
//! [`TipFilterParams::reinit_after_rejections`] frames in a row were gated before it (`N`), or
//! once at least one was and the last accepted frame is [`TipFilterParams::reinit_after_s`] or
//! more older than it: the estimate is back on the new track within about the measurement
//! noise at the `min(N, M) + 1`-th frame after the jump, `M` the frames that make up
//! `reinit_after_s` (by default 4 frames, 33 ms, at 120 Hz; 2 frames, 33 ms, at 60 Hz; 6 frames,
//! 25 ms, at 240 Hz), and its velocity settles over the next few frames. The time bound keeps a
//! slow camera's recovery inside the estimator's prediction across gaps (50 ms,
//! `node::estimator::MAX_PREDICTION`): with the count alone a 60-95 Hz camera re-initialised
//! only after 53-83 ms, the estimate went stale first and the chain fell into its safe state
//! (shared/docs/model.md, section 9.8). Non-finite, out-of-order and stale frames neither count towards
//! `N` nor reset the count; an accepted frame resets it. A frame that comes more than
//! `stale_after_s` after the last accepted one re-initialises too ([`InitCause::AfterGap`]):
//! after such a gap the prediction is too uncertain to gate against. Re-initialisation sets the
//! position to the frame's, the velocity to the frame's fused velocity or zero, and the
//! covariance to `diag(sigma^2, sigma_v0^2)` with `sigma_v0` =
//! [`TipFilterParams::initial_velocity_std_m_per_s`] (or the velocity noise).
//!
//! # Latency compensation
//!
//! A frame shows the tip at its capture time, `delay` (8 ms) before it arrives, and the
//! control tick comes later still. The filter state lives at the last accepted capture time;
//! [`TipFilter::predict_at`] predicts it to the tick time with the model above (including the
//! acceleration input), which is the latency compensation: on a constant-velocity track the
//! prediction has no lag, where the last frame lags by `v (t - t_capture)`.
//! [`TipEstimate::age_s`] reports how far it predicted; [`TipFilter::is_stale`] says when the
//! last accepted frame is older than `stale_after_s`, and the controller should then not
//! trust the estimate (the prediction keeps extrapolating).
//!
//! # Acceleration input
//!
//! [`TipFilter::set_acceleration_input`] gives the filter a known tip acceleration (m/s^2 in
//! {0}), for example the controller's model prediction `X'' = J q'' + J' q'` from the
//! commanded pressures. It is held until replaced or cleared and enters every later
//! prediction: from the last accepted frame to a new frame's capture time in
//! [`TipFilter::update`], and to the tick time in [`TipFilter::predict_at`]. It is applied over
//! the whole of such an interval, even if it was set partway through it. The process noise
//! still covers what the input misses; with a good input `q` can be lowered.
//!
//! ```
//! # use nalgebra::Vector3;
//! # use softarm_core::estimate::{TipFilter, TipFilterParams, UpdateOutcome};
//! let mut filter = TipFilter::new(TipFilterParams::default());
//! for k in 0..60 {
//!     let t = k as f64 / 120.0;
//!     let outcome = filter.update(t, Vector3::new(0.1 * t, 0.0, 0.56), None);
//!     assert!(outcome.is_accepted());
//! }
//! // Frame captured at 0.4917 s, tick at 0.5 + 8 ms: predicted 16 ms ahead.
//! let estimate = filter.predict_at(0.508).expect("initialised");
//! assert!((estimate.position.x - 0.0508).abs() < 1e-4);
//! assert!(!filter.is_stale(0.508));
//! ```

use nalgebra::{Matrix2, Matrix2x3, RowVector2, Vector2, Vector3};
use serde::{Deserialize, Serialize};

use crate::config::{RangeResult, Validator};

/// Largest magnitude of a position (m), velocity (m/s) or acceleration (m/s^2) coordinate the
/// filter takes as data; larger values are treated like non-finite ones.
pub const MAX_ABS_COORDINATE: f64 = 1e6;

/// Longest prediction horizon, s: a prediction further ahead is made over this horizon (it
/// bounds the numbers, not a useful extrapolation; see [`TipFilter::is_stale`]).
pub const MAX_HORIZON_S: f64 = 1e3;

/// Tuning of the [`TipFilter`], read from a `[tip_filter]` table (any key may be left out and
/// takes its default; unknown keys are refused). The defaults suit the default camera: 120 Hz,
/// 0.5 mm noise per axis, 8 ms delay.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TipFilterParams {
    /// Standard deviation `sigma` of a position measurement per axis, m (0.5e-3: the camera's
    /// noise).
    pub measurement_noise_m: f64,
    /// Power spectral density `q` of the white acceleration noise per axis, m^2/s^3 (0.02: the
    /// velocity wanders by `sqrt(q T)` = 13 mm/s per 120 Hz frame; see the module docs).
    pub acceleration_noise_m2_s3: f64,
    /// Standard deviation of the velocity when the filter (re-)initialises without a velocity
    /// measurement, m/s (0.5: above the arm's top speed).
    pub initial_velocity_std_m_per_s: f64,
    /// Fuse the frames' velocities (false: the simulated camera's velocity is a finite
    /// difference of its positions; see the module docs).
    pub use_velocity: bool,
    /// Standard deviation of a velocity measurement per axis, m/s (0.085 = sqrt(2) 0.5 mm *
    /// 120 Hz, the finite difference's; used only with `use_velocity`).
    pub velocity_noise_m_per_s: f64,
    /// Gate on the squared Mahalanobis distance of the position innovation, a chi-square
    /// quantile with 3 degrees of freedom (16.27: probability 0.999). Range [1, 1e6].
    pub gate_chi2: f64,
    /// Consecutive gated frames after which the next frame that fails the gate re-initialises
    /// the filter (5).
    /// Range [1, 1000].
    pub reinit_after_rejections: usize,
    /// Age of the last accepted frame, s, from which a frame that fails the gate after at
    /// least one gated frame re-initialises the filter, whatever the count (0.03: within the
    /// estimator's 50 ms prediction across gaps at any camera rate from 60 Hz). Range
    /// [1e-3, 10].
    pub reinit_after_s: f64,
    /// Age of the last accepted frame beyond which the estimate is stale, s (0.1: 12 frames at
    /// 120 Hz). Range [1e-3, 10].
    pub stale_after_s: f64,
}

impl Default for TipFilterParams {
    fn default() -> Self {
        Self {
            measurement_noise_m: 0.5e-3,
            acceleration_noise_m2_s3: 0.02,
            initial_velocity_std_m_per_s: 0.5,
            use_velocity: false,
            velocity_noise_m_per_s: 0.085,
            gate_chi2: 16.27,
            reinit_after_rejections: 5,
            reinit_after_s: 0.03,
            stale_after_s: 0.1,
        }
    }
}

impl TipFilterParams {
    /// Checks every value against its allowed range; the error names the key as
    /// `tip_filter.<key>` (the file loader adds the file).
    pub fn validate(&self) -> RangeResult<()> {
        let v = Validator::new("tip_filter");
        v.within("measurement_noise_m", self.measurement_noise_m, 1e-7, 1.0)?;
        v.within(
            "acceleration_noise_m2_s3",
            self.acceleration_noise_m2_s3,
            1e-9,
            1e6,
        )?;
        v.within(
            "initial_velocity_std_m_per_s",
            self.initial_velocity_std_m_per_s,
            1e-6,
            100.0,
        )?;
        v.within(
            "velocity_noise_m_per_s",
            self.velocity_noise_m_per_s,
            1e-6,
            100.0,
        )?;
        v.within("gate_chi2", self.gate_chi2, 1.0, 1e6)?;
        v.count(
            "reinit_after_rejections",
            self.reinit_after_rejections,
            1,
            1000,
        )?;
        v.within("reinit_after_s", self.reinit_after_s, 1e-3, 10.0)?;
        v.within("stale_after_s", self.stale_after_s, 1e-3, 10.0)?;
        Ok(())
    }
}

/// Why a frame was not used.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum RejectReason {
    /// Its time or position is not finite (or absurdly large).
    NonFinite,
    /// Its squared Mahalanobis distance exceeded the gate.
    Gated {
        /// Squared Mahalanobis distance `d^2` of the position innovation (dimensionless,
        /// compared with the chi-square gate).
        mahalanobis_sq: f64,
    },
    /// Its capture time is not after that of the last accepted frame.
    OutOfOrder,
    /// It was older than `stale_after_s` when it arrived.
    Stale,
}

/// Why the filter (re-)initialised on a frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum InitCause {
    /// The first usable frame.
    First,
    /// The frame failed the gate after `reinit_after_rejections` consecutive gated frames, or
    /// after at least one with the last accepted frame `reinit_after_s` old.
    AfterRejections,
    /// The last accepted frame was more than `stale_after_s` older than this one.
    AfterGap,
}

/// What [`TipFilter::update`] did with a frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum UpdateOutcome {
    /// The frame passed the gate and was fused.
    Accepted {
        /// Squared Mahalanobis distance `d^2` of the position innovation.
        mahalanobis_sq: f64,
        /// True if the frame's velocity was fused too.
        velocity_used: bool,
    },
    /// The filter was (re-)initialised on the frame.
    Initialised(InitCause),
    /// The frame was not used; the state is unchanged.
    Rejected(RejectReason),
}

impl UpdateOutcome {
    /// True if the frame now determines the state (accepted or initialised on).
    pub fn is_accepted(&self) -> bool {
        !matches!(self, UpdateOutcome::Rejected(_))
    }
}

/// The tip estimate at a query time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TipEstimate {
    /// Estimated tip position `X^` in {0}, m.
    pub position: Vector3<f64>,
    /// Estimated tip velocity `X'^` in {0}, m/s.
    pub velocity: Vector3<f64>,
    /// Variance of each position coordinate (the covariance diagonal), m^2.
    pub position_variance_m2: Vector3<f64>,
    /// Variance of each velocity coordinate (the covariance diagonal), m^2/s^2.
    pub velocity_variance_m2_s2: Vector3<f64>,
    /// Time from the last accepted frame's capture to the query, s (>= 0).
    pub age_s: f64,
}

/// The filter's state at the capture time of the last accepted frame.
#[derive(Debug, Clone, Copy, PartialEq)]
struct State {
    /// Capture time of the last accepted frame, s.
    t: f64,
    /// Tip position, m.
    position: Vector3<f64>,
    /// Tip velocity, m/s.
    velocity: Vector3<f64>,
    /// Per-axis covariance of (position, velocity), [m^2, m^2/s; m^2/s, m^2/s^2].
    covariance: Matrix2<f64>,
}

/// Kalman filter of the tip position and velocity (see module docs).
#[derive(Debug, Clone, PartialEq)]
pub struct TipFilter {
    params: TipFilterParams,
    state: Option<State>,
    /// Known tip acceleration input, m/s^2 (zero when none is set).
    acceleration_input: Vector3<f64>,
    /// Consecutive gated frames since the last accepted one.
    consecutive_gated: usize,
}

/// True if every coordinate is finite and at most [`MAX_ABS_COORDINATE`] in magnitude.
fn plausible(x: &Vector3<f64>) -> bool {
    x.iter().all(|c| c.abs() <= MAX_ABS_COORDINATE)
}

impl TipFilter {
    /// An uninitialised filter: the first usable frame initialises it.
    ///
    /// Panics if `params` does not validate (a programming error: validate parameters read from
    /// a file with [`TipFilterParams::validate`] at start-up).
    pub fn new(params: TipFilterParams) -> Self {
        if let Err(e) = params.validate() {
            panic!("invalid tip filter parameters: {e}");
        }
        Self {
            params,
            state: None,
            acceleration_input: Vector3::zeros(),
            consecutive_gated: 0,
        }
    }

    /// The filter's parameters.
    pub fn params(&self) -> &TipFilterParams {
        &self.params
    }

    /// Forgets the state (the next usable frame initialises the filter); keeps the acceleration
    /// input.
    pub fn reset(&mut self) {
        self.state = None;
        self.consecutive_gated = 0;
    }

    /// Sets the known tip acceleration input `a` (m/s^2 in {0}), held for every later
    /// prediction until replaced; `None`, or a non-finite or absurd value, clears it (zero
    /// input). See the module docs.
    pub fn set_acceleration_input(&mut self, acceleration_m_s2: Option<Vector3<f64>>) {
        self.acceleration_input = acceleration_m_s2
            .filter(plausible)
            .unwrap_or_else(Vector3::zeros);
    }

    /// Fuses a frame captured at `t_capture` (s) with tip position `position` (m, {0}) and
    /// optional velocity (m/s, used only with [`TipFilterParams::use_velocity`]). See the
    /// module docs for gating and re-initialisation. Never panics; a rejected frame leaves the
    /// state unchanged.
    pub fn update(
        &mut self,
        t_capture: f64,
        position: Vector3<f64>,
        velocity: Option<Vector3<f64>>,
    ) -> UpdateOutcome {
        if !t_capture.is_finite() || !plausible(&position) {
            return UpdateOutcome::Rejected(RejectReason::NonFinite);
        }
        let velocity = velocity.filter(|v| self.params.use_velocity && plausible(v));
        let Some(state) = self.state else {
            return self.initialise(t_capture, position, velocity, InitCause::First);
        };
        if t_capture <= state.t {
            return UpdateOutcome::Rejected(RejectReason::OutOfOrder);
        }
        if t_capture - state.t > self.params.stale_after_s {
            return self.initialise(t_capture, position, velocity, InitCause::AfterGap);
        }
        let prior = self.predicted(&state, t_capture);
        let sigma2 = self.params.measurement_noise_m.powi(2);
        let innovation = position - prior.position;
        // Finite: the innovation is bounded and the denominator is at least sigma^2 > 0.
        let mahalanobis_sq = innovation.norm_squared() / (prior.covariance[(0, 0)] + sigma2);
        if mahalanobis_sq > self.params.gate_chi2 {
            let long_gated =
                self.consecutive_gated >= 1 && t_capture - state.t >= self.params.reinit_after_s;
            if self.consecutive_gated >= self.params.reinit_after_rejections || long_gated {
                return self.initialise(t_capture, position, velocity, InitCause::AfterRejections);
            }
            self.consecutive_gated += 1;
            return UpdateOutcome::Rejected(RejectReason::Gated { mahalanobis_sq });
        }
        self.consecutive_gated = 0;

        let sigma_v2 = self.params.velocity_noise_m_per_s.powi(2);
        let gate = self.params.gate_chi2;
        let fused = velocity
            .map(|v| v - prior.velocity)
            .filter(|nu_v| nu_v.norm_squared() / (prior.covariance[(1, 1)] + sigma_v2) <= gate)
            .and_then(|nu_v| {
                position_velocity_update(&prior.covariance, sigma2, sigma_v2, &innovation, &nu_v)
            });
        let velocity_used = fused.is_some();
        let (correction, covariance) =
            fused.unwrap_or_else(|| position_update(&prior.covariance, sigma2, &innovation));
        self.state = Some(State {
            t: t_capture,
            position: prior.position + correction.row(0).transpose(),
            velocity: prior.velocity + correction.row(1).transpose(),
            covariance,
        });
        UpdateOutcome::Accepted {
            mahalanobis_sq,
            velocity_used,
        }
    }

    /// [`TipFilter::update`] for a frame that arrives at `t_now` (s): rejected as
    /// [`RejectReason::Stale`] if it is older than `stale_after_s` by then.
    pub fn update_at(
        &mut self,
        t_now: f64,
        t_capture: f64,
        position: Vector3<f64>,
        velocity: Option<Vector3<f64>>,
    ) -> UpdateOutcome {
        if !t_now.is_finite() || !t_capture.is_finite() {
            return UpdateOutcome::Rejected(RejectReason::NonFinite);
        }
        if t_now - t_capture > self.params.stale_after_s {
            return UpdateOutcome::Rejected(RejectReason::Stale);
        }
        self.update(t_capture, position, velocity)
    }

    /// The estimate predicted to time `t` (s), the control tick: the latency compensation.
    /// `None` before the first frame or for a non-finite `t`. A `t` before the last accepted
    /// frame gives the estimate at that frame.
    pub fn predict_at(&self, t: f64) -> Option<TipEstimate> {
        let state = self.state?;
        if !t.is_finite() {
            return None;
        }
        let predicted = self.predicted(&state, t);
        Some(TipEstimate {
            position: predicted.position,
            velocity: predicted.velocity,
            position_variance_m2: Vector3::repeat(predicted.covariance[(0, 0)]),
            velocity_variance_m2_s2: Vector3::repeat(predicted.covariance[(1, 1)]),
            age_s: (t - state.t).max(0.0),
        })
    }

    /// True if no frame has been accepted, `t` is not finite, or the last accepted frame was
    /// captured more than `stale_after_s` before `t` (s).
    pub fn is_stale(&self, t: f64) -> bool {
        match self.state {
            Some(state) if t.is_finite() => t - state.t > self.params.stale_after_s,
            _ => true,
        }
    }

    /// Capture time of the last accepted frame, s, if any.
    pub fn last_accepted_t(&self) -> Option<f64> {
        self.state.map(|s| s.t)
    }

    /// The state predicted from `state` to time `t` (s) with the constant-velocity model and the
    /// acceleration input; `t` is clamped to `[state.t, state.t + MAX_HORIZON_S]`.
    fn predicted(&self, state: &State, t: f64) -> State {
        let h = (t - state.t).clamp(0.0, MAX_HORIZON_S);
        let a = self.acceleration_input;
        let f = Matrix2::new(1.0, h, 0.0, 1.0);
        let q = self.params.acceleration_noise_m2_s3;
        let process = q * Matrix2::new(h.powi(3) / 3.0, h * h / 2.0, h * h / 2.0, h);
        State {
            t: state.t + h,
            position: state.position + state.velocity * h + a * (0.5 * h * h),
            velocity: state.velocity + a * h,
            covariance: f * state.covariance * f.transpose() + process,
        }
    }

    /// (Re-)initialises the state on a frame.
    fn initialise(
        &mut self,
        t: f64,
        position: Vector3<f64>,
        velocity: Option<Vector3<f64>>,
        cause: InitCause,
    ) -> UpdateOutcome {
        let velocity_std = match velocity {
            Some(_) => self.params.velocity_noise_m_per_s,
            None => self.params.initial_velocity_std_m_per_s,
        };
        self.state = Some(State {
            t,
            position,
            velocity: velocity.unwrap_or_else(Vector3::zeros),
            covariance: Matrix2::from_diagonal(&Vector2::new(
                self.params.measurement_noise_m.powi(2),
                velocity_std.powi(2),
            )),
        });
        self.consecutive_gated = 0;
        UpdateOutcome::Initialised(cause)
    }
}

/// Kalman update of a position measurement, per axis `H = [1 0]`, `R = sigma^2`: returns the
/// state correction (row 0: position, row 1: velocity; one column per axis) and the Joseph-form
/// covariance.
fn position_update(
    p: &Matrix2<f64>,
    sigma2: f64,
    innovation: &Vector3<f64>,
) -> (Matrix2x3<f64>, Matrix2<f64>) {
    let h = RowVector2::new(1.0, 0.0);
    let k = p * h.transpose() / (p[(0, 0)] + sigma2);
    let i_kh = Matrix2::identity() - k * h;
    let covariance = i_kh * p * i_kh.transpose() + k * k.transpose() * sigma2;
    (k * innovation.transpose(), covariance)
}

/// Kalman update of a position and a velocity measurement, per axis `H = I_2`,
/// `R = diag(sigma^2, sigma_v^2)`: the correction as in [`position_update`], or `None` if the
/// innovation covariance cannot be inverted (it is positive definite, so only in theory).
fn position_velocity_update(
    p: &Matrix2<f64>,
    sigma2: f64,
    sigma_v2: f64,
    innovation: &Vector3<f64>,
    velocity_innovation: &Vector3<f64>,
) -> Option<(Matrix2x3<f64>, Matrix2<f64>)> {
    let r = Matrix2::from_diagonal(&Vector2::new(sigma2, sigma_v2));
    let k = p * (p + r).try_inverse()?;
    let i_k = Matrix2::identity() - k;
    let covariance = i_k * p * i_k.transpose() + k * r * k.transpose();
    let nu = Matrix2x3::from_rows(&[innovation.transpose(), velocity_innovation.transpose()]);
    Some((k * nu, covariance))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::{Camera, VelocityMode};
    use crate::config::CameraParams;
    use proptest::prelude::*;
    use std::f64::consts::PI;

    /// A tip trajectory: position (m) and velocity (m/s) at time t (s).
    type Track = dyn Fn(f64) -> (Vector3<f64>, Vector3<f64>);

    /// Simulation step of the runs, s.
    const SIM_DT: f64 = 0.0005;
    /// Control tick: every second simulation step (1 kHz).
    const TICK_EVERY: usize = 2;
    /// Start-up excluded from the error statistics, s.
    const SETTLE_S: f64 = 0.5;

    fn camera_params() -> CameraParams {
        crate::config::Params::default_arm().camera
    }

    /// The tip filter settings the estimator runs with: launch/control.toml's `[tip_filter]`
    /// (gate 100, not the default 16.27).
    fn shipped() -> TipFilterParams {
        crate::control::ControlConfig::default_control().tip_filter
    }

    /// The settings the behaviour tests run with: the shipped ones and the defaults.
    fn settings() -> [(&'static str, TipFilterParams); 2] {
        [
            ("shipped (launch/control.toml)", shipped()),
            ("default", TipFilterParams::default()),
        ]
    }

    /// The shipped settings differ from the defaults in the process noise (q = 1, for the
    /// loop's phase: shared/docs/model.md, section 9): the tests below cover both.
    #[test]
    fn shipped_settings_are_tested_beside_the_defaults() {
        let shipped = shipped();
        shipped.validate().expect("the shipped settings are valid");
        assert_eq!(shipped.gate_chi2, 16.27);
        assert_eq!(shipped.acceleration_noise_m2_s3, 1.0);
        assert_ne!(
            shipped.acceleration_noise_m2_s3,
            TipFilterParams::default().acceleration_noise_m2_s3
        );
    }

    fn constant_velocity(t: f64) -> (Vector3<f64>, Vector3<f64>) {
        let v = Vector3::new(0.1, 0.05, -0.02);
        (Vector3::new(0.0, 0.0, 0.56) + v * t, v)
    }

    /// Quintic legs of 0.16 m in x and 0.03 m in z, 2 s each, back and forth.
    fn quintic_legs(t: f64) -> (Vector3<f64>, Vector3<f64>) {
        let forward = (t / 2.0).floor() as i64 % 2 == 0;
        let s = (t % 2.0) / 2.0;
        let (s, sign) = if forward { (s, 1.0) } else { (1.0 - s, -1.0) };
        let shape = 10.0 * s.powi(3) - 15.0 * s.powi(4) + 6.0 * s.powi(5);
        let rate = sign * (30.0 * s * s - 60.0 * s.powi(3) + 30.0 * s.powi(4)) / 2.0;
        let d = Vector3::new(0.16, 0.0, -0.03);
        (Vector3::new(0.0, 0.0, 0.56) + d * shape, d * rate)
    }

    /// A 5 mm, 3 Hz oscillation in x (peak acceleration 1.8 m/s^2).
    fn oscillation(t: f64) -> (Vector3<f64>, Vector3<f64>) {
        let w = 2.0 * PI * 3.0;
        let (a, z) = (0.005, 0.53);
        (
            Vector3::new(a * (w * t).sin(), 0.0, z),
            Vector3::new(a * w * (w * t).cos(), 0.0, 0.0),
        )
    }

    /// Acceleration of [`oscillation`], m/s^2.
    fn oscillation_acceleration(t: f64) -> Vector3<f64> {
        let w = 2.0 * PI * 3.0;
        Vector3::new(-0.005 * w * w * (w * t).sin(), 0.0, 0.0)
    }

    /// Damped 2 cm step responses (2 Hz, damping ratio 0.2), alternating every 2.5 s: a push
    /// (initial acceleration 3.2 m/s^2).
    fn pushes(t: f64) -> (Vector3<f64>, Vector3<f64>) {
        let tau = t % 2.5;
        let (w, zeta, a) = (2.0 * PI * 2.0, 0.2f64, 0.02);
        let wd = w * (1.0 - zeta * zeta).sqrt();
        let e = (-zeta * w * tau).exp();
        let x = a * (1.0 - e * ((wd * tau).cos() + zeta * w / wd * (wd * tau).sin()));
        let v = a * e * (w * w / wd) * (wd * tau).sin();
        let (x, v) = if (t / 2.5).floor() as i64 % 2 == 0 {
            (x, v)
        } else {
            (a - x, -v)
        };
        (Vector3::new(x, 0.0, 0.53), Vector3::new(v, 0.0, 0.0))
    }

    /// Errors of one closed simulation of camera and filter.
    #[derive(Debug, Clone, PartialEq)]
    struct Run {
        /// RMS of |X^ - X| at the ticks, m.
        filter_rms_m: f64,
        /// RMS of |last delivered frame - X| at the ticks, m.
        last_frame_rms_m: f64,
        /// RMS of |raw frame - true position at capture|, m.
        raw_rms_m: f64,
        /// RMS of |X'^ - X'| at the ticks, m/s.
        velocity_rms_m_s: f64,
        /// Frames delivered and rejected.
        frames: usize,
        rejected: usize,
        /// Every estimate, for determinism checks.
        estimates: Vec<TipEstimate>,
    }

    /// Runs camera and filter over `duration` s on `track`: the camera observes every
    /// simulation step, delivered frames update the filter, and at every tick the filter
    /// predicts to the tick time. `acceleration` feeds the acceleration input at every tick.
    fn run(
        params: TipFilterParams,
        seed: u64,
        duration: f64,
        track: &Track,
        acceleration: Option<&dyn Fn(f64) -> Vector3<f64>>,
    ) -> Run {
        let mut camera = Camera::new(&camera_params(), seed).expect("a valid camera");
        let mut filter = TipFilter::new(params);
        let (mut se_filter, mut se_last, mut se_raw, mut se_velocity) = (0.0, 0.0, 0.0, 0.0);
        let (mut ticks, mut frames, mut rejected) = (0usize, 0usize, 0usize);
        let mut last_frame = None;
        let mut estimates = Vec::new();
        for k in 0..(duration / SIM_DT).round() as usize {
            let t = k as f64 * SIM_DT;
            let (position, velocity) = track(t);
            camera.observe(t, position, velocity);
            if k % TICK_EVERY != 0 {
                continue;
            }
            if let Some(a) = acceleration {
                filter.set_acceleration_input(Some(a(t)));
            }
            for frame in camera.deliver_all(t) {
                let outcome = filter.update(frame.t_capture, frame.position, frame.velocity);
                frames += 1;
                rejected += usize::from(!outcome.is_accepted());
                se_raw += (frame.position - track(frame.t_capture).0).norm_squared();
                last_frame = Some(frame.position);
            }
            let (Some(estimate), Some(last)) = (filter.predict_at(t), last_frame) else {
                continue;
            };
            estimates.push(estimate);
            if t >= SETTLE_S {
                se_filter += (estimate.position - position).norm_squared();
                se_last += (last - position).norm_squared();
                se_velocity += (estimate.velocity - velocity).norm_squared();
                ticks += 1;
            }
        }
        let rms = |se: f64, n: usize| (se / n as f64).sqrt();
        Run {
            filter_rms_m: rms(se_filter, ticks),
            last_frame_rms_m: rms(se_last, ticks),
            raw_rms_m: rms(se_raw, frames),
            velocity_rms_m_s: rms(se_velocity, ticks),
            frames,
            rejected,
            estimates,
        }
    }

    fn report(name: &str, r: &Run) {
        eprintln!(
            "{name}: RMS at the tick: filter {:.3} mm, last frame {:.3} mm, raw frames {:.3} mm; \
             velocity {:.1} mm/s; rejected {}/{}",
            r.filter_rms_m * 1e3,
            r.last_frame_rms_m * 1e3,
            r.raw_rms_m * 1e3,
            r.velocity_rms_m_s * 1e3,
            r.rejected,
            r.frames
        );
    }

    /// A filter that has tracked a still tip at `at` for 0.5 s of clean 120 Hz frames; returns
    /// it and the time of the next frame.
    fn settled_filter(params: TipFilterParams, at: Vector3<f64>) -> (TipFilter, f64) {
        let mut filter = TipFilter::new(params);
        for k in 0..60 {
            assert!(filter.update(f64::from(k) / 120.0, at, None).is_accepted());
        }
        (filter, 60.0 / 120.0)
    }

    #[test]
    fn defaults_validate_and_a_partial_table_parses() {
        TipFilterParams::default()
            .validate()
            .expect("defaults are valid");
        let p: TipFilterParams = toml::from_str("gate_chi2 = 20.0").expect("partial table");
        assert_eq!(p.gate_chi2, 20.0);
        assert_eq!(
            p.measurement_noise_m,
            TipFilterParams::default().measurement_noise_m
        );
        let e = toml::from_str::<TipFilterParams>("gate = 3.0").expect_err("unknown key");
        assert!(e.to_string().contains("gate"), "{e}");
        let bad = TipFilterParams {
            gate_chi2: 0.5,
            ..Default::default()
        };
        let e = bad.validate().expect_err("out of range").to_string();
        assert!(
            e.contains("tip_filter.gate_chi2") && e.contains("[1, "),
            "{e}"
        );
        let bad = TipFilterParams {
            reinit_after_rejections: 0,
            ..Default::default()
        };
        let e = bad.validate().expect_err("out of range").to_string();
        assert!(e.contains("tip_filter.reinit_after_rejections"), "{e}");
    }

    /// Latency compensation and noise reduction: on a constant-velocity track (0.12 m/s) seen
    /// by the default camera (120 Hz, 0.5 mm, 8 ms), the prediction to the 1 kHz tick beats
    /// both the raw frames and the last frame, with the default tuning and (more so) with a
    /// tuning matched to the track.
    #[test]
    fn constant_velocity_prediction_beats_raw_noise_and_last_frame() {
        let defaults = run(
            TipFilterParams::default(),
            11,
            10.0,
            &constant_velocity,
            None,
        );
        report("constant velocity, default q", &defaults);
        // The raw frames have the camera's noise: sqrt(3) 0.5 mm.
        assert!((defaults.raw_rms_m - 0.866e-3).abs() < 0.03e-3);
        assert!(defaults.filter_rms_m < 0.9 * defaults.raw_rms_m);
        assert!(defaults.filter_rms_m < 0.5 * defaults.last_frame_rms_m);
        assert!(
            defaults.rejected * 200 < defaults.frames,
            "{}",
            defaults.rejected
        );

        let matched = TipFilterParams {
            acceleration_noise_m2_s3: 1e-4,
            ..Default::default()
        };
        let matched = run(matched, 11, 10.0, &constant_velocity, None);
        report("constant velocity, q = 1e-4", &matched);
        assert!(matched.filter_rms_m < 0.5 * matched.raw_rms_m);
        assert!(matched.filter_rms_m < 0.3 * matched.last_frame_rms_m);
    }

    /// The default tuning predicts the tip at the tick better than the last frame on motions
    /// like the arm's (quintic legs, a 3 Hz oscillation, pushes), with no more rejections than
    /// the gate's 0.1 % false-alarm rate allows for. (The shipped q = 1 gives up some of this
    /// accuracy for a filter with less phase lag in the loop: shared/docs/model.md, section 9.)
    #[test]
    fn default_tuning_beats_last_frame_on_arm_like_motions() {
        let tracks: [(&str, &Track); 3] = [
            ("quintic legs", &quintic_legs),
            ("3 Hz oscillation", &oscillation),
            ("pushes", &pushes),
        ];
        for (which, params) in std::iter::once(("default", TipFilterParams::default())) {
            for (name, track) in tracks {
                let r = run(params.clone(), 12, 10.0, track, None);
                report(&format!("{which}: {name}"), &r);
                assert!(r.filter_rms_m < r.last_frame_rms_m, "{which}: {name}");
                assert!(
                    r.rejected * 200 < r.frames,
                    "{which}: {name}: {} rejected",
                    r.rejected
                );
            }
        }
    }

    /// The acceleration input removes the lag of the constant-velocity model when the tip
    /// accelerates (the default tuning, whose lag it is; the shipped q = 1 lags less).
    #[test]
    fn acceleration_input_improves_the_prediction() {
        for (which, params) in std::iter::once(("default", TipFilterParams::default())) {
            let without = run(params.clone(), 13, 10.0, &oscillation, None);
            let with = run(
                params,
                13,
                10.0,
                &oscillation,
                Some(&oscillation_acceleration),
            );
            report(
                &format!("{which}: 3 Hz oscillation, no acceleration input"),
                &without,
            );
            report(
                &format!("{which}: 3 Hz oscillation, true acceleration input"),
                &with,
            );
            assert!(with.filter_rms_m < 0.8 * without.filter_rms_m, "{which}");
            assert!(with.velocity_rms_m_s < without.velocity_rms_m_s, "{which}");
        }
    }

    #[test]
    fn same_inputs_give_same_estimates() {
        let a = run(TipFilterParams::default(), 14, 2.0, &pushes, None);
        let b = run(TipFilterParams::default(), 14, 2.0, &pushes, None);
        let c = run(TipFilterParams::default(), 15, 2.0, &pushes, None);
        assert_eq!(a, b);
        assert_ne!(a.estimates, c.estimates);
    }

    #[test]
    fn nan_frame_is_rejected_and_does_not_corrupt_the_state() {
        let at = Vector3::new(0.1, 0.0, 0.5);
        let (mut filter, t) = settled_filter(TipFilterParams::default(), at);
        let before = filter.clone();
        let bad = [
            (f64::NAN, at),
            (t, Vector3::new(f64::NAN, 0.0, 0.5)),
            (t, Vector3::new(0.1, f64::INFINITY, 0.5)),
            (t, Vector3::new(0.1, 0.0, 2e6)),
        ];
        for (tc, position) in bad {
            assert_eq!(
                filter.update(tc, position, None),
                UpdateOutcome::Rejected(RejectReason::NonFinite)
            );
            assert_eq!(filter, before);
        }
        // A NaN velocity alone only drops the velocity.
        assert!(
            filter
                .update(t, at, Some(Vector3::repeat(f64::NAN)))
                .is_accepted()
        );
        let estimate = filter.predict_at(t + 0.01).expect("initialised");
        assert!((estimate.position - at).norm() < 1e-6);
        assert!(filter.predict_at(f64::NAN).is_none());
    }

    /// A marker outlier of 10 cm, and one of 1 cm, is gated with the shipped settings (gate
    /// 100) as with the defaults, and leaves the state untouched.
    #[test]
    fn outlier_of_10_cm_is_rejected() {
        for (which, params) in settings() {
            for size in [0.1, 0.01] {
                let at = Vector3::new(0.1, 0.0, 0.5);
                let (mut filter, t) = settled_filter(params.clone(), at);
                let before = filter.predict_at(t).expect("initialised");
                let outcome = filter.update(t, at + Vector3::new(size, 0.0, 0.0), None);
                let UpdateOutcome::Rejected(RejectReason::Gated { mahalanobis_sq }) = outcome
                else {
                    panic!("{which}, {size} m: not gated: {outcome:?}");
                };
                assert!(mahalanobis_sq > params.gate_chi2, "{which}, {size} m");
                if size >= 0.1 {
                    assert!(mahalanobis_sq > 1e3, "{which}");
                }
                assert_eq!(filter.predict_at(t).expect("initialised"), before);
                // The next good frame is accepted as usual.
                assert!(
                    matches!(
                        filter.update(t + 1.0 / 120.0, at, None),
                        UpdateOutcome::Accepted { .. }
                    ),
                    "{which}, {size} m"
                );
            }
        }
    }

    /// How many frames in a row at `rate_hz`, the first one period after the last accepted
    /// frame, are gated before the next one that fails the gate re-initialises: the count
    /// `reinit_after_rejections`, or fewer when `reinit_after_s` passes first.
    fn gated_before_reinit(params: &TipFilterParams, rate_hz: f64) -> usize {
        (1..params.reinit_after_rejections)
            .find(|&k| (k + 1) as f64 / rate_hz >= params.reinit_after_s)
            .unwrap_or(params.reinit_after_rejections)
    }

    /// The time bound re-initialises within the estimator's prediction across gaps (50 ms)
    /// at every camera rate of the robustness family (60-240 Hz) and at the default 120 Hz
    /// after 4 frames; the count still rules at 240 Hz.
    #[test]
    fn reinitialisation_comes_within_the_prediction_limit_at_every_camera_rate() {
        let limit = crate::node::estimator::MAX_PREDICTION.as_secs_f64();
        for (which, params) in settings() {
            for rate in [60.0, 77.0, 95.0, 120.0, 144.0, 240.0] {
                let k = gated_before_reinit(&params, rate);
                let at = (k + 1) as f64 / rate;
                assert!(at < limit, "{which}, {rate} Hz: re-initialised at {at} s");
            }
            assert_eq!(gated_before_reinit(&params, 120.0), 3, "{which}");
            assert_eq!(gated_before_reinit(&params, 60.0), 1, "{which}");
            assert_eq!(gated_before_reinit(&params, 240.0), 5, "{which}");
        }
    }

    /// At 60 Hz the second gated frame re-initialises (the count alone waited for the sixth,
    /// 100 ms after the last accepted frame).
    #[test]
    fn a_slow_camera_reinitialises_on_time_not_by_the_count() {
        for (which, params) in settings() {
            let at = Vector3::new(0.1, 0.0, 0.5);
            let mut filter = TipFilter::new(params);
            for k in 0..30 {
                assert!(filter.update(f64::from(k) / 60.0, at, None).is_accepted());
            }
            let jumped = at + Vector3::new(0.05, 0.0, 0.0);
            let first = filter.update(30.0 / 60.0, jumped, None);
            assert!(
                matches!(first, UpdateOutcome::Rejected(RejectReason::Gated { .. })),
                "{which}: {first:?}"
            );
            assert_eq!(
                filter.update(31.0 / 60.0, jumped, None),
                UpdateOutcome::Initialised(InitCause::AfterRejections),
                "{which}"
            );
        }
    }

    /// A burst of outliers shorter than the re-initialisation does not throw away the
    /// state: the good frame after it passes the gate and is fused.
    #[test]
    fn good_frame_after_an_outlier_burst_is_fused_not_reinitialised_on() {
        for (which, params) in settings() {
            let n = gated_before_reinit(&params, 120.0);
            let at = Vector3::new(0.1, 0.0, 0.5);
            let (mut filter, t) = settled_filter(params, at);
            for k in 0..n {
                let outcome = filter.update(t + k as f64 / 120.0, at + Vector3::repeat(0.05), None);
                assert!(
                    matches!(outcome, UpdateOutcome::Rejected(RejectReason::Gated { .. })),
                    "{which}: {outcome:?}"
                );
            }
            let outcome = filter.update(t + n as f64 / 120.0, at, None);
            assert!(
                matches!(outcome, UpdateOutcome::Accepted { .. }),
                "{which}: {outcome:?}"
            );
        }
    }

    /// After a real jump the first frames are rejected and the next one re-initialises the
    /// filter, by the count or by the time bound, whichever comes first: back on the new track
    /// within `min(N, M) + 1` frames.
    #[test]
    fn real_step_change_recovers_within_the_documented_frames() {
        for (which, params) in settings() {
            let q = params.acceleration_noise_m2_s3;
            let mut camera = Camera::new(&camera_params(), 16).expect("a valid camera");
            let mut filter = TipFilter::new(params.clone());
            let before = Vector3::new(0.05, 0.0, 0.55);
            let after = before + Vector3::new(0.05, -0.02, 0.01);
            let t_jump = 1.0;
            let mut after_jump = Vec::new();
            let mut captures = Vec::new();
            let mut last_accepted = f64::NAN;
            for k in 0..4000 {
                let t = k as f64 * SIM_DT;
                let truth = if t < t_jump { before } else { after };
                camera.observe(t, truth, Vector3::zeros());
                for frame in camera.deliver_all(t) {
                    let outcome = filter.update(frame.t_capture, frame.position, None);
                    if frame.t_capture >= t_jump {
                        let error = filter.predict_at(t).map(|e| (e.position - after).norm());
                        after_jump.push((outcome, error));
                        captures.push(frame.t_capture);
                    } else {
                        assert!(outcome.is_accepted(), "{which}: {outcome:?}");
                        last_accepted = frame.t_capture;
                    }
                }
            }
            // The frame that re-initialises, from the frames' own capture times (a lost
            // frame lengthens the span).
            let n = (1..=params.reinit_after_rejections)
                .find(|&i| {
                    i == params.reinit_after_rejections
                        || captures[i] - last_accepted >= params.reinit_after_s
                })
                .expect("the count ends the search");
            for (outcome, _) in &after_jump[..n] {
                assert!(
                    matches!(outcome, UpdateOutcome::Rejected(RejectReason::Gated { .. })),
                    "{which}: {outcome:?}"
                );
            }
            assert_eq!(
                after_jump[n].0,
                UpdateOutcome::Initialised(InitCause::AfterRejections)
            );
            for (i, (outcome, error)) in after_jump[n..].iter().enumerate() {
                let error = error.expect("initialised");
                let number = n + i + 1; // 1-based count of frames since the jump
                if i < 8 {
                    eprintln!(
                        "frame {number} after the jump: error at delivery {:.2} mm",
                        error * 1e3
                    );
                }
                assert!(
                    outcome.is_accepted(),
                    "{which}: frame {number}: {outcome:?}"
                );
                assert!(error < 2.5e-3, "{which}: frame {number}: error {error}");
                // Settled: 1.5 mm with the default q; 2.5 mm with the shipped q = 1, which
                // passes more of the camera's noise.
                let settled = if q > 0.1 { 2.5e-3 } else { 1.5e-3 };
                if i >= 5 {
                    assert!(error < settled, "{which}: frame {number}: error {error}");
                }
            }
        }
    }

    #[test]
    fn out_of_order_and_duplicate_frames_are_rejected() {
        let at = Vector3::new(0.0, 0.0, 0.56);
        let (mut filter, t) = settled_filter(TipFilterParams::default(), at);
        let before = filter.clone();
        let last = t - 1.0 / 120.0;
        for tc in [last, last - 0.002, 0.0] {
            assert_eq!(
                filter.update(tc, at, None),
                UpdateOutcome::Rejected(RejectReason::OutOfOrder)
            );
        }
        assert_eq!(filter, before);
    }

    #[test]
    fn staleness_and_reinitialisation_after_a_gap() {
        for (_, params) in settings() {
            let limit = params.stale_after_s;
            let at = Vector3::new(0.0, 0.0, 0.56);
            let empty = TipFilter::new(params.clone());
            assert!(empty.is_stale(0.0));
            assert!(empty.predict_at(0.0).is_none());
            let (mut filter, t) = settled_filter(params, at);
            let last = t - 1.0 / 120.0;
            assert!(!filter.is_stale(last + limit - 1e-9));
            assert!(filter.is_stale(last + limit + 1e-6));
            assert!(filter.is_stale(f64::NAN));
            let estimate = filter.predict_at(last + 0.05).expect("initialised");
            assert!((estimate.age_s - 0.05).abs() < 1e-12);
            // A frame that arrives too late is stale; the same frame on time is used.
            assert_eq!(
                filter.update_at(t + limit + 0.01, t, at, None),
                UpdateOutcome::Rejected(RejectReason::Stale)
            );
            assert!(filter.update_at(t + 0.008, t, at, None).is_accepted());
            // After a gap longer than the limit the next frame re-initialises.
            let moved = at + Vector3::new(0.03, 0.0, 0.0);
            assert_eq!(
                filter.update(t + 2.0 * limit, moved, None),
                UpdateOutcome::Initialised(InitCause::AfterGap)
            );
            let estimate = filter.predict_at(t + 2.0 * limit).expect("initialised");
            assert_eq!(estimate.position, moved);
            assert_eq!(estimate.velocity, Vector3::zeros());
        }
    }

    #[test]
    fn independent_velocity_is_fused_and_a_velocity_outlier_is_dropped() {
        let params = TipFilterParams {
            use_velocity: true,
            velocity_noise_m_per_s: 0.01,
            ..Default::default()
        };
        let mut camera = Camera::new(&camera_params(), 17)
            .expect("a valid camera")
            .with_velocity_mode(VelocityMode::Measured {
                noise_m_per_s: 0.01,
            });
        let mut filter = TipFilter::new(params);
        let mut fused = 0;
        for k in 0..2000 {
            let t = k as f64 * SIM_DT;
            let (position, velocity) = constant_velocity(t);
            camera.observe(t, position, velocity);
            for frame in camera.deliver_all(t) {
                let outcome = filter.update(frame.t_capture, frame.position, frame.velocity);
                fused += usize::from(matches!(
                    outcome,
                    UpdateOutcome::Accepted {
                        velocity_used: true,
                        ..
                    }
                ));
            }
        }
        assert!(fused > 100, "{fused}");
        let t = filter.last_accepted_t().expect("initialised");
        let velocity = constant_velocity(t).1;
        let estimate = filter.predict_at(t).expect("initialised");
        // About the measured velocity's noise, sqrt(3) 10 mm/s.
        assert!(
            (estimate.velocity - velocity).norm() < 0.03,
            "{:?}",
            estimate.velocity - velocity
        );
        // A wild velocity with a good position: the position is used, the velocity is not.
        let t_next = t + 1.0 / 120.0;
        let outcome = filter.update(
            t_next,
            constant_velocity(t_next).0,
            Some(velocity + Vector3::new(5.0, 0.0, 0.0)),
        );
        assert!(
            matches!(
                outcome,
                UpdateOutcome::Accepted {
                    velocity_used: false,
                    ..
                }
            ),
            "{outcome:?}"
        );
    }

    fn any_coordinate() -> impl Strategy<Value = f64> {
        prop_oneof![
            -1.0..1.0f64,
            Just(f64::NAN),
            Just(f64::INFINITY),
            Just(-1.0e300),
            Just(9.9e5),
        ]
    }

    proptest! {
        /// Whatever the frames (non-finite, absurd, out of order, with or without velocity),
        /// the acceleration inputs and the query times, the filter never panics and never
        /// returns a NaN or infinite estimate.
        #[test]
        fn estimates_are_always_finite(
            frames in prop::collection::vec(
                (
                    prop_oneof![0.0..10.0f64, Just(f64::NAN), Just(1.0e12)],
                    prop::array::uniform3(any_coordinate()),
                    prop::option::of(prop::array::uniform3(any_coordinate())),
                    prop::option::of(prop::array::uniform3(any_coordinate())),
                    prop_oneof![-1.0..20.0f64, Just(f64::NAN), Just(1.0e15)],
                ),
                1..80,
            ),
            use_velocity in any::<bool>(),
        ) {
            let mut filter = TipFilter::new(TipFilterParams { use_velocity, ..Default::default() });
            for (tc, position, velocity, acceleration, query) in frames {
                filter.set_acceleration_input(acceleration.map(Vector3::from));
                let _ = filter.update(tc, Vector3::from(position), velocity.map(Vector3::from));
                if let Some(e) = filter.predict_at(query) {
                    let numbers = e.position.iter()
                        .chain(e.velocity.iter())
                        .chain(e.position_variance_m2.iter())
                        .chain(e.velocity_variance_m2_s2.iter())
                        .chain(std::iter::once(&e.age_s));
                    for x in numbers {
                        prop_assert!(x.is_finite(), "{e:?}");
                    }
                    prop_assert!(e.position_variance_m2.x > 0.0 && e.velocity_variance_m2_s2.x > 0.0);
                }
            }
        }
    }
}
