//! Point-mass dynamics of the segment chain (paper eq. 13; MODEL.md section 6).
//!
//! Newton's law for each point mass `m_k` at backbone point `x_k(q)`, projected by its Jacobian
//! `J_k` (what a Newton-Euler recursion computes):
//!
//! ```text
//! M(q) = sum_k m_k J_k^T J_k
//! C(q, q') q' = sum_k m_k J_k^T (dJ_k/dt q') + D q'
//! M q'' + C q' + N(q) = A p + sum_e J_e^T F_e
//! ```
//!
//! `D` is a diagonal joint damping; `F_e` are point forces (disturbance, contact) at backbone
//! points.

use nalgebra::{DMatrix, DVector, Vector3};

use super::arm::ArmModel;
use super::kinematics::{BackbonePoint, Kinematics};

/// A point force on the backbone, N.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PointForce {
    /// Where it acts.
    pub point: BackbonePoint,
    /// The force in the base frame, N.
    pub force_n: Vector3<f64>,
}

/// Evaluator of the equations of motion of one model, with reusable buffers.
#[derive(Debug, Clone)]
pub struct Dynamics {
    /// The model.
    pub model: ArmModel,
    /// Joint damping D (diagonal), per coordinate.
    pub damping: DVector<f64>,
    /// Kinematics at the mass points followed by the extra points given at construction.
    pub kin: Kinematics,
    /// Kinematics of ad-hoc force points (one at a time).
    point_kin: Kinematics,
    /// Mass matrix M(q) after the last evaluation.
    pub mass_matrix: DMatrix<f64>,
    /// Velocity-product force `sum m_k J_k^T dJ_k/dt q'` after the last evaluation (without
    /// damping).
    pub velocity_force: DVector<f64>,
    /// Static load N(q) after the last evaluation.
    pub static_load: DVector<f64>,
    rhs: DVector<f64>,
}

impl Dynamics {
    /// Dynamics of `model` with joint damping `damping` (one entry per coordinate), evaluating
    /// also the backbone points `extra` (for contact) after the mass points.
    pub fn new(model: ArmModel, damping: DVector<f64>, extra: &[BackbonePoint]) -> Self {
        assert_eq!(
            damping.len(),
            model.coords(),
            "one damping value per coordinate"
        );
        let kin = model.kinematics(extra);
        let n = model.coords();
        let point_kin = Kinematics::new(model.segments, vec![BackbonePoint::segment_tip(0)]);
        Self {
            model,
            damping,
            kin,
            point_kin,
            mass_matrix: DMatrix::zeros(n, n),
            velocity_force: DVector::zeros(n),
            static_load: DVector::zeros(n),
            rhs: DVector::zeros(n),
        }
    }

    /// Index in [`Dynamics::kin`] of the `e`-th extra point.
    pub fn extra_index(&self, e: usize) -> usize {
        self.model.mass_points.len() + e
    }

    /// Evaluates M(q), the velocity-product force and N(q) at `(q, q')` (kinematics of all
    /// points included).
    pub fn evaluate(&mut self, q: &DVector<f64>, qd: &DVector<f64>) {
        self.evaluate_with(q, qd, true);
    }

    /// As [`Dynamics::evaluate`]; with `extra_points` false the extra points are not updated.
    pub fn evaluate_with(&mut self, q: &DVector<f64>, qd: &DVector<f64>, extra_points: bool) {
        let count = if extra_points {
            self.kin.points().len()
        } else {
            self.model.mass_points.len()
        };
        self.kin.update_first(count, q, Some(qd));
        let n = self.model.coords();
        self.velocity_force.fill(0.0);
        self.mass_matrix.fill(0.0);
        let rows = self.kin.jacobians.nrows();
        let jac = self.kin.jacobians.as_slice();
        let mm = self.mass_matrix.as_mut_slice();
        let vf = self.velocity_force.as_mut_slice();
        for (k, (bp, m)) in self.model.mass_points.iter().enumerate() {
            // J_k has non-zero columns only for the segments up to its own.
            let cols = (bp.segment + 1) * super::kinematics::COORDS_PER_SEGMENT;
            let a = self.kin.bias_accelerations[k] * *m;
            let base = 3 * k;
            for c1 in 0..cols {
                let j1 = &jac[c1 * rows + base..c1 * rows + base + 3];
                vf[c1] += j1[0] * a.x + j1[1] * a.y + j1[2] * a.z;
                for c2 in c1..cols {
                    let j2 = &jac[c2 * rows + base..c2 * rows + base + 3];
                    mm[c2 * n + c1] += m * (j1[0] * j2[0] + j1[1] * j2[1] + j1[2] * j2[2]);
                }
            }
        }
        for c1 in 0..n {
            for c2 in (c1 + 1)..n {
                mm[c1 * n + c2] = mm[c2 * n + c1];
            }
        }
        debug_assert_eq!(self.mass_matrix.nrows(), n);
        self.model.static_load(q, &self.kin, &mut self.static_load);
    }

    /// Adds `J^T F` of a force at an arbitrary backbone point to `out` (generalised force).
    pub fn add_point_force(&mut self, q: &DVector<f64>, f: &PointForce, out: &mut DVector<f64>) {
        self.point_kin.set_point(0, f.point);
        self.point_kin.update(q, None);
        out.gemv_tr(1.0, &self.point_kin.jacobian(0), &f.force_n, 1.0);
    }

    /// Accelerations `q'' = M^-1 (A p + F_ext - C q' - D q' - N)` at `(q, q')` with the
    /// generalised external force `external` (pressure force included by the caller), after
    /// [`Dynamics::evaluate`] at the same state. `None` if M is not positive definite.
    pub fn acceleration(
        &mut self,
        qd: &DVector<f64>,
        external: &DVector<f64>,
    ) -> Option<DVector<f64>> {
        self.rhs.copy_from(external);
        self.rhs -= &self.velocity_force;
        self.rhs -= &self.static_load;
        self.rhs -= self.damping.component_mul(qd);
        let ch = self.mass_matrix.clone().cholesky()?;
        Some(ch.solve(&self.rhs))
    }

    /// Kinetic energy `1/2 q'^T M q'` after [`Dynamics::evaluate`], J.
    pub fn kinetic_energy(&self, qd: &DVector<f64>) -> f64 {
        0.5 * qd.dot(&(&self.mass_matrix * qd))
    }

    /// Total mechanical energy `1/2 q'^T M q' + U_e + U_g` after [`Dynamics::evaluate`], J.
    pub fn total_energy(&self, q: &DVector<f64>, qd: &DVector<f64>) -> f64 {
        self.kinetic_energy(qd)
            + self.model.elastic_energy(q)
            + self.model.gravity_energy(&self.kin)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Params;
    use crate::model::kinematics::backbone_position;

    /// M(q) is the kinetic-energy metric: 1/2 q'^T M q' = sum 1/2 m_k |x_k'|^2 with the point
    /// velocities from finite differences of positions.
    #[test]
    fn mass_matrix_matches_point_kinetic_energy() {
        let p = Params::default_arm();
        let model = ArmModel::plant(&p.arm, &p.plant);
        let n = model.coords();
        let mut dy = Dynamics::new(model.clone(), DVector::zeros(n), &[]);
        let q = DVector::from_fn(n, |i, _| {
            if i % 3 == 0 {
                0.13
            } else {
                0.2 * (i as f64).sin()
            }
        });
        let qd = DVector::from_fn(n, |i, _| 0.3 * (i as f64 * 1.7).cos());
        dy.evaluate(&q, &qd);
        let h = 1e-6;
        let ke_fd: f64 = model
            .mass_points
            .iter()
            .map(|(bp, m)| {
                let v = (backbone_position(&(&q + &qd * h), *bp)
                    - backbone_position(&(&q - &qd * h), *bp))
                    / (2.0 * h);
                0.5 * m * v.norm_squared()
            })
            .sum();
        assert!((dy.kinetic_energy(&qd) - ke_fd).abs() < 1e-8 * ke_fd);
    }
}
