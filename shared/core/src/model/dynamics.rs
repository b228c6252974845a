//! Point-mass dynamics of the segment chain (paper eq. 13; shared/docs/model.md, section 2.6).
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
    /// `L D L^T` factor of M (column-major, 3n x 3n) of the last acceleration, for the sizes
    /// without a fixed-size solve.
    factor: Vec<f64>,
    /// `1 / D_jj` of that factor.
    inv_diag: Vec<f64>,
    /// Scratch of the mass-matrix loop: the current run of mass points.
    run: Box<Run>,
    /// Scratch of the mass-matrix loop: a run's Jacobian rows padded to whole lanes of 4.
    padded: Vec<[f64; 4]>,
}

/// The most points in one run of the mass-matrix loop (longer runs are split), so that a run's
/// rows fit in [`MAX_LANES`] lanes of 4.
const MAX_RUN_POINTS: usize = 16;

/// Lanes of 4 rows for the rows of [`MAX_RUN_POINTS`] points.
const MAX_LANES: usize = 3 * MAX_RUN_POINTS / 4;

/// Per-row values of one run of the mass-matrix loop (consecutive mass points on the same
/// segment): by Jacobian row (3 per point), zero-padded to whole lanes of 4 rows.
#[derive(Debug, Clone)]
struct Run {
    /// Lanes in use.
    lanes: usize,
    /// `m_k` of the row's point.
    mass: [[f64; 4]; MAX_LANES],
    /// `m_k (dJ_k/dt q')`.
    bias: [[f64; 4]; MAX_LANES],
    /// `m_k g` on the z rows, 0 on the others.
    weight: [[f64; 4]; MAX_LANES],
    /// Scratch: one Jacobian column of the run times `mass`.
    weighted: [[f64; 4]; MAX_LANES],
}

impl Run {
    /// An empty run.
    fn new() -> Self {
        Self {
            lanes: 0,
            mass: [[0.0; 4]; MAX_LANES],
            bias: [[0.0; 4]; MAX_LANES],
            weight: [[0.0; 4]; MAX_LANES],
            weighted: [[0.0; 4]; MAX_LANES],
        }
    }

    /// Loads the run of `points` (at most [`MAX_RUN_POINTS`]) with bias accelerations `bias`.
    fn load(&mut self, points: &[(BackbonePoint, f64)], bias: &[Vector3<f64>], g: f64) {
        assert!(points.len() <= MAX_RUN_POINTS);
        let lanes = (3 * points.len()).div_ceil(4);
        self.lanes = lanes;
        // Every row is written below but the padding of the last lane.
        if lanes > 0 {
            for buf in [&mut self.mass, &mut self.bias, &mut self.weight] {
                buf[lanes - 1] = [0.0; 4];
            }
        }
        let (mass, b, weight) = (
            self.mass.as_flattened_mut(),
            self.bias.as_flattened_mut(),
            self.weight.as_flattened_mut(),
        );
        for (k, ((_, m), a)) in points.iter().zip(bias).enumerate() {
            mass[3 * k..3 * k + 3].fill(*m);
            b[3 * k..3 * k + 3].copy_from_slice(&[m * a.x, m * a.y, m * a.z]);
            weight[3 * k..3 * k + 3].copy_from_slice(&[0.0, 0.0, m * g]);
        }
    }

    /// Adds the run's terms over its first `cols` Jacobian columns, `column(c)` giving the run's
    /// rows of column c as `self.lanes` lanes, to the lower triangle of `mm` (column-major, `n`
    /// rows), to the velocity force `vf` and to the static load `sl` (minus the gravity force).
    /// `L` is the number of lanes when known at compile time (0: `self.lanes`), so that the
    /// common run lengths get fully unrolled dot products.
    #[allow(clippy::too_many_arguments)]
    fn accumulate<'a, const L: usize>(
        &mut self,
        cols: usize,
        column: impl Fn(usize) -> &'a [[f64; 4]],
        n: usize,
        mm: &mut [f64],
        vf: &mut [f64],
        sl: &mut [f64],
    ) {
        let lanes = if L == 0 { self.lanes } else { L };
        debug_assert_eq!(lanes, self.lanes);
        let (mass, bias, weight, w1) = (
            &self.mass[..lanes],
            &self.bias[..lanes],
            &self.weight[..lanes],
            &mut self.weighted[..lanes],
        );
        for c1 in 0..cols {
            let j1 = &column(c1)[..lanes];
            vf[c1] += dot_lanes(j1, bias);
            sl[c1] -= dot_lanes(j1, weight);
            for ((w, j), m) in w1.iter_mut().zip(j1).zip(mass) {
                *w = std::array::from_fn(|i| m[i] * j[i]);
            }
            // Lower triangle: column c1, rows c1..cols.
            for (c2, e) in (c1..cols).zip(&mut mm[c1 * n + c1..c1 * n + cols]) {
                *e += dot_lanes(w1, &column(c2)[..lanes]);
            }
        }
    }
}

/// The dot product of two equally long sequences of 4-lanes (lane-wise partial sums).
#[inline(always)]
fn dot_lanes(a: &[[f64; 4]], b: &[[f64; 4]]) -> f64 {
    let mut acc = [0.0; 4];
    for (x, y) in a.iter().zip(b) {
        for i in 0..4 {
            acc[i] += x[i] * y[i];
        }
    }
    (acc[0] + acc[2]) + (acc[1] + acc[3])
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
            run: Box::new(Run::new()),
            padded: Vec::new(),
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
        // N(q): the elastic part here, the gravity part `- sum m_k g J_k,z^T` in the loop below.
        self.model.elastic_force(q, &mut self.static_load);
        let g = self.model.gravity_m_s2;
        let rows = self.kin.jacobians.nrows();
        let jac = self.kin.jacobians.as_slice();
        let mm = self.mass_matrix.as_mut_slice();
        let vf = self.velocity_force.as_mut_slice();
        let sl = self.static_load.as_mut_slice();
        let points = &self.model.mass_points;
        let padded = &mut self.padded;
        // Runs of consecutive mass points on one segment share the non-zero columns of their
        // Jacobians (those of the segments up to theirs), and their rows are contiguous in each
        // column: each entry of M is one dot product over the run's rows.
        let mut k0 = 0;
        while k0 < points.len() {
            let segment = points[k0].0.segment;
            let k1 = k0
                + points[k0..]
                    .iter()
                    .take(MAX_RUN_POINTS)
                    .take_while(|(bp, _)| bp.segment == segment)
                    .count();
            let cols = (segment + 1) * super::kinematics::COORDS_PER_SEGMENT;
            let run = &mut self.run;
            run.load(&points[k0..k1], &self.kin.bias_accelerations[k0..k1], g);
            let (r0, len, lanes) = (3 * k0, 3 * (k1 - k0), run.lanes);
            if len % 4 == 0 {
                // The run's rows of each column, in place.
                let column = |c: usize| jac[c * rows + r0..c * rows + r0 + len].as_chunks::<4>().0;
                match lanes {
                    3 => run.accumulate::<3>(cols, column, n, mm, vf, sl),
                    6 => run.accumulate::<6>(cols, column, n, mm, vf, sl),
                    _ => run.accumulate::<0>(cols, column, n, mm, vf, sl),
                }
            } else {
                // Copied into whole lanes, zero-padded.
                padded.clear();
                padded.resize(cols * lanes, [0.0; 4]);
                for (c, dst) in padded.chunks_exact_mut(lanes).enumerate() {
                    dst.as_flattened_mut()[..len]
                        .copy_from_slice(&jac[c * rows + r0..c * rows + r0 + len]);
                }
                let padded = &*padded;
                let column = |c: usize| &padded[c * lanes..(c + 1) * lanes];
                match lanes {
                    1 => run.accumulate::<1>(cols, column, n, mm, vf, sl),
                    2 => run.accumulate::<2>(cols, column, n, mm, vf, sl),
                    3 => run.accumulate::<3>(cols, column, n, mm, vf, sl),
                    _ => run.accumulate::<0>(cols, column, n, mm, vf, sl),
                }
            }
            k0 = k1;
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
        let (a, inv_d, b) = (&mut self.factor, &mut self.inv_diag, out.as_mut_slice());
        // The plant's (n = 4) and the controller's (n = 2) sizes get fixed-size loops.
        match n {
            12 => solve_spd_fixed::<12>(self.mass_matrix.as_slice(), b),
            6 => solve_spd_fixed::<6>(self.mass_matrix.as_slice(), b),
            _ => {
                a.copy_from_slice(self.mass_matrix.as_slice());
                solve_spd(a, inv_d, n, b)
            }
        }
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

/// Solves `A x = b` in place for a symmetric positive definite `A`: `a` (column-major, lower
/// triangle read) is overwritten by its [`ldlt_in_place`] factor and `b` by x. Returns false if
/// A is not positive definite.
fn solve_spd(a: &mut [f64], inv_d: &mut [f64], n: usize, b: &mut [f64]) -> bool {
    if !ldlt_in_place(a, inv_d, n) {
        return false;
    }
    ldlt_solve_in_place(a, inv_d, n, b);
    true
}

/// [`solve_spd`] for a size `N` known at compile time (the same operations on a copy of `a`
/// on the stack, with loops of fixed bounds): `a` is left as it is.
fn solve_spd_fixed<const N: usize>(a: &[f64], b: &mut [f64]) -> bool {
    assert!(a.len() == N * N && b.len() == N);
    let mut f = [[0.0; N]; N];
    for (col, src) in f.iter_mut().zip(a.chunks_exact(N)) {
        col.copy_from_slice(src);
    }
    let mut inv_d = [0.0; N];
    // f[j][i] is row i of column j.
    for j in 0..N {
        let (head, tail) = f.split_at_mut(j + 1);
        let col_j = &mut head[j];
        let pivot = col_j[j];
        if pivot.is_nan() || pivot <= 0.0 {
            return false;
        }
        let inv = 1.0 / pivot;
        inv_d[j] = inv;
        // With the forward substitution L z = b folded in (z_j = b_j is final here), so that
        // its dependency chain runs alongside the factorisation's.
        let z_j = b[j];
        for (k, col_k) in ((j + 1)..N).zip(tail.iter_mut()) {
            let l_kj = col_j[k] * inv;
            for (x, c) in col_k[k..].iter_mut().zip(&col_j[k..]) {
                *x -= c * l_kj;
            }
            b[k] -= l_kj * z_j;
        }
        for x in &mut col_j[j + 1..] {
            *x *= inv;
        }
    }
    for (bj, inv) in b.iter_mut().zip(&inv_d) {
        *bj *= inv;
    }
    // L^T x = y from the last row: x_j is final once the rows below have been substituted, and
    // is then eliminated from the rows above (a short dependency chain from row to row).
    for j in (1..N).rev() {
        let xj = b[j];
        for (i, col_i) in f.iter().enumerate().take(j) {
            b[i] -= col_i[j] * xj;
        }
    }
    true
}

/// `L D L^T` factorisation of a symmetric matrix in place (the square-root-free Cholesky
/// factorisation): `a` is an `n x n` column-major matrix of which the lower triangle is read;
/// its strict lower triangle is overwritten by the unit lower factor L and `inv_d` receives
/// `1 / D_jj`. Right-looking: each pivot's column updates the trailing columns at once, which
/// keeps the dependency chain from one pivot to the next short. Returns false if a pivot is
/// not positive (A not positive definite, or not finite); A is positive definite exactly when
/// every pivot is, as for the Cholesky factorisation (`D_jj = L_jj^2` of that).
fn ldlt_in_place(a: &mut [f64], inv_d: &mut [f64], n: usize) -> bool {
    assert!(a.len() == n * n && inv_d.len() == n);
    for j in 0..n {
        let (head, tail) = a.split_at_mut((j + 1) * n);
        let col_j = &mut head[j * n..];
        let pivot = col_j[j];
        if pivot.is_nan() || pivot <= 0.0 {
            return false;
        }
        let inv = 1.0 / pivot;
        inv_d[j] = inv;
        // a_ik -= a_ij a_kj / d_j for the trailing columns k > j, rows i >= k.
        for (k, col_k) in ((j + 1)..n).zip(tail.chunks_exact_mut(n)) {
            let l_kj = col_j[k] * inv;
            for (x, c) in col_k[k..].iter_mut().zip(&col_j[k..]) {
                *x -= c * l_kj;
            }
        }
        for x in &mut col_j[j + 1..] {
            *x *= inv;
        }
    }
    true
}

/// Solves `L D L^T x = b` in place (`b` becomes x) with the factor of [`ldlt_in_place`].
fn ldlt_solve_in_place(l: &[f64], inv_d: &[f64], n: usize, b: &mut [f64]) {
    assert!(l.len() == n * n && inv_d.len() == n && b.len() == n);
    // L z = b, column by column.
    for j in 0..n {
        let bj = b[j];
        for (bi, lij) in b[j + 1..].iter_mut().zip(&l[j * n + j + 1..(j + 1) * n]) {
            *bi -= lij * bj;
        }
    }
    // D y = z.
    for (bj, inv) in b.iter_mut().zip(inv_d) {
        *bj *= inv;
    }
    // L^T x = y from the last row, as in `solve_spd_fixed`.
    for j in (1..n).rev() {
        let xj = b[j];
        for i in 0..j {
            b[i] -= l[i * n + j] * xj;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Params;
    use crate::model::kinematics::backbone_position;

    /// M, the velocity-product force and N agree with their defining sums over the points
    /// (`sum m_k J_k^T J_k`, `sum m_k J_k^T dJ_k/dt q'`, `dU_e/dq - sum m_k g J_k,z^T`) for runs of
    /// every length: 1 to 5 and 8 points per segment, a split chain, and mass points out of order.
    #[test]
    fn mass_matrix_loop_matches_point_sums() {
        let p = Params::default_arm();
        let mut models = Vec::new();
        for count in [1, 2, 3, 4, 5, 8] {
            let mut plant = p.plant.clone();
            plant.mass_points_per_segment = count;
            models.push(ArmModel::plant(&p.arm, &plant));
        }
        models.push(ArmModel::controller(&p.arm));
        models.push(ArmModel::plant(&p.arm, &p.plant).split(1, 0.3));
        let mut shuffled = ArmModel::plant(&p.arm, &p.plant);
        shuffled.mass_points.swap(1, 9);
        shuffled.mass_points.swap(4, 14);
        models.push(shuffled);
        for model in models {
            let n = model.coords();
            let mut dy = Dynamics::new(model.clone(), DVector::zeros(n), &[]);
            let q = DVector::from_fn(n, |i, _| {
                if i % 3 == 0 {
                    0.11 + 0.003 * i as f64
                } else {
                    0.25 * (i as f64 * 0.9).sin()
                }
            });
            let qd = DVector::from_fn(n, |i, _| 0.4 * (i as f64 * 1.3).cos());
            dy.evaluate(&q, &qd);
            let mut m_ref = DMatrix::zeros(n, n);
            let mut vf_ref = DVector::zeros(n);
            let mut sl_ref = DVector::zeros(n);
            model.elastic_force(&q, &mut sl_ref);
            for (k, (_, m)) in model.mass_points.iter().enumerate() {
                let j = dy.kin.jacobian(k).into_owned();
                m_ref += j.transpose() * &j * *m;
                vf_ref += j.transpose() * dy.kin.bias_accelerations[k] * *m;
                sl_ref -= j.row(2).transpose() * (*m * model.gravity_m_s2);
            }
            let close = |a: &[f64], b: &[f64]| {
                let scale = b.iter().fold(0.0, |m: f64, x| m.max(x.abs()));
                a.iter().zip(b).all(|(x, y)| (x - y).abs() <= 1e-14 * scale)
            };
            let points = model.mass_points.len();
            assert!(
                close(dy.mass_matrix.as_slice(), m_ref.as_slice()),
                "M, {points} points"
            );
            assert_eq!(dy.mass_matrix, dy.mass_matrix.transpose(), "M is symmetric");
            assert!(
                close(dy.velocity_force.as_slice(), vf_ref.as_slice()),
                "velocity force, {points} points"
            );
            assert!(
                close(dy.static_load.as_slice(), sl_ref.as_slice()),
                "static load, {points} points"
            );
        }
    }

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

    /// The in-place `L D L^T` solve agrees with nalgebra's Cholesky solve (fixed and dynamic
    /// sizes) and rejects matrices that are not positive definite.
    #[test]
    fn in_place_ldlt_matches_nalgebra() {
        for n in [6, 7, 12] {
            let b = DMatrix::from_fn(n, n, |i, j| ((i * 7 + j * 3) as f64 * 0.37).sin());
            let a = &b * b.transpose() + DMatrix::identity(n, n) * 0.1;
            let rhs = DVector::from_fn(n, |i, _| (i as f64).cos());
            let reference = a.clone().cholesky().expect("SPD").solve(&rhs);
            let mut inv = vec![0.0; n];
            let solve = |m: &DMatrix<f64>, inv: &mut [f64], x: &mut DVector<f64>| {
                let mut factor = m.as_slice().to_vec();
                let (f, x) = (factor.as_mut_slice(), x.as_mut_slice());
                let mut y = x.to_vec();
                let dynamic = solve_spd(f, inv, n, x);
                let fixed = match n {
                    12 => solve_spd_fixed::<12>(m.as_slice(), &mut y),
                    6 => solve_spd_fixed::<6>(m.as_slice(), &mut y),
                    _ => dynamic,
                };
                assert_eq!(dynamic, fixed);
                if dynamic && (n == 12 || n == 6) {
                    assert!(x.iter().zip(&y).all(|(a, b)| a == b), "fixed = dynamic");
                }
                dynamic
            };
            let mut x = rhs.clone();
            assert!(solve(&a, &mut inv, &mut x));
            assert!(
                (&x - &reference).norm() < 1e-12 * reference.norm(),
                "n = {n}"
            );
            let mut indefinite = a.clone();
            indefinite[(3, 3)] = -1.0;
            assert!(!solve(&indefinite, &mut inv, &mut rhs.clone()));
            let mut nan = a.clone();
            nan[(0, 0)] = f64::NAN;
            assert!(!solve(&nan, &mut inv, &mut rhs.clone()));
        }
    }
}
