//! The static feedforward `p_ff = f_gp(f_xg(X_d))` (paper end of section 2.1.2) and its
//! contact-aware form (paper section 2.2; shared/docs/model.md, section 2.5), as a stage: a desired
//! trajectory sample and its time in, a setpoint out.
//!
//! Non-contact: `q_ff = f_xg(X_d)` warm-started at the previous setpoint's solution carried
//! forward along the motion (`Feedforward::warm_start`: a smooth path predicts the next
//! configuration from the last two, which saves about 30 % of the solver's iterations along the
//! reach move), and `p_ff = f_gp(q_ff)`. Contact-aware: the non-contact shapes along the path are swept against
//! the obstacles (spheres of radius r_s along the backbone); where they overlap, the first
//! touch along the path ([`first_contact_along`]) fixes segment a, s_c and X_j1, and the
//! contact-aware equilibrium ([`ContactStatics`]) gives the pressures that hold the tip at X_d
//! with the arm resting on the obstacle there.

use nalgebra::{DVector, Vector3};

use crate::config::Params;
use crate::model::arm::ArmModel;
use crate::model::contact::{ContactPoint, ContactStatics, detect_contact, first_contact_along};
use crate::model::obstacle::Obstacle;
use crate::model::statics::InverseStatics;
use crate::trajectory::TrajectorySample;

/// Which feedforward model runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FeedforwardModel {
    /// The static model without contact (shared/docs/model.md, section 2.4).
    Static,
    /// The static model with contact constraints (shared/docs/model.md, section 2.5).
    ContactAware,
}

impl From<crate::scenario::FeedforwardKind> for FeedforwardModel {
    fn from(kind: crate::scenario::FeedforwardKind) -> Self {
        match kind {
            crate::scenario::FeedforwardKind::Static => FeedforwardModel::Static,
            crate::scenario::FeedforwardKind::ContactAware => FeedforwardModel::ContactAware,
        }
    }
}

/// The contact state of a setpoint.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ContactState {
    /// Segment a of the controller's model that touches.
    pub segment: usize,
    /// Arc fraction s_c of the touch.
    pub fraction: f64,
    /// Contact point on the obstacle, m.
    pub point_m: Vector3<f64>,
    /// Normal force of the contact-aware solve, N (0 if that solve failed and the non-contact
    /// feedforward is used).
    pub normal_force_n: f64,
}

/// A setpoint: the desired motion at a time and the feedforward that goes with it.
#[derive(Debug, Clone, PartialEq)]
pub struct Setpoint {
    /// Time the setpoint is for, s.
    pub t_s: f64,
    /// X_d, m.
    pub position_m: Vector3<f64>,
    /// X_d', m/s.
    pub velocity_m_s: Vector3<f64>,
    /// X_d'', m/s^2.
    pub acceleration_m_s2: Vector3<f64>,
    /// q_ff of the controller's model (n segments).
    pub q_ff: DVector<f64>,
    /// p_ff, Pa.
    pub p_ff_pa: DVector<f64>,
    /// Detected contact (contact-aware model only).
    pub contact: Option<ContactState>,
    /// Tip residual of the solve, m.
    pub residual_m: f64,
    /// A chamber sits on the margin band.
    pub bound_active: bool,
    /// X_d is not a reachable equilibrium: q_ff is the nearest one.
    pub unreachable: bool,
}

/// The last two solved targets and the solution before the last, for the predicted warm start.
#[derive(Debug, Clone)]
struct WarmHistory {
    /// Target of `q_prev`.
    x_prev: Vector3<f64>,
    /// The target and solution before it, if that solve succeeded too.
    before: Option<(Vector3<f64>, DVector<f64>)>,
}

/// The feedforward stage.
#[derive(Debug, Clone)]
pub struct Feedforward {
    inverse: InverseStatics,
    contact: ContactStatics,
    obstacles: Vec<Obstacle>,
    model_kind: FeedforwardModel,
    q_prev: DVector<f64>,
    /// The solution and target before `q_prev` and the target of `q_prev`, while the solves
    /// succeed (for the predicted warm start).
    history: Option<WarmHistory>,
    radius: f64,
    /// The first touch along the path while the shapes keep overlapping (shared/docs/model.md,
    /// section 2.5, "Detection").
    touch: Option<ContactPoint>,
    /// The chambers' static offsets `delta_j` added to every setpoint's pressures
    /// (`[arm.controller_model] pressure_offsets_pa`), Pa; None without them.
    offsets_pa: Option<Vec<f64>>,
}

impl Feedforward {
    /// A feedforward on the controller's model of `params`, with known `obstacles`.
    pub fn new(params: &Params, obstacles: Vec<Obstacle>, model_kind: FeedforwardModel) -> Self {
        let model = ArmModel::controller(&params.arm);
        let q_prev = model.straight(params.arm.work_length_m);
        Self {
            radius: model.contact_radius_m,
            contact: ContactStatics::new(model.clone(), params.feedforward.max_iterations.min(100)),
            inverse: InverseStatics::new(model, params.feedforward.clone()),
            obstacles,
            model_kind,
            q_prev,
            history: None,
            touch: None,
            offsets_pa: params
                .arm
                .controller_model
                .as_ref()
                .and_then(|c| c.pressure_offsets_pa.clone()),
        }
    }

    /// The controller's model.
    pub fn model(&self) -> &ArmModel {
        self.inverse.model()
    }

    /// The warm start of the solve for `target`: the previous solution moved on along the
    /// motion, `q_k + a (q_k - q_(k-1))` with `a` the new target step's length over the last
    /// one's when the two steps point the same way (cosine above 0.9) and `a <= 2` (a smooth
    /// path); the previous solution itself otherwise (a start, a stop, a turn or a jump).
    fn warm_start(&self, target: &Vector3<f64>) -> Option<DVector<f64>> {
        let h = self.history.as_ref()?;
        let (x_before, q_before) = h.before.as_ref()?;
        let d_last = h.x_prev - x_before;
        let d_new = target - h.x_prev;
        let (n_last, n_new) = (d_last.norm(), d_new.norm());
        if n_last <= 1e-12 || n_new <= 1e-12 || d_last.dot(&d_new) < 0.9 * n_last * n_new {
            return None;
        }
        let a = n_new / n_last;
        (a <= 2.0).then(|| &self.q_prev + (&self.q_prev - q_before) * a)
    }

    /// The setpoint for time `t_s` and desired motion `desired`: the model's pressures plus
    /// the chambers' static offsets, `p_ff,j = f_gp(q_ff)_j + delta_j` (`[arm.controller_model]
    /// pressure_offsets_pa`; a zero offset leaves the pressure as the model gives it, bit for
    /// bit).
    pub fn setpoint(&mut self, t_s: f64, desired: &TrajectorySample) -> Setpoint {
        let mut sp = self.model_setpoint(t_s, desired);
        if let Some(offsets) = &self.offsets_pa {
            for (p, d) in sp.p_ff_pa.iter_mut().zip(offsets) {
                if *d != 0.0 {
                    *p += d;
                }
            }
        }
        sp
    }

    /// The setpoint of the controller's model alone (no offsets).
    fn model_setpoint(&mut self, t_s: f64, desired: &TrajectorySample) -> Setpoint {
        let q_before = self.q_prev.clone();
        let target = desired.position;
        let predicted = self
            .warm_start(&target)
            .map(|q0| self.inverse.solve(&target, &q0))
            .filter(|sol| sol.reachable);
        // An unreachable target (or a failed predicted start) is solved from the previous
        // solution, as without the prediction.
        let sol = match predicted {
            Some(sol) => sol,
            None => self.inverse.solve(&target, &self.q_prev),
        };
        if sol.q.iter().all(|v| v.is_finite()) {
            self.history = Some(WarmHistory {
                x_prev: target,
                before: match &self.history {
                    Some(h) if sol.reachable => Some((h.x_prev, self.q_prev.clone())),
                    _ => None,
                },
            });
            self.q_prev = sol.q.clone();
        } else {
            self.history = None;
        }
        let mut sp = Setpoint {
            t_s,
            position_m: desired.position,
            velocity_m_s: desired.velocity,
            acceleration_m_s2: desired.acceleration,
            q_ff: sol.q.clone(),
            p_ff_pa: sol.pressures_pa.clone(),
            contact: None,
            residual_m: sol.residual_m,
            bound_active: sol.bound_active,
            unreachable: !sol.reachable,
        };
        // The static model knows no obstacles (the paper's plain feedforward): only the
        // contact-aware model detects contact.
        if self.obstacles.is_empty() || self.model_kind == FeedforwardModel::Static {
            return sp;
        }
        // The sweep along the path (shared/docs/model.md, section 2.5): no overlap, non-contact;
        // the first shape that overlaps gives the first touch between it and the previous shape,
        // kept while the shapes overlap.
        if detect_contact(&sol.q, self.radius, &self.obstacles).is_none() {
            self.touch = None;
            return sp;
        }
        let touch = match self.touch {
            Some(t) => t,
            None => {
                let Some(t) = first_contact_along(&q_before, &sol.q, self.radius, &self.obstacles)
                else {
                    return sp;
                };
                self.touch = Some(t);
                t
            }
        };
        sp.contact = Some(ContactState {
            segment: touch.segment,
            fraction: touch.fraction,
            point_m: touch.surface_point_m,
            normal_force_n: 0.0,
        });
        self.contact_aware(&mut sp, &touch, &sol.q, &sol.pressures_pa);
        sp
    }

    fn contact_aware(
        &self,
        sp: &mut Setpoint,
        touch: &ContactPoint,
        q0: &DVector<f64>,
        p0: &DVector<f64>,
    ) {
        let obstacle = &self.obstacles[touch.obstacle];
        let cs = self.contact.solve(&sp.position_m, touch, obstacle, q0, p0);
        let finite = cs
            .pressures_pa
            .iter()
            .chain(cs.q_merged.iter())
            .all(|v| v.is_finite());
        if finite && cs.tip_residual_m < 1e-4 {
            sp.p_ff_pa = cs.pressures_pa;
            sp.q_ff = cs.q_merged;
            sp.residual_m = cs.tip_residual_m;
            sp.contact = Some(ContactState {
                segment: touch.segment,
                fraction: touch.fraction,
                point_m: cs.surface_point_m,
                normal_force_n: cs.normal_force_n,
            });
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The predicted warm start changes the cost, not the answer: along the reach move (and
    /// through a jump of the target, where the prediction is not used), every setpoint equals
    /// an f_xg solve warm-started at the previous solution, to the solver's tolerance (the
    /// tip on the target; the same pressures to 0.1 % of their range), with fewer iterations.
    #[test]
    fn predicted_warm_start_gives_the_plain_solution_with_fewer_iterations() {
        let params = Params::default_arm();
        let mut ff = Feedforward::new(&params, Vec::new(), FeedforwardModel::Static);
        let mut plain = InverseStatics::new(
            ArmModel::controller(&params.arm),
            params.feedforward.clone(),
        );
        let mut q_plain = ff.model().straight(params.arm.work_length_m);
        let (start, goal) = (Vector3::new(0.0, 0.0, 0.56), Vector3::new(0.16, 0.0, 0.53));
        let (mut iter_plain, mut iter_predicted) = (0, 0);
        let mut max_dp = 0.0f64;
        for k in 0..=600 {
            let s = (k as f64 / 500.0).min(1.0);
            let blend = s * s * s * (10.0 - 15.0 * s + 6.0 * s * s);
            // A 2 cm jump of the target at k = 300: no prediction across it.
            let jump = if k >= 300 {
                Vector3::new(0.0, 0.0, -0.02)
            } else {
                Vector3::zeros()
            };
            let x = start + (goal - start) * blend + jump;
            let predicted = ff.warm_start(&x);
            if let Some(q0) = &predicted {
                iter_predicted += ff.inverse.clone().solve(&x, q0).iterations;
            }
            let sp = ff.setpoint(k as f64 * 1e-3, &TrajectorySample::at_rest(x));
            let reference = plain.solve(&x, &q_plain);
            q_plain = reference.q.clone();
            if predicted.is_some() {
                iter_plain += reference.iterations;
            } else {
                // Unused: while the target starts from rest faster than 2x per step, across
                // the jump and the turn after it, and at rest after the move.
                assert!(
                    k <= 4 || k == 300 || k == 301 || k > 500,
                    "prediction unused at {k}"
                );
            }
            assert!(!sp.unreachable && reference.reachable, "k {k}");
            assert!(
                sp.residual_m <= 1e-9,
                "k {k}: tip residual {}",
                sp.residual_m
            );
            max_dp = max_dp.max((&sp.p_ff_pa - &reference.pressures_pa).amax());
        }
        // The redundancy's optimum is converged to the solver's tolerance, not to the pascal:
        // 0.1 % of the pressures' range, far below the controller's corrections.
        let range = params.arm.p_max_pa - params.arm.p_min_pa;
        assert!(
            max_dp < 1e-3 * range,
            "pressures differ by up to {max_dp} Pa"
        );
        eprintln!(
            "largest pressure difference {max_dp:.1} Pa; iterations {iter_predicted} vs {iter_plain}"
        );
        assert!(
            2 * iter_predicted < iter_plain + iter_plain / 2,
            "iterations: predicted {iter_predicted}, plain {iter_plain}"
        );
    }

    /// A setpoint outside the workspace (beyond the arm's length, or behind the mount) is
    /// reported unreachable and clamped to the nearest reachable equilibrium: finite q_ff, and
    /// p_ff within the pressure limits (to rounding: the solve lands on a limit to 1e-10 Pa;
    /// the controller's allocation and pressure-io clamp exactly), never NaN.
    #[test]
    fn unreachable_setpoints_are_flagged_and_clamped_to_the_workspace() {
        let params = Params::default_arm();
        let mut ff = Feedforward::new(&params, Vec::new(), FeedforwardModel::Static);
        for target in [
            Vector3::new(0.0, 0.0, 1.5),
            Vector3::new(0.9, 0.0, 0.1),
            Vector3::new(0.0, 0.0, -0.3),
        ] {
            let sp = ff.setpoint(
                0.0,
                &TrajectorySample {
                    position: target,
                    velocity: Vector3::zeros(),
                    acceleration: Vector3::zeros(),
                },
            );
            assert!(sp.unreachable, "{target:?} reported reachable");
            assert!(
                sp.q_ff.iter().all(|v| v.is_finite()),
                "{target:?}: {:?}",
                sp.q_ff
            );
            assert!(
                sp.p_ff_pa
                    .iter()
                    .all(|p| *p >= params.arm.p_min_pa - 1e-3 && *p <= params.arm.p_max_pa + 1e-3),
                "{target:?}: {:?}",
                sp.p_ff_pa
            );
            assert!(
                sp.residual_m.is_finite() && sp.residual_m > 0.05,
                "{target:?}: {}",
                sp.residual_m
            );
        }
    }
}
