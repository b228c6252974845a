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
    /// Cholesky factor of M (lower triangle, column-major, 3n x 3n) of the last acceleration.
    factor: Vec<f64>,
    /// Reciprocals of the diagonal of the Cholesky factor.
    inv_diag: Vec<f64>,
    /// One point's Jacobian gathered by component (x, y, z rows, 3n each) for the M loop.
    jac_rows: [Vec<f64>; 3],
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
            factor: vec![0.0; n * n],
            inv_diag: vec![0.0; n],
            jac_rows: std::array::from_fn(|_| vec![0.0; n]),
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
        // (On the slices: nalgebra's `fill` iterates element by element.)
        self.velocity_force.as_mut_slice().fill(0.0);
        self.mass_matrix.as_mut_slice().fill(0.0);
        // N(q): the elastic part here, the gravity part `- sum m_k g J_k,z^T` in the loop below
        // (the same sums, in the same order, as `ArmModel::static_load`).
        self.model.elastic_force(q, &mut self.static_load);
        let g = self.model.gravity_m_s2;
        let rows = self.kin.jacobians.nrows();
        let jac = self.kin.jacobians.as_slice();
        let mm = self.mass_matrix.as_mut_slice();
        let vf = self.velocity_force.as_mut_slice();
        let sl = self.static_load.as_mut_slice();
        let [jx, jy, jz] = &mut self.jac_rows;
        for (k, (bp, m)) in self.model.mass_points.iter().enumerate() {
            let m = *m;
            // J_k has non-zero columns only for the segments up to its own.
            let cols = (bp.segment + 1) * super::kinematics::COORDS_PER_SEGMENT;
            let a = self.kin.bias_accelerations[k] * m;
            let mg = m * g;
            for (c, col) in jac.chunks_exact(rows).take(cols).enumerate() {
                let j = &col[3 * k..3 * k + 3];
                (jx[c], jy[c], jz[c]) = (j[0], j[1], j[2]);
            }
            let (jx, jy, jz) = (&jx[..cols], &jy[..cols], &jz[..cols]);
            for c1 in 0..cols {
                let (x1, y1, z1) = (jx[c1], jy[c1], jz[c1]);
                vf[c1] += x1 * a.x + y1 * a.y + z1 * a.z;
                sl[c1] -= mg * z1;
                // Lower triangle: column c1, rows c1..cols.
                let col = &mut mm[c1 * n + c1..c1 * n + cols];
                for (((e, x2), y2), z2) in
                    col.iter_mut().zip(&jx[c1..]).zip(&jy[c1..]).zip(&jz[c1..])
                {
                    *e += m * (x1 * x2 + y1 * y2 + z1 * z2);
                }
            }
        }
        for c1 in 0..n {
            for c2 in (c1 + 1)..n {
                mm[c2 * n + c1] = mm[c1 * n + c2];
            }
        }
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
        let mut out = DVector::zeros(qd.len());
        self.acceleration_into(qd, external, &mut out)
            .then_some(out)
    }

    /// As [`Dynamics::acceleration`], writing `q''` into `out` (length 3n) without allocating.
    /// Returns false (`out` then holds no meaningful value) if M is not positive definite.
    pub fn acceleration_into(
        &mut self,
        qd: &DVector<f64>,
        external: &DVector<f64>,
        out: &mut DVector<f64>,
    ) -> bool {
        let n = self.model.coords();
        assert!(
            qd.len() == n && external.len() == n && out.len() == n,
            "q', the external force and q'' need 3n entries"
        );
        for i in 0..n {
            out[i] = external[i]
                - self.velocity_force[i]
                - self.static_load[i]
                - self.damping[i] * qd[i];
        }
        self.factor.copy_from_slice(self.mass_matrix.as_slice());
        if !cholesky_in_place(&mut self.factor, &mut self.inv_diag, n) {
            return false;
        }
        cholesky_solve_in_place(&self.factor, &self.inv_diag, n, out.as_mut_slice());
        true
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

/// Cholesky factorisation `A = L L^T` in place: `a` is an `n x n` column-major matrix of which
/// the lower triangle is read and overwritten by L (the strict upper triangle is left as it is),
/// and `inv_diag` receives `1 / L_jj`. The column scheme of nalgebra's `Cholesky::new`, scaling
/// by the reciprocal of the pivot instead of dividing by it. Returns false if a pivot is not
/// positive (A not positive definite, or not finite).
fn cholesky_in_place(a: &mut [f64], inv_diag: &mut [f64], n: usize) -> bool {
    debug_assert!(a.len() == n * n && inv_diag.len() == n);
    for j in 0..n {
        let (left, right) = a.split_at_mut(j * n);
        let col_j = &mut right[j..n];
        for k in 0..j {
            let col_k = &left[k * n + j..k * n + n];
            let factor = -col_k[0];
            for (y, x) in col_j.iter_mut().zip(col_k) {
                *y += factor * x;
            }
        }
        let diag = col_j[0];
        if diag.is_nan() || diag <= 0.0 {
            return false;
        }
        let d = diag.sqrt();
        let inv = 1.0 / d;
        col_j[0] = d;
        inv_diag[j] = inv;
        for y in &mut col_j[1..] {
            *y *= inv;
        }
    }
    true
}

/// Solves `L L^T x = b` in place (`b` becomes x) with the factor of [`cholesky_in_place`].
fn cholesky_solve_in_place(l: &[f64], inv_diag: &[f64], n: usize, b: &mut [f64]) {
    // L y = b, column by column.
    for i in 0..n {
        let col = &l[i * n + i + 1..i * n + n];
        let yi = b[i] * inv_diag[i];
        b[i] = yi;
        for (bj, lji) in b[i + 1..].iter_mut().zip(col) {
            *bj -= yi * lji;
        }
    }
    // L^T x = y: row i of L^T is column i of L.
    for i in (0..n).rev() {
        let col = &l[i * n + i + 1..i * n + n];
        let dot: f64 = col.iter().zip(&b[i + 1..]).map(|(a, x)| a * x).sum();
        b[i] = (b[i] - dot) * inv_diag[i];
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

    /// The in-place Cholesky solve agrees with nalgebra's and rejects matrices that are not
    /// positive definite.
    #[test]
    fn in_place_cholesky_matches_nalgebra() {
        let n = 7;
        let b = DMatrix::from_fn(n, n, |i, j| ((i * 7 + j * 3) as f64 * 0.37).sin());
        let a = &b * b.transpose() + DMatrix::identity(n, n) * 0.1;
        let rhs = DVector::from_fn(n, |i, _| (i as f64).cos());
        let mut factor = a.as_slice().to_vec();
        let mut inv = vec![0.0; n];
        assert!(cholesky_in_place(&mut factor, &mut inv, n));
        let mut x = rhs.clone();
        cholesky_solve_in_place(&factor, &inv, n, x.as_mut_slice());
        let reference = a.clone().cholesky().expect("SPD").solve(&rhs);
        assert!((&x - &reference).norm() < 1e-12 * reference.norm());
        let mut indefinite = a.as_slice().to_vec();
        indefinite[3 * n + 3] = -1.0;
        assert!(!cholesky_in_place(&mut indefinite, &mut inv, n));
        let mut nan = a.as_slice().to_vec();
        nan[0] = f64::NAN;
        assert!(!cholesky_in_place(&mut nan, &mut inv, n));
    }
}
