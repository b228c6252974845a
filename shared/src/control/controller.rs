//! The control tick as one stage (paper Fig. 5): the latest tip estimate and the setpoint in,
//! the pressure command out. Used alike by the `smc` process and the in-process simulation, so
//! both compute the same commands from the same inputs.
//!
//! Per tick at time t:
//! 1. latency compensation: the tip estimate, valid at its own time t_e (a camera frame's
//!    capture time, or t itself with ideal sensing), is extrapolated to t with its velocity;
//! 2. the configuration estimate q^ = f_xg(X^) warm-started at q_ff (minimum-norm projection in
//!    the metric of the f_xg solve), and q'^ as the minimum-norm solution of J q' = X'^
//!    (MODEL.md section 7);
//! 3. the sliding mode law on (X^, X'^, q^, q'^) and the setpoint, or the feedforward alone.

use nalgebra::{DVector, Vector3};

use super::feedforward::Setpoint;
use super::smc::{SlidingModeController, SmcGains, SmcOutput, SmcSetpoint, SmcState};
use crate::config::Params;
use crate::model::actuation::allocate;
use crate::model::arm::ArmModel;
use crate::model::statics::InverseStatics;

/// A tip state estimate valid at a time.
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

/// Which control law runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ControlMode {
    /// p = p_ff (paper Fig. 6).
    FeedforwardOnly,
    /// p = alloc(p_ff + SMC feedback) (paper Fig. 5).
    SlidingMode,
}

/// The command of one tick.
#[derive(Debug, Clone, PartialEq)]
pub struct ControlOutput {
    /// Chamber pressures, Pa, within the limits.
    pub pressures_pa: Vec<f64>,
    /// True if the allocation changed the request.
    pub saturated: bool,
    /// Sliding variable, m/s (zero without feedback).
    pub sliding_m_s: Vector3<f64>,
    /// q^ used.
    pub q_hat: DVector<f64>,
    /// The tip estimate at the tick, m.
    pub tip_m: Vector3<f64>,
    /// False if q^ could not be projected onto X^ (the previous q^ was used).
    pub projected: bool,
}

/// The control tick stage.
#[derive(Debug, Clone)]
pub struct Controller {
    smc: SlidingModeController,
    gains: SmcGains,
    contact_gains: Option<SmcGains>,
    in_contact: bool,
    projector: InverseStatics,
    mode: ControlMode,
    q_hat: Option<DVector<f64>>,
    p_min: f64,
    p_max: f64,
}

impl Controller {
    /// A controller on the controller's model of `params` with `gains`.
    pub fn new(params: &Params, gains: SmcGains, mode: ControlMode) -> Self {
        let model = ArmModel::controller(&params.arm);
        Self {
            smc: SlidingModeController::new(model.clone(), gains.clone()),
            gains,
            contact_gains: None,
            in_contact: false,
            projector: InverseStatics::new(model, params.feedforward.clone()),
            mode,
            q_hat: None,
            p_min: params.arm.p_min_pa,
            p_max: params.arm.p_max_pa,
        }
    }

    /// Gains used while the setpoint reports contact (gain scheduling on the contact state of
    /// the contact-aware feedforward).
    pub fn with_contact_gains(mut self, gains: Option<SmcGains>) -> Self {
        self.contact_gains = gains;
        self
    }

    /// The control law.
    pub fn mode(&self) -> ControlMode {
        self.mode
    }

    /// One tick at time `t_s` (length `dt_s`) from the estimate `estimate` and the setpoint
    /// `sp`.
    pub fn tick(
        &mut self,
        t_s: f64,
        dt_s: f64,
        estimate: &TipState,
        sp: &Setpoint,
    ) -> ControlOutput {
        let tip = estimate.at(t_s);
        let tip_v = estimate.velocity_m_s;
        if self.mode == ControlMode::FeedforwardOnly {
            let mut pressures = vec![0.0; sp.p_ff_pa.len()];
            let mut saturated = false;
            for s in 0..pressures.len() / 3 {
                let req = Vector3::new(
                    sp.p_ff_pa[3 * s],
                    sp.p_ff_pa[3 * s + 1],
                    sp.p_ff_pa[3 * s + 2],
                );
                let a = allocate(&req, self.p_min, self.p_max);
                saturated |= a.saturated();
                pressures[3 * s..3 * s + 3].copy_from_slice(a.pressures_pa.as_slice());
            }
            return ControlOutput {
                pressures_pa: pressures,
                saturated,
                sliding_m_s: Vector3::zeros(),
                q_hat: sp.q_ff.clone(),
                tip_m: tip,
                projected: true,
            };
        }
        let contact = sp.contact.is_some();
        if contact != self.in_contact {
            self.in_contact = contact;
            let g = match (&self.contact_gains, contact) {
                (Some(cg), true) => cg.clone(),
                _ => self.gains.clone(),
            };
            self.smc.set_gains(g);
        }
        // q^: from q_ff onto the manifold tip(q) = X^.
        let mut q = sp.q_ff.clone();
        let projected = self.projector.project(&tip, &mut q);
        let q = if projected {
            q
        } else {
            self.q_hat.clone().unwrap_or_else(|| sp.q_ff.clone())
        };
        self.projector.statics().update(&q);
        let qd = self
            .projector
            .min_norm_velocity(&tip_v)
            .filter(|v| v.iter().all(|x| x.is_finite()))
            .unwrap_or_else(|| DVector::zeros(q.len()));
        let state = SmcState {
            tip_m: tip,
            tip_velocity_m_s: tip_v,
            q: &q,
            qd: &qd,
        };
        let setpoint = SmcSetpoint {
            position_m: sp.position_m,
            velocity_m_s: sp.velocity_m_s,
            acceleration_m_s2: sp.acceleration_m_s2,
            feedforward_pa: sp.p_ff_pa.as_slice(),
        };
        let SmcOutput {
            pressures_pa,
            saturated,
            sliding_m_s,
            ..
        } = self.smc.step(&state, &setpoint, dt_s);
        self.q_hat = Some(q.clone());
        ControlOutput {
            pressures_pa,
            saturated,
            sliding_m_s,
            q_hat: q,
            tip_m: tip,
            projected,
        }
    }
}
