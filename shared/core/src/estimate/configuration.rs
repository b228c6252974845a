//! The configuration estimate of the controller's model from the tip estimate
//! (shared/docs/model.md, section 2.9): q^ by f_xg of X^ warm-started at the previous q^ (the
//! minimum-norm projection in the metric of the f_xg solve), and q'^ as the minimum-norm solution
//! of J q' = X'^ in the same metric. One tip marker cannot observe the null space: q^ keeps the
//! null-space part of its warm start, which the elastic stiffness of the real arm also holds.

use nalgebra::{DVector, Vector3};

use crate::config::Params;
use crate::model::arm::ArmModel;
use crate::model::statics::InverseStatics;

/// q^ and q'^ of the controller's model, tracking the tip estimate.
#[derive(Debug, Clone)]
pub struct ConfigurationEstimate {
    projector: InverseStatics,
    q: DVector<f64>,
    qd: DVector<f64>,
    projected: bool,
}

impl ConfigurationEstimate {
    /// The controller's model of `params`, starting straight at the work length and at rest.
    pub fn new(params: &Params) -> Self {
        let model = ArmModel::controller(&params.arm);
        let q = model.straight(params.arm.work_length_m);
        let n = q.len();
        Self {
            projector: InverseStatics::new(model, params.feedforward.clone()),
            q,
            qd: DVector::zeros(n),
            projected: false,
        }
    }

    /// q^ and q'^ for the tip estimate `(tip, tip_v)` (m, m/s). Returns false, keeping the
    /// previous q^ and q'^, if the input is not finite or the projection did not converge.
    pub fn update(&mut self, tip: &Vector3<f64>, tip_v: &Vector3<f64>) -> bool {
        let mut q = self.q.clone();
        let ok = tip.iter().chain(tip_v.iter()).all(|v| v.is_finite())
            && self.projector.project(tip, &mut q)
            && q.iter().all(|v| v.is_finite());
        if ok {
            self.q = q;
            if let Some(qd) = self
                .projector
                .min_norm_velocity(tip_v)
                .filter(|v| v.iter().all(|x| x.is_finite()))
            {
                self.qd = qd;
            }
        }
        self.projected = ok;
        ok
    }

    /// q^ (l m, ux rad, uy rad per segment, base first).
    pub fn q(&self) -> &DVector<f64> {
        &self.q
    }

    /// q'^ (m/s, rad/s).
    pub fn qd(&self) -> &DVector<f64> {
        &self.qd
    }

    /// True if the last [`ConfigurationEstimate::update`] projected.
    pub fn projected(&self) -> bool {
        self.projected
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::kinematics::{BackbonePoint, tip_position};

    /// Along a path of tip estimates, q^ puts the model's tip on each and J q'^ reproduces the
    /// tip velocity.
    #[test]
    fn configuration_follows_the_tip_estimate() {
        let params = Params::default_arm();
        let mut est = ConfigurationEstimate::new(&params);
        let model = ArmModel::controller(&params.arm);
        for k in 0..=20 {
            let s = k as f64 / 20.0;
            let tip = Vector3::new(0.16 * s, 0.01 * s, 0.56 - 0.03 * s);
            let v = Vector3::new(0.08, 0.005, -0.015);
            assert!(est.update(&tip, &v), "step {k}");
            assert!((tip_position(est.q()) - tip).norm() < 1e-9, "step {k}");
            let mut kin = model.kinematics(&[BackbonePoint::segment_tip(model.segments - 1)]);
            kin.update(est.q(), Some(est.qd()));
            let tip_index = model.mass_points.len();
            assert!((kin.velocities[tip_index] - v).norm() < 1e-9, "step {k}");
        }
    }

    /// A non-finite estimate keeps the previous q^ and reports the failure.
    #[test]
    fn non_finite_estimate_keeps_the_previous_configuration() {
        let params = Params::default_arm();
        let mut est = ConfigurationEstimate::new(&params);
        assert!(est.update(&Vector3::new(0.05, 0.0, 0.55), &Vector3::zeros()));
        let q = est.q().clone();
        assert!(!est.update(&Vector3::new(f64::NAN, 0.0, 0.5), &Vector3::zeros()));
        assert!(!est.projected());
        assert_eq!(est.q(), &q);
    }
}
