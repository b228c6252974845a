//! Sliding mode control in operational space (paper section 3; shared/docs/model.md, sections 2.7
//! and 2.8).
//!
//! With J, M and the velocity-product force h = sum m_k J_k^T dJ_k/dt q' of the controller's
//! model at the estimated configuration q^:
//!
//! ```text
//! M_p = (J M^-1 J^T)^-1,   C_p = M_p (J M^-1 h - dJ/dt q')          (eq. 16)
//! e = X - X_d,   s = c e + e' + c_i int(e)                           (eq. 19, integral added)
//! f = M_p (X_d'' - c e' - c_i e - eps sat(s/Phi) - k s) + C_p - Delta_p sat(s/Phi)
//! tau = J^T f,   p = alloc(p_ff + (A_d B^T)^-1 tau)
//! ```
//!
//! The paper's eq. 23 keeps N_p in f while the feedforward p_ff also supplies the statics: that
//! counts the static load twice, so N_p is omitted (shared/docs/model.md, section 3 item 11). `sat`
//! with Phi = 0 is the paper's `sgn` (with sgn(0) = 0); with `c_i = 0` and `Phi = 0` this is eq. 23
//! exactly. The integral stops while the allocation saturates (conditional integration,
//! anti-windup) and is bounded.

use nalgebra::{DMatrix, DVector, Matrix3, Vector3};
use serde::{Deserialize, Serialize};

use super::shaping::LoopShaping;
use crate::config::{RangeResult, Validator};
use crate::model::actuation::allocate;
use crate::model::arm::ArmModel;
use crate::model::kinematics::{BackbonePoint, Kinematics};

/// Gains of the sliding mode controller. Units: the sliding variable s is in m/s.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SmcGains {
    /// Slope c of the sliding surface s = c e + e', 1/s (Table 1: 3).
    pub c_per_s: f64,
    /// Exponential reaching-law gain k, 1/s (Table 1: 10).
    pub k_per_s: f64,
    /// Constant reaching-law gain eps, m/s^2 (Table 1: 0.01).
    pub eps_m_s2: f64,
    /// Disturbance bound Delta_p, N (Table 1: 5).
    pub disturbance_bound_n: f64,
    /// Boundary layer Phi of sat(s/Phi), m/s; 0 gives sgn(s) (the paper).
    pub boundary_layer_m_s: f64,
    /// Integral gain c_i of s = c e + e' + c_i int(e), 1/s^2; 0 disables it (the paper).
    pub integral_per_s2: f64,
    /// Bound of |c_i int(e)| per axis, m/s.
    pub integral_limit_m_s: f64,
    /// Rate w_s of the static integral f_s' = -w_s K_op e, 1/s (K_op the operational-space
    /// stiffness of the controller's model at q^, shared/docs/model.md section 2.8): the
    /// static model's error removed at the same rate along every direction, however stiff the
    /// arm is along it; 0 disables it (the paper).
    #[serde(default)]
    pub static_integral_per_s: f64,
    /// Bound of |f_s|, N.
    #[serde(default)]
    pub static_integral_limit_n: f64,
    /// Time constant of a first-order low-pass on the feedback pressures p_fb, s: it smooths
    /// the staircase a camera's frames make of the feedback (a step at every frame) at little
    /// phase cost at the loop's crossover; 0 disables it (the paper).
    #[serde(default)]
    pub feedback_filter_s: f64,
    /// True: the feedback pressures pass through the loop shaping of `[loop_shaping]`
    /// (`control::shaping`) after the low-pass; false (the default, and the paper): they do
    /// not. Switching it on starts the shaping at the steady state of the feedback, so there
    /// is no step.
    #[serde(default)]
    pub loop_shaping: bool,
}

impl SmcGains {
    /// Validates the gains; the keys are the gains' own (`c_per_s`: the caller puts them
    /// under their table, [`crate::config::RangeError::under`]).
    pub fn validate(&self) -> RangeResult<()> {
        let v = Validator::new("");
        v.within("c_per_s", self.c_per_s, 0.0, 1e3)?;
        v.require(
            "c_per_s",
            self.c_per_s > 0.0,
            self.c_per_s,
            "> 0 (c > 0 in eq. 19)",
        )?;
        v.within("k_per_s", self.k_per_s, 0.0, 1e4)?;
        v.within("eps_m_s2", self.eps_m_s2, 0.0, 1e3)?;
        v.within("disturbance_bound_n", self.disturbance_bound_n, 0.0, 1e3)?;
        v.within("boundary_layer_m_s", self.boundary_layer_m_s, 0.0, 10.0)?;
        v.within("integral_per_s2", self.integral_per_s2, 0.0, 1e4)?;
        v.within("integral_limit_m_s", self.integral_limit_m_s, 0.0, 10.0)?;
        v.within(
            "static_integral_per_s",
            self.static_integral_per_s,
            0.0,
            100.0,
        )?;
        v.within(
            "static_integral_limit_n",
            self.static_integral_limit_n,
            0.0,
            100.0,
        )?;
        v.within("feedback_filter_s", self.feedback_filter_s, 0.0, 0.1)?;
        Ok(())
    }
}

/// What the controller knows of the arm at a tick.
#[derive(Debug, Clone)]
pub struct SmcState<'a> {
    /// Estimated tip position X^, m.
    pub tip_m: Vector3<f64>,
    /// Estimated tip velocity X'^, m/s.
    pub tip_velocity_m_s: Vector3<f64>,
    /// Estimated configuration q^ of the controller's model.
    pub q: &'a DVector<f64>,
    /// Estimated velocity q'^.
    pub qd: &'a DVector<f64>,
    /// Operational-space compliance C_op = J K^-1 J^T of the controller's model at q^ (m/N),
    /// if known: the static integral needs it (K_op = C_op^-1).
    pub compliance: Option<&'a Matrix3<f64>>,
}

/// The desired motion and feedforward at a tick.
#[derive(Debug, Clone)]
pub struct SmcSetpoint<'a> {
    /// X_d, m.
    pub position_m: Vector3<f64>,
    /// X_d', m/s.
    pub velocity_m_s: Vector3<f64>,
    /// X_d'', m/s^2.
    pub acceleration_m_s2: Vector3<f64>,
    /// Feedforward pressures p_ff, Pa.
    pub feedforward_pa: &'a [f64],
}

/// One tick's command and diagnostics.
#[derive(Debug, Clone, PartialEq)]
pub struct SmcOutput {
    /// Allocated chamber pressures, Pa.
    pub pressures_pa: Vec<f64>,
    /// Feedback part (before allocation) added to p_ff, Pa.
    pub feedback_pa: Vec<f64>,
    /// The pressures of this tick's step of the static integral (the change of f_s mapped
    /// through J^T and f_gp's inverse), Pa; zeros while it does not integrate.
    pub static_step_pa: Vec<f64>,
    /// Operational-space force f, N.
    pub force_n: Vector3<f64>,
    /// Sliding variable s, m/s.
    pub sliding_m_s: Vector3<f64>,
    /// True if the allocation changed the request (limits).
    pub saturated: bool,
}

/// `sat(s/Phi)` per component; Phi = 0 gives sgn with sgn(0) = 0.
pub fn saturation(s: &Vector3<f64>, phi: f64) -> Vector3<f64> {
    if phi > 0.0 {
        s.map(|v| (v / phi).clamp(-1.0, 1.0))
    } else {
        s.map(|v| {
            if v > 0.0 {
                1.0
            } else if v < 0.0 {
                -1.0
            } else {
                0.0
            }
        })
    }
}

/// Operational-space quantities of a model at `(q, q')` (eq. 16 without N_p).
#[derive(Debug, Clone)]
pub struct OperationalSpace {
    /// Tip Jacobian J (3 x 3n).
    pub jacobian: DMatrix<f64>,
    /// M_p = (J M^-1 J^T)^-1, kg.
    pub inertia: Matrix3<f64>,
    /// C_p = M_p (J M^-1 h - dJ/dt q'), N.
    pub velocity_force_n: Vector3<f64>,
}

/// The sliding mode controller.
#[derive(Debug, Clone)]
pub struct SlidingModeController {
    model: ArmModel,
    gains: SmcGains,
    kin: Kinematics,
    integral: Vector3<f64>,
    static_force: Vector3<f64>,
    /// The low-passed feedback pressures (`feedback_filter_s`), once a tick has run.
    filtered_feedback: Option<DVector<f64>>,
    /// Loop shaping of the feedback pressures after the low-pass, if any.
    shaping: Option<LoopShaping>,
}

impl SlidingModeController {
    /// A controller on `model` (the controller's model, one segment per section).
    pub fn new(model: ArmModel, gains: SmcGains) -> Self {
        assert_eq!(
            model.segments_per_section, 1,
            "the SMC works on the controller's model"
        );
        let kin = model.kinematics(&[BackbonePoint::segment_tip(model.segments - 1)]);
        Self {
            model,
            gains,
            kin,
            integral: Vector3::zeros(),
            static_force: Vector3::zeros(),
            filtered_feedback: None,
            shaping: None,
        }
    }

    /// Shapes the feedback pressures with `shaping` (after the low-pass, before the
    /// allocation; none or an inactive one: no shaping).
    pub fn with_shaping(mut self, shaping: Option<LoopShaping>) -> Self {
        self.shaping = shaping.filter(LoopShaping::is_active);
        self
    }

    /// Moves the loop shaping's notch to `scale` times its configured centre
    /// ([`LoopShaping::scale_notch`]); nothing without one.
    pub fn scale_notch(&mut self, scale: f64) {
        if let Some(shaping) = &mut self.shaping {
            shaping.scale_notch(scale);
        }
    }

    /// The loop shaping of the feedback, if any.
    pub fn shaping(&self) -> Option<&LoopShaping> {
        self.shaping.as_ref()
    }

    /// The gains.
    pub fn gains(&self) -> &SmcGains {
        &self.gains
    }

    /// Replaces the gains (the integral state, in m/s of s, carries over unchanged).
    pub fn set_gains(&mut self, gains: SmcGains) {
        self.gains = gains;
    }

    /// Clears the integral state.
    pub fn reset(&mut self) {
        self.integral = Vector3::zeros();
        self.static_force = Vector3::zeros();
        self.filtered_feedback = None;
        if let Some(s) = &mut self.shaping {
            s.reset();
        }
    }

    /// The static integral's force f_s, N.
    pub fn static_force(&self) -> Vector3<f64> {
        self.static_force
    }

    /// M_p and C_p at `(q, q')` (eq. 16). `None` if M or J M^-1 J^T is singular.
    pub fn operational_space(
        &mut self,
        q: &DVector<f64>,
        qd: &DVector<f64>,
    ) -> Option<OperationalSpace> {
        self.kin.update(q, Some(qd));
        let n = self.model.coords();
        let mut m = DMatrix::zeros(n, n);
        let mut h = DVector::zeros(n);
        for (k, (_, mk)) in self.model.mass_points.iter().enumerate() {
            let jk = self.kin.jacobian(k);
            m.gemm_tr(*mk, &jk, &jk, 1.0);
            h.gemv_tr(*mk, &jk, &self.kin.bias_accelerations[k], 1.0);
        }
        let tip = self.model.mass_points.len();
        let j = self.kin.jacobian(tip).into_owned();
        let ch = m.cholesky()?;
        let minv_jt = ch.solve(&j.transpose());
        let jmj: Matrix3<f64> = (&j * &minv_jt).fixed_view::<3, 3>(0, 0).into_owned();
        let inertia = jmj.try_inverse()?;
        let jmh = &j * ch.solve(&h);
        let jmh = Vector3::new(jmh[0], jmh[1], jmh[2]);
        let velocity_force_n = inertia * (jmh - self.kin.bias_accelerations[tip]);
        Some(OperationalSpace {
            jacobian: j,
            inertia,
            velocity_force_n,
        })
    }

    /// One control tick of length `dt`: the command for the state estimate `x` and the setpoint
    /// `sp`. Never panics on data: a non-finite input or a singular model gives the feedforward
    /// alone (allocated), flagged saturated.
    pub fn step(&mut self, x: &SmcState<'_>, sp: &SmcSetpoint<'_>, dt: f64) -> SmcOutput {
        let chambers = self.model.chambers();
        let g = self.gains.clone();
        let e = x.tip_m - sp.position_m;
        let ed = x.tip_velocity_m_s - sp.velocity_m_s;
        let finite = e.iter().chain(ed.iter()).all(|v| v.is_finite())
            && x.q.iter().chain(x.qd.iter()).all(|v| v.is_finite())
            && sp.acceleration_m_s2.iter().all(|v| v.is_finite())
            && dt.is_finite()
            && dt >= 0.0;
        let os = if finite {
            self.operational_space(x.q, x.qd)
        } else {
            None
        };
        let Some(os) = os else {
            return self.allocate_output(
                sp.feedforward_pa,
                &vec![0.0; chambers],
                Vector3::zeros(),
                Vector3::zeros(),
                true,
            );
        };
        let s = e * g.c_per_s + ed + self.integral;
        let sat = saturation(&s, g.boundary_layer_m_s);
        let accel = sp.acceleration_m_s2
            - ed * g.c_per_s
            - e * g.integral_per_s2
            - sat * g.eps_m_s2
            - s * g.k_per_s;
        let f = os.inertia * accel + os.velocity_force_n - sat * g.disturbance_bound_n
            + self.static_force;
        let tau = os.jacobian.transpose() * f;
        let mut feedback = self.model.holding_pressures(&tau);
        if g.feedback_filter_s > 0.0 {
            if let Some(prev) = &self.filtered_feedback {
                let a = dt / (g.feedback_filter_s + dt);
                feedback = prev + (feedback - prev) * a;
            }
            self.filtered_feedback = Some(feedback.clone());
        }
        if let Some(shaping) = &mut self.shaping {
            if g.loop_shaping {
                shaping.apply(&mut feedback);
            } else {
                shaping.reset();
            }
        }
        let mut out = self.allocate_output(sp.feedforward_pa, feedback.as_slice(), f, s, false);
        // Conditional integration: only while the command is not saturated.
        if g.integral_per_s2 > 0.0 && !out.saturated {
            let lim = g.integral_limit_m_s;
            self.integral =
                (self.integral + e * (g.integral_per_s2 * dt)).map(|v| v.clamp(-lim, lim));
        }
        if g.static_integral_per_s > 0.0
            && !out.saturated
            && let Some(k_op) = x.compliance.and_then(|c| c.try_inverse())
            && k_op.iter().all(|v| v.is_finite())
        {
            let next = self.static_force - k_op * e * (g.static_integral_per_s * dt);
            let lim = g.static_integral_limit_n;
            let n = next.norm();
            let next = if n > lim { next * (lim / n) } else { next };
            let step = os.jacobian.transpose() * (next - self.static_force);
            out.static_step_pa = self.model.holding_pressures(&step).as_slice().to_vec();
            self.static_force = next;
        }
        out
    }

    fn allocate_output(
        &self,
        ff: &[f64],
        fb: &[f64],
        f: Vector3<f64>,
        s: Vector3<f64>,
        force_flag: bool,
    ) -> SmcOutput {
        let mut pressures = vec![0.0; self.model.chambers()];
        let mut saturated = force_flag;
        for sec in 0..self.model.sections() {
            let req = Vector3::from_fn(|j, _| {
                ff.get(3 * sec + j).copied().unwrap_or(f64::NAN) + fb[3 * sec + j]
            });
            let a = allocate(&req, self.model.p_min_pa, self.model.p_max_pa);
            saturated |= a.saturated();
            pressures[3 * sec..3 * sec + 3].copy_from_slice(a.pressures_pa.as_slice());
        }
        SmcOutput {
            pressures_pa: pressures,
            feedback_pa: fb.to_vec(),
            static_step_pa: vec![0.0; self.model.chambers()],
            force_n: f,
            sliding_m_s: s,
            saturated,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Params;
    use crate::model::arm::Statics;
    use crate::model::dynamics::Dynamics;
    use crate::model::statics::InverseStatics;

    fn paper_gains() -> SmcGains {
        SmcGains {
            c_per_s: 3.0,
            k_per_s: 10.0,
            eps_m_s2: 0.01,
            disturbance_bound_n: 5.0,
            boundary_layer_m_s: 0.0,
            integral_per_s2: 0.0,
            integral_limit_m_s: 0.0,
            static_integral_per_s: 0.0,
            static_integral_limit_n: 0.0,
            feedback_filter_s: 0.0,
            loop_shaping: false,
        }
    }

    fn setup() -> (Params, ArmModel, DVector<f64>, DVector<f64>) {
        let p = Params::default_arm();
        let model = ArmModel::controller(&p.arm);
        let mut inv = InverseStatics::new(model.clone(), p.feedforward.clone());
        let sol = inv.solve(&Vector3::new(0.16, 0.0, 0.53), &model.straight(0.56));
        assert!(sol.reachable);
        (p, model, sol.q, sol.pressures_pa)
    }

    /// At the feedforward equilibrium with zero error the feedback adds no pressure.
    #[test]
    fn zero_error_at_feedforward_equilibrium_adds_no_pressure() {
        let (_, model, q, p_ff) = setup();
        let x = crate::model::kinematics::tip_position(&q);
        for gains in [
            paper_gains(),
            SmcGains {
                boundary_layer_m_s: 0.05,
                integral_per_s2: 5.0,
                integral_limit_m_s: 0.05,
                ..paper_gains()
            },
        ] {
            let mut smc = SlidingModeController::new(model.clone(), gains);
            let zero = DVector::zeros(6);
            let state = SmcState {
                tip_m: x,
                tip_velocity_m_s: Vector3::zeros(),
                q: &q,
                qd: &zero,
                compliance: None,
            };
            let sp = SmcSetpoint {
                position_m: x,
                velocity_m_s: Vector3::zeros(),
                acceleration_m_s2: Vector3::zeros(),
                feedforward_pa: p_ff.as_slice(),
            };
            for _ in 0..3 {
                let out = smc.step(&state, &sp, 1e-3);
                assert!(
                    out.feedback_pa.iter().all(|v| v.abs() < 1e-9),
                    "{:?}",
                    out.feedback_pa
                );
                for (a, b) in out.pressures_pa.iter().zip(p_ff.iter()) {
                    assert!((a - b).abs() < 1e-9);
                }
            }
        }
    }

    /// With Phi = 0 and no integral, f is eq. 23 without N_p, term by term.
    #[test]
    fn paper_preset_is_eq_23_without_static_load() {
        let (_, model, q, p_ff) = setup();
        let mut smc = SlidingModeController::new(model.clone(), paper_gains());
        let qd = DVector::from_vec(vec![0.01, -0.2, 0.05, 0.0, 0.3, -0.1]);
        let x = crate::model::kinematics::tip_position(&q) + Vector3::new(0.004, -0.001, 0.002);
        let xd = Vector3::new(0.02, 0.01, -0.03);
        let sp = SmcSetpoint {
            position_m: crate::model::kinematics::tip_position(&q),
            velocity_m_s: Vector3::new(0.01, 0.0, 0.0),
            acceleration_m_s2: Vector3::new(0.1, 0.0, -0.05),
            feedforward_pa: p_ff.as_slice(),
        };
        let state = SmcState {
            tip_m: x,
            tip_velocity_m_s: xd,
            q: &q,
            qd: &qd,
            compliance: None,
        };
        let os = smc.operational_space(&q, &qd).expect("regular");
        let out = smc.step(&state, &sp, 1e-3);
        let e = x - sp.position_m;
        let ed = xd - sp.velocity_m_s;
        let s = e * 3.0 + ed;
        let sgn = s.map(f64::signum);
        let f = os.inertia * (sp.acceleration_m_s2 - ed * 3.0 - sgn * 0.01 - s * 10.0)
            + os.velocity_force_n
            - sgn * 5.0;
        assert!((out.force_n - f).norm() < 1e-12, "{} vs {}", out.force_n, f);
        assert_eq!(out.sliding_m_s, s);
        // And the feedback pressures produce tau = J^T f.
        let mut tau = DVector::zeros(6);
        model.add_pressure_force(&out.feedback_pa, &mut tau);
        assert!((tau - os.jacobian.transpose() * f).norm() < 1e-9);
    }

    /// With the controller's own model as the plant and the statics held exactly, V = s^T s
    /// decreases at every tick while s is outside the boundary layer.
    #[test]
    fn lyapunov_function_decreases_outside_boundary_layer() {
        let (p, model, q_ff, _) = setup();
        let phi = 0.02;
        let mut smc = SlidingModeController::new(
            model.clone(),
            SmcGains {
                boundary_layer_m_s: phi,
                ..paper_gains()
            },
        );
        let mut dy = Dynamics::new(model.clone(), DVector::zeros(6), &[]);
        let mut st = Statics::new(model.clone());
        let target = crate::model::kinematics::tip_position(&q_ff);
        let mut q = q_ff.clone();
        q[1] += 0.08;
        q[4] -= 0.05;
        let mut qd = DVector::zeros(6);
        let dt = 1e-4;
        let mut v_prev = f64::INFINITY;
        let mut checked = 0;
        for _ in 0..20_000 {
            st.update(&q);
            // The statics held exactly: p_ff = f_gp(q) (the feedforward's job in the loop).
            let p_ff = model.holding_pressures(st.static_load());
            let tip = st.tip();
            let tip_v = st.tip_jacobian() * &qd;
            let state = SmcState {
                tip_m: tip,
                tip_velocity_m_s: Vector3::new(tip_v[0], tip_v[1], tip_v[2]),
                q: &q,
                qd: &qd,
                compliance: None,
            };
            let sp = SmcSetpoint {
                position_m: target,
                velocity_m_s: Vector3::zeros(),
                acceleration_m_s2: Vector3::zeros(),
                feedforward_pa: p_ff.as_slice(),
            };
            let out = smc.step(&state, &sp, dt);
            let v = out.sliding_m_s.norm_squared();
            if out.sliding_m_s.amax() > phi {
                assert!(
                    v < v_prev,
                    "V rose from {v_prev} to {v} outside the boundary layer"
                );
                checked += 1;
            }
            v_prev = v;
            // Plant = the controller's model, with the unsaturated command.
            let mut f = DVector::zeros(6);
            model.add_pressure_force(&out.pressures_pa, &mut f);
            assert!(!out.saturated, "stays inside the limits");
            dy.evaluate(&q, &qd);
            let qdd = dy.acceleration(&qd, &f).expect("regular");
            qd += qdd * dt;
            q += &qd * dt;
        }
        assert!(
            checked > 100,
            "the run spent {checked} ticks outside the layer"
        );
        assert!(
            v_prev < phi * phi * 3.0,
            "ends inside the layer: V = {v_prev}"
        );
        let _ = p;
    }

    /// The static integral removes a static model error at the same rate along every
    /// direction: the plant is the model's own forward statics (the equilibrium under the
    /// commanded pressures, `solve_equilibrium`, independent of the compliance the controller
    /// computes), with the feedforward computed for a target 4 mm off in x (a soft bending
    /// direction) and in z (the stiff axial one). With only the static integral acting
    /// (quasi-static: no velocity), the error must decay like e^(-w t) along both.
    #[test]
    fn the_static_integral_removes_a_static_error_at_one_rate_in_every_direction() {
        use crate::control::controller::operational_compliance;
        use crate::model::statics::solve_equilibrium;
        let (p, model, _, _) = setup();
        let w = 5.0;
        let dt = 0.01;
        let gains = SmcGains {
            c_per_s: 3.0,
            k_per_s: 0.0,
            eps_m_s2: 0.0,
            disturbance_bound_n: 0.0,
            boundary_layer_m_s: 1.0,
            integral_per_s2: 0.0,
            integral_limit_m_s: 0.0,
            static_integral_per_s: w,
            static_integral_limit_n: 50.0,
            feedback_filter_s: 0.0,
            loop_shaping: false,
        };
        let target = Vector3::new(0.16, 0.0, 0.53);
        for miss in [Vector3::new(0.004, 0.0, 0.0), Vector3::new(0.0, 0.0, 0.004)] {
            // The feedforward of a point `miss` away: the static model's error.
            let mut inv = InverseStatics::new(model.clone(), p.feedforward.clone());
            let ff = inv.solve(&(target + miss), &model.straight(0.56));
            assert!(ff.reachable);
            let mut smc = SlidingModeController::new(model.clone(), gains.clone());
            let mut st = Statics::new(model.clone());
            let mut q = ff.q.clone();
            let zero = DVector::zeros(6);
            let steps = (1.0 / w / dt).round() as usize;
            let mut e0 = None;
            let mut e = Vector3::zeros();
            for _ in 0..=steps {
                st.update(&q);
                e = st.tip() - target;
                e0.get_or_insert(e);
                let c = operational_compliance(&mut st, &q).expect("positive definite");
                let state = SmcState {
                    tip_m: st.tip(),
                    tip_velocity_m_s: Vector3::zeros(),
                    q: &q,
                    qd: &zero,
                    compliance: Some(&c),
                };
                let sp = SmcSetpoint {
                    position_m: target,
                    velocity_m_s: Vector3::zeros(),
                    acceleration_m_s2: Vector3::zeros(),
                    feedforward_pa: ff.pressures_pa.as_slice(),
                };
                let out = smc.step(&state, &sp, dt);
                assert!(!out.saturated);
                let eq = solve_equilibrium(&mut st, &out.pressures_pa, &q, 1e-10, 100);
                assert!(eq.converged);
                q = eq.q;
            }
            let e0 = e0.expect("a first step").norm();
            // After 1/w: (1 - w dt)^(1/(w dt)) = 0.349 of the start (e^-1 = 0.368 continuous).
            let ratio = e.norm() / e0;
            assert!(
                (ratio - 0.349).abs() < 0.05,
                "miss {miss:?}: error {e0} -> {} m, ratio {ratio}",
                e.norm()
            );
        }
    }

    /// The loop shaping acts on the feedback only where a preset asks for it: with a constant
    /// error the shaped feedback equals the unshaped one from the first tick (no step when it
    /// starts) and stays equal (a gain of 1 at DC); a step of the error passes through the lead
    /// (the first tick's feedback change is larger than the unshaped one's, by at most the
    /// ratio) and settles to the unshaped value; without `loop_shaping` in the gains the
    /// output is that of a controller without shaping, bit for bit.
    #[test]
    fn loop_shaping_changes_the_feedback_only_in_its_band_and_where_asked() {
        use crate::control::shaping::{LoopShaping, LoopShapingParams};
        let (_, model, q, p_ff) = setup();
        let x0 = crate::model::kinematics::tip_position(&q);
        let gains = SmcGains {
            boundary_layer_m_s: 1.0,
            disturbance_bound_n: 0.0,
            k_per_s: 4.0,
            ..paper_gains()
        };
        let shaping = LoopShaping::new(
            &LoopShapingParams {
                lag_lead_ratio: 2.5,
                notch_hz: 6.0,
                notch_zeta_zero: 0.3,
                notch_zeta_pole: 0.8,
            },
            0.03,
            1e-3,
        );
        let shaped_gains = SmcGains {
            loop_shaping: true,
            ..gains.clone()
        };
        let zero = DVector::zeros(6);
        let run = |g: &SmcGains, with: bool| {
            let mut smc = SlidingModeController::new(model.clone(), g.clone())
                .with_shaping(with.then(|| shaping.clone()));
            let mut out = Vec::new();
            for i in 0..3000 {
                // 2 mm off in x, 3 mm from tick 1000 on.
                let off = if i < 1000 { 0.002 } else { 0.003 };
                let state = SmcState {
                    tip_m: x0 + Vector3::new(off, 0.0, 0.0),
                    tip_velocity_m_s: Vector3::zeros(),
                    q: &q,
                    qd: &zero,
                    compliance: None,
                };
                let sp = SmcSetpoint {
                    position_m: x0,
                    velocity_m_s: Vector3::zeros(),
                    acceleration_m_s2: Vector3::zeros(),
                    feedforward_pa: p_ff.as_slice(),
                };
                out.push(smc.step(&state, &sp, 1e-3).feedback_pa);
            }
            out
        };
        let plain = run(&gains, false);
        let shaped = run(&shaped_gains, true);
        assert_eq!(
            run(&gains, true),
            plain,
            "shaping present but not asked for"
        );
        let diff = |a: &[f64], b: &[f64]| {
            a.iter()
                .zip(b)
                .map(|(x, y)| (x - y).abs())
                .fold(0.0, f64::max)
        };
        let size = plain[999].iter().map(|v| v.abs()).fold(0.0, f64::max);
        assert!(size > 300.0, "the error asks for feedback: {size} Pa");
        for i in [0, 1, 10, 999] {
            assert!(diff(&shaped[i], &plain[i]) < 1e-6 * size, "tick {i}");
        }
        let step_plain = diff(&plain[1000], &plain[999]);
        let step_shaped = diff(&shaped[1000], &shaped[999]);
        assert!(
            step_shaped > 1.5 * step_plain && step_shaped <= 2.5 * step_plain * 1.001,
            "{step_shaped} against {step_plain}"
        );
        assert!(diff(&shaped[2999], &plain[2999]) < 1e-3 * size);
    }

    #[test]
    fn non_finite_state_falls_back_to_feedforward() {
        let (_, model, q, p_ff) = setup();
        let mut smc = SlidingModeController::new(model, paper_gains());
        let zero = DVector::zeros(6);
        let state = SmcState {
            tip_m: Vector3::new(f64::NAN, 0.0, 0.5),
            tip_velocity_m_s: Vector3::zeros(),
            q: &q,
            qd: &zero,
            compliance: None,
        };
        let sp = SmcSetpoint {
            position_m: Vector3::zeros(),
            velocity_m_s: Vector3::zeros(),
            acceleration_m_s2: Vector3::zeros(),
            feedforward_pa: p_ff.as_slice(),
        };
        let out = smc.step(&state, &sp, 1e-3);
        assert!(out.saturated);
        for (a, b) in out.pressures_pa.iter().zip(p_ff.iter()) {
            assert!((a - b).abs() < 1e-6);
        }
    }
}
