//! The control tick as one stage (paper Fig. 5): the latest tip estimate and the setpoint in,
//! the pressure command out. Used alike by the `smc` process and the in-process simulation, so
//! both compute the same commands from the same inputs.
//!
//! Per tick at time t:
//! 1. latency compensation: the tip estimate, valid at its own time t_e (a camera frame's
//!    capture time, or t itself with ideal sensing), is extrapolated to t with its velocity;
//! 2. the configuration estimate q^ = f_xg(X^) warm-started at q_ff (minimum-norm projection in
//!    the metric of the f_xg solve), and q'^ as the minimum-norm solution of J q' = X'^
//!    (shared/docs/model.md, section 2.9);
//! 3. the sliding mode law on (X^, X'^, q^, q'^) and the setpoint, or the feedforward alone,
//!    with the contact gains while the setpoint reports contact or the command has stayed
//!    saturated ([`AuthoritySchedule`]).

use nalgebra::{DVector, Matrix3, Vector3};

use super::adapt::FeedforwardAdaptation;
use super::elastic::{ElasticScale, LumpingBias};
use super::feedforward::Setpoint;
use super::hysteresis::HysteresisCompensator;
use super::resonance::ResonanceWatch;
use super::schedule::{AuthoritySchedule, AuthorityScheduleParams, Evidence};
use super::shaping::LoopShaping;
use super::smc::{SlidingModeController, SmcGains, SmcOutput, SmcSetpoint, SmcState};
use super::{ControlConfig, PresetName};
use crate::config::Params;
use crate::model::actuation::allocate;
use crate::model::arm::ArmModel;
use crate::model::arm::Statics;
use crate::model::statics::InverseStatics;

/// Ticks between evaluations of the operational-space compliance for the static integral
/// (it follows the pose, which moves little in 10 ms; one evaluation costs 12 kinematics
/// updates).
const COMPLIANCE_EVERY_TICKS: u32 = 10;

/// The operational-space compliance C_op = J K^-1 J^T (m/N) of the controller's model at `q`
/// (K = dN/dq, elastic and gravity), after `statics` was updated at `q`; `None` where K is not
/// positive definite.
pub fn operational_compliance(statics: &mut Statics, q: &DVector<f64>) -> Option<Matrix3<f64>> {
    let k = statics.stiffness(q);
    let j = statics.tip_jacobian().into_owned();
    let kj = k.cholesky()?.solve(&j.transpose());
    let c = &j * kj;
    let c = Matrix3::from_fn(|r, s| c[(r, s)]);
    c.iter().all(|v| v.is_finite()).then_some(c)
}

/// The estimate the controller consumes (defined with the estimator, which makes it).
pub use crate::estimate::TipState;

/// Which control law runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ControlMode {
    /// p = p_ff (paper Fig. 6).
    FeedforwardOnly,
    /// p = alloc(p_ff + SMC feedback) (paper Fig. 5).
    SlidingMode,
}

impl From<crate::scenario::ControllerMode> for ControlMode {
    fn from(mode: crate::scenario::ControllerMode) -> Self {
        match mode {
            crate::scenario::ControllerMode::FeedforwardOnly => ControlMode::FeedforwardOnly,
            crate::scenario::ControllerMode::Smc => ControlMode::SlidingMode,
        }
    }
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
    blocked_gains: Option<SmcGains>,
    active_gains: u8,
    authority: Option<AuthoritySchedule>,
    projector: InverseStatics,
    mode: ControlMode,
    q_hat: Option<DVector<f64>>,
    /// C_op at q^ and the ticks until it is evaluated again.
    compliance: Option<Matrix3<f64>>,
    compliance_due: u32,
    hysteresis: Option<HysteresisCompensator>,
    adaptation: Option<FeedforwardAdaptation>,
    elastic: Option<ElasticScale>,
    lumping: Option<LumpingBias>,
    resonance: Option<ResonanceWatch>,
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
            blocked_gains: None,
            active_gains: 0,
            authority: None,
            projector: InverseStatics::new(model, params.feedforward.clone()),
            mode,
            q_hat: None,
            compliance: None,
            compliance_due: 0,
            hysteresis: None,
            adaptation: None,
            elastic: None,
            lumping: None,
            resonance: None,
            p_min: params.arm.p_min_pa,
            p_max: params.arm.p_max_pa,
        }
    }

    /// The controller of a run: preset `preset` of `control`, with its contact preset and
    /// authority schedule (the one constructor of the `smc` process and the in-process
    /// simulation, so both schedule gains alike). The `paper` preset is the paper's law
    /// throughout: it is never switched. Errors name an unknown preset.
    pub fn from_config(
        params: &Params,
        control: &ControlConfig,
        preset: &PresetName,
        mode: ControlMode,
    ) -> Result<Self, super::ControlError> {
        let gains = control.preset(preset.as_str())?.clone();
        if preset.is_paper() {
            return Ok(Self::new(params, gains, mode));
        }
        let contact_gains = match &control.contact_preset {
            Some(name) => Some(control.preset(name.as_str())?.clone()),
            None => None,
        };
        let schedule = control.authority_schedule.clone();
        let blocked_gains = match &schedule {
            Some(a) => Some(control.preset(a.preset.as_str())?.clone()),
            None => None,
        };
        let hysteresis = control.hysteresis_compensation.as_ref().map(|h| {
            HysteresisCompensator::new(
                0.5 * h.fraction * params.actuator.hysteresis_pa,
                h.reversal_pa,
            )
        });
        let shaping = control
            .loop_shaping
            .as_ref()
            .map(|l| LoopShaping::new(l, params.actuator.lag_s, 1.0 / control.rate_hz));
        let resonance = control
            .resonance_watch
            .as_ref()
            .filter(|_| shaping.as_ref().and_then(LoopShaping::notch_hz).is_some())
            .and_then(|r| ResonanceWatch::new(r.clone(), 1.0 / control.rate_hz));
        let mut ctrl = Self::new(params, gains, mode);
        ctrl.smc = ctrl.smc.with_shaping(shaping);
        ctrl.resonance = resonance;
        ctrl.adaptation = control
            .feedforward_adaptation
            .as_ref()
            .filter(|a| a.gain_ratio > 0.0)
            .map(|a| FeedforwardAdaptation::new(a.clone(), params.arm.sections));
        ctrl.elastic = control
            .elastic_scale
            .as_ref()
            .filter(|e| e.rate_per_s > 0.0)
            .map(|e| {
                let margin = params.feedforward.pressure_margin_pa;
                let band = (params.arm.p_min_pa + margin, params.arm.p_max_pa - margin);
                ElasticScale::new(e.clone(), band)
            });
        ctrl.lumping = ctrl
            .elastic
            .as_ref()
            .and_then(|_| LumpingBias::new(ctrl.projector.model(), &params.arm));
        Ok(ctrl
            .with_contact_gains(contact_gains)
            .with_authority_schedule(schedule, blocked_gains)
            .with_hysteresis_compensation(hysteresis))
    }

    /// Places the loop shaping's notch for this tick: at `sqrt(theta)` of its configured centre
    /// while the elastic scale says the arm is softer (`notch_follows`), and lower still on an
    /// oscillation the resonance watch finds ([`ResonanceWatch::observe`], fed the tip's
    /// error `error_m` at every tick; it moves the notch only on the run's own gains,
    /// `which == 0`: not in contact nor with the lost-authority preset); the lower of the
    /// two.
    fn place_notch(&mut self, which: u8, error_m: &Vector3<f64>, holding: bool) {
        let Some((design, now)) = self
            .smc
            .shaping()
            .and_then(|s| s.design_notch_hz().zip(s.notch_hz()))
        else {
            return;
        };
        let mut scale: f64 = 1.0;
        if let Some(es) = &self.elastic
            && es.notch_follows()
        {
            scale = es.scale().sqrt().min(1.0);
        }
        if let Some(w) = &mut self.resonance {
            if which == 0 {
                w.observe(error_m, holding, now);
            } else {
                w.measure(error_m);
            }
            if let Some(f) = w.notch_hz() {
                scale = scale.min(f / design);
            }
        }
        self.smc.scale_notch(scale);
    }

    /// The resonance watch, if the controller has one.
    pub fn resonance_watch(&self) -> Option<&ResonanceWatch> {
        self.resonance.as_ref()
    }

    /// Gains used while the setpoint reports contact (gain scheduling on the contact state of
    /// the contact-aware feedforward).
    pub fn with_contact_gains(mut self, gains: Option<SmcGains>) -> Self {
        self.contact_gains = gains;
        self
    }

    /// Gain scheduling on lost authority: `gains` while the command stays saturated
    /// ([`AuthoritySchedule`] with `params`) and the setpoint reports no contact.
    pub fn with_authority_schedule(
        mut self,
        params: Option<AuthorityScheduleParams>,
        gains: Option<SmcGains>,
    ) -> Self {
        self.authority = params.map(AuthoritySchedule::new);
        self.blocked_gains = gains;
        self
    }

    /// Compensation of the valves' hysteresis on the sliding mode law's command (none: the
    /// command as allocated).
    pub fn with_hysteresis_compensation(mut self, h: Option<HysteresisCompensator>) -> Self {
        self.hysteresis = h.filter(HysteresisCompensator::is_active);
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
        let blocked = self
            .authority
            .as_ref()
            .is_some_and(AuthoritySchedule::blocked);
        // Which gains: 0 the run's, 1 the contact preset, 2 the lost-authority preset.
        let which = match (
            sp.contact.is_some() && self.contact_gains.is_some(),
            blocked,
        ) {
            (true, _) => 1,
            (false, true) if self.blocked_gains.is_some() => 2,
            _ => 0,
        };
        if which != self.active_gains {
            self.active_gains = which;
            let g = match which {
                1 => self.contact_gains.clone(),
                2 => self.blocked_gains.clone(),
                _ => None,
            }
            .unwrap_or_else(|| self.gains.clone());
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
        if self.smc.gains().static_integral_per_s > 0.0 {
            if self.compliance_due == 0 {
                self.compliance = operational_compliance(self.projector.statics(), &q);
                self.compliance_due = COMPLIANCE_EVERY_TICKS;
            }
            self.compliance_due -= 1;
        }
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
            compliance: self.compliance.as_ref(),
        };
        let mut adapted = self.adaptation.as_mut().map(|a| a.apply(&sp.p_ff_pa));
        let e_ff = self.elastic.as_ref().map(|_| {
            let model = self.projector.model();
            let mut load = DVector::zeros(sp.q_ff.len());
            model.elastic_force(&sp.q_ff, &mut load);
            model.holding_pressures(&load)
        });
        if let (Some(es), Some(e_ff)) = (&self.elastic, &e_ff) {
            adapted = Some(es.apply(adapted.as_ref().unwrap_or(&sp.p_ff_pa), e_ff));
        }
        let setpoint = SmcSetpoint {
            position_m: sp.position_m,
            velocity_m_s: sp.velocity_m_s,
            acceleration_m_s2: sp.acceleration_m_s2,
            feedforward_pa: adapted.as_ref().unwrap_or(&sp.p_ff_pa).as_slice(),
        };
        let SmcOutput {
            pressures_pa,
            saturated,
            sliding_m_s,
            static_step_pa,
            ..
        } = self.smc.step(&state, &setpoint, dt_s);
        let error = tip - sp.position_m;
        let setpoint_speed = sp.velocity_m_s.norm();
        if let Some(a) = &mut self.adaptation
            && which == 0
            && a.learns_at(error.norm(), setpoint_speed)
        {
            a.learn(&sp.p_ff_pa, &static_step_pa);
        }
        if let (Some(es), Some(e_ff)) = (&mut self.elastic, &e_ff) {
            if setpoint_speed > 0.0 {
                es.freeze();
            } else if which == 0 && !saturated && !es.frozen() {
                let jt_f =
                    self.projector.statics().tip_jacobian().transpose() * self.smc.static_force();
                let mut static_pa = self.projector.model().holding_pressures(&jt_f);
                if let Some(b) = self.lumping.as_mut().and_then(|l| l.pressures(&sp.q_ff)) {
                    static_pa -= b;
                }
                es.learn(&static_pa, e_ff, dt_s);
            }
        }
        self.place_notch(which, &error, setpoint_speed == 0.0);
        let pressures_pa = match &mut self.hysteresis {
            Some(h) => h.command(&pressures_pa, self.p_min, self.p_max),
            None => pressures_pa,
        };
        self.q_hat = Some(q.clone());
        if let Some(a) = &mut self.authority {
            a.step(
                &Evidence {
                    saturated,
                    error_m: error.norm(),
                    speed_m_s: tip_v.norm(),
                    setpoint_speed_m_s: setpoint_speed,
                    oscillating: self
                        .resonance
                        .as_ref()
                        .is_some_and(ResonanceWatch::oscillating),
                },
                dt_s,
            );
        }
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
