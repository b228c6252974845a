//! Contact with known obstacles in the static model (paper section 2.2; shared/docs/model.md,
//! section 2.5).
//!
//! 1. Detection (paper Fig. 3): the arm is a string of spheres of radius r_s along its
//!    backbone; [`detect_contact`] tests a configuration's spheres against the obstacles and
//!    reports the deepest overlap: segment a, arc fraction s_c and the contact point X_j1 on the
//!    obstacle. Along a path, the first overlap counts ([`first_contact_along`]): between the
//!    last shape without overlap and the first with one, the sweep is refined by bisection to
//!    the shape that just touches, and its touch gives X_j1, a and s_c, kept while the path's
//!    shapes keep overlapping (the feedforward stage does this).
//! 2. The contact-aware equilibrium (paper Fig. 4, eqs. 11-12 made sound): segment a is split
//!    at s_c into a front and a rear arc, each of constant curvature, driven by the same three
//!    chambers. Unknowns: the (n+1)-arc configuration, the six pressures and the normal force
//!    lambda >= 0 along the obstacle normal at the split point X_j2. Residuals: equilibrium of
//!    every arc `N(q) = A p + J_c^T lambda n`, tip at X_d (eq. 12), X_j2 at distance r_s from the
//!    obstacle surface (eq. 11), and a small regularisation of the pressures towards the
//!    non-contact feedforward (the chain is redundant). Solved by Levenberg-Marquardt with a
//!    forward-difference Jacobian, lambda projected onto lambda >= 0.

use nalgebra::{DMatrix, DVector, Vector3};

use super::arm::{ArmModel, Statics};
use super::kinematics::{BackbonePoint, Kinematics, backbone_position};
use super::obstacle::Obstacle;

/// Backbone spheres tested per segment by the detection sweep.
pub const DETECTION_SAMPLES_PER_SEGMENT: usize = 24;

/// An overlap of the arm's backbone spheres with an obstacle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ContactPoint {
    /// Index of the obstacle.
    pub obstacle: usize,
    /// Segment a that touches (0-based from the base).
    pub segment: usize,
    /// Arc fraction s_c of the touch along segment a.
    pub fraction: f64,
    /// Contact point X_j1 on the obstacle surface, m.
    pub surface_point_m: Vector3<f64>,
    /// Outward obstacle normal at X_j1.
    pub normal: Vector3<f64>,
    /// Overlap depth of the sphere, m.
    pub depth_m: f64,
}

/// Tests the backbone spheres (radius `radius`) of configuration `q` against `obstacles` and
/// returns the deepest overlap, if any (paper Fig. 3).
pub fn detect_contact(
    q: &DVector<f64>,
    radius: f64,
    obstacles: &[Obstacle],
) -> Option<ContactPoint> {
    let n = q.len() / 3;
    let mut best: Option<ContactPoint> = None;
    for segment in 0..n {
        for k in 1..=DETECTION_SAMPLES_PER_SEGMENT {
            let fraction = k as f64 / DETECTION_SAMPLES_PER_SEGMENT as f64;
            let x = backbone_position(q, BackbonePoint { segment, fraction });
            for (i, ob) in obstacles.iter().enumerate() {
                if let Some(pen) = ob.sphere_penetration(&x, radius)
                    && best.is_none_or(|b| pen.depth > b.depth_m)
                {
                    best = Some(ContactPoint {
                        obstacle: i,
                        segment,
                        fraction,
                        surface_point_m: pen.surface_point,
                        normal: pen.normal,
                        depth_m: pen.depth,
                    });
                }
            }
        }
    }
    best
}

/// Bisection steps of [`first_contact_along`]: the touching shape to 2^-30 of the step.
const SWEEP_BISECTIONS: usize = 30;

/// The first overlap along the sweep from `q_free` (no overlap) to `q_touch` (overlap) in
/// configuration space, `q(u) = q_free + u (q_touch - q_free)`, u in [0, 1]: the overlap of the
/// shape at the smallest u that overlaps, found by bisection (paper Fig. 3: the first touch of
/// the shapes swept along the desired path). `None` if `q_touch` does not overlap; if `q_free`
/// already overlaps, its own overlap.
pub fn first_contact_along(
    q_free: &DVector<f64>,
    q_touch: &DVector<f64>,
    radius: f64,
    obstacles: &[Obstacle],
) -> Option<ContactPoint> {
    if q_free.len() != q_touch.len() {
        return detect_contact(q_touch, radius, obstacles);
    }
    if let Some(c) = detect_contact(q_free, radius, obstacles) {
        return Some(c);
    }
    let mut hit = detect_contact(q_touch, radius, obstacles)?;
    let (mut lo, mut hi) = (0.0, 1.0);
    for _ in 0..SWEEP_BISECTIONS {
        let mid = 0.5 * (lo + hi);
        let q = q_free + (q_touch - q_free) * mid;
        match detect_contact(&q, radius, obstacles) {
            Some(c) => {
                hit = c;
                hi = mid;
            }
            None => lo = mid,
        }
    }
    Some(hit)
}

/// Result of the contact-aware equilibrium solve.
#[derive(Debug, Clone)]
pub struct ContactSolution {
    /// Configuration of the (n+1)-arc chain.
    pub q_split: DVector<f64>,
    /// The same shape as an n-segment configuration (the two arcs of segment a merged: lengths
    /// and bending coordinates added), for warm starts.
    pub q_merged: DVector<f64>,
    /// Chamber pressures, Pa.
    pub pressures_pa: DVector<f64>,
    /// Normal contact force lambda, N (>= 0).
    pub normal_force_n: f64,
    /// Contact point on the obstacle, m.
    pub surface_point_m: Vector3<f64>,
    /// |tip - X_d|, m.
    pub tip_residual_m: f64,
    /// |distance(X_j2, obstacle) - r_s|, m.
    pub gap_residual_m: f64,
    /// Largest equilibrium residual, N or N m.
    pub equilibrium_residual: f64,
    /// True if all residuals reached their tolerances.
    pub converged: bool,
    /// Iterations used.
    pub iterations: usize,
}

/// Weight of the pressure regularisation (relative to residuals scaled to mm and to the arm's
/// weight).
const REGULARISATION: f64 = 1e-3;

/// The contact-aware static solver on the controller's model.
#[derive(Debug, Clone)]
pub struct ContactStatics {
    base: ArmModel,
    max_iterations: usize,
}

struct Problem<'a> {
    st: Statics,
    split_kin: Kinematics,
    a_mat: DMatrix<f64>,
    target: Vector3<f64>,
    obstacle: &'a Obstacle,
    radius: f64,
    p_ref: DVector<f64>,
    split_segment: usize,
    nq: usize,
    np: usize,
    force_scale: DVector<f64>,
    pressure_scale: f64,
    weight_n: f64,
}

impl Problem<'_> {
    fn residual(&mut self, z: &DVector<f64>) -> DVector<f64> {
        let (nq, np) = (self.nq, self.np);
        let q = z.rows(0, nq).into_owned();
        let p = z.rows(nq, np).into_owned();
        let lambda = z[nq + np] * self.weight_n;
        self.st.update(&q);
        self.split_kin.update(&q, None);
        let xs = self.split_kin.positions[0];
        let normal = self.obstacle.outward_normal(&xs);
        let gap = self.obstacle.signed_distance(&xs) - self.radius;
        let mut eq = self.st.static_load() - &self.a_mat * &p;
        eq.gemv_tr(-lambda, &self.split_kin.jacobian(0), &normal, 1.0);
        let mut r = DVector::zeros(nq + 3 + 1 + np);
        for i in 0..nq {
            r[i] = eq[i] / self.force_scale[i];
        }
        let tip = self.st.tip() - self.target;
        for i in 0..3 {
            r[nq + i] = tip[i] / 1e-3;
        }
        r[nq + 3] = gap / 1e-3;
        let w = REGULARISATION.sqrt();
        for j in 0..np {
            r[nq + 4 + j] = w * (p[j] - self.p_ref[j]) / self.pressure_scale;
        }
        r
    }
}

impl ContactStatics {
    /// A solver on the controller's model.
    pub fn new(model: ArmModel, max_iterations: usize) -> Self {
        Self {
            base: model,
            max_iterations,
        }
    }

    /// Solves the contact-aware equilibrium for tip target `target` with the contact `contact`
    /// against `obstacle`, starting from the non-contact solution `(q0, p0)`.
    pub fn solve(
        &self,
        target: &Vector3<f64>,
        contact: &ContactPoint,
        obstacle: &Obstacle,
        q0: &DVector<f64>,
        p0: &DVector<f64>,
    ) -> ContactSolution {
        let a = contact.segment;
        let sc = contact.fraction.clamp(0.05, 0.95);
        let model = self.base.split(a, sc);
        let nq = model.coords();
        let np = model.chambers();
        // Initial split configuration: the arcs of segment a share its curvature.
        let mut q = DVector::zeros(nq);
        for i in 0..self.base.segments {
            let dst = if i > a { i + 1 } else { i };
            if i == a {
                for c in 0..3 {
                    q[3 * a + c] = q0[3 * i + c] * sc;
                    q[3 * (a + 1) + c] = q0[3 * i + c] * (1.0 - sc);
                }
            } else {
                for c in 0..3 {
                    q[3 * dst + c] = q0[3 * i + c];
                }
            }
        }
        let weight_n = model.total_mass_kg() * model.gravity_m_s2.max(1.0);
        let force_scale = DVector::from_fn(nq, |i, _| {
            if i % 3 == 0 {
                weight_n
            } else {
                weight_n * model.natural_length_m[i / 3].max(0.05)
            }
        });
        let mut prob = Problem {
            split_kin: Kinematics::new(model.segments, vec![BackbonePoint::segment_tip(a)]),
            a_mat: model.pressure_matrix(),
            st: Statics::new(model.clone()),
            target: *target,
            obstacle,
            radius: model.contact_radius_m,
            p_ref: p0.clone(),
            split_segment: a,
            nq,
            np,
            force_scale,
            pressure_scale: model.p_max_pa - model.p_min_pa,
            weight_n,
        };
        let nz = nq + np + 1;
        let mut z = DVector::zeros(nz);
        z.rows_mut(0, nq).copy_from(&q);
        z.rows_mut(nq, np).copy_from(p0);
        // Variable scales for the finite differences and the damping.
        let scale = DVector::from_fn(nz, |i, _| {
            if i < nq {
                if i % 3 == 0 { 0.05 } else { 0.2 }
            } else if i < nq + np {
                1e5
            } else {
                1.0
            }
        });
        let (p_min, p_max) = (model.p_min_pa, model.p_max_pa);
        let project = |z: &mut DVector<f64>| {
            for j in 0..np {
                z[nq + j] = z[nq + j].clamp(p_min, p_max);
            }
            z[nq + np] = z[nq + np].max(0.0);
            for i in 0..nq / 3 {
                z[3 * i] = z[3 * i].max(1e-3);
            }
        };
        let mut r = prob.residual(&z);
        let mut mu = 1e-3;
        let mut iterations = 0;
        for it in 0..self.max_iterations {
            iterations = it + 1;
            let f0 = r.norm_squared();
            // Forward-difference Jacobian in scaled variables.
            let mut jac = DMatrix::zeros(r.len(), nz);
            for c in 0..nz {
                let h = 1e-7 * scale[c];
                let mut zp = z.clone();
                zp[c] += h;
                let rp = prob.residual(&zp);
                jac.set_column(c, &((rp - &r) * (scale[c] / h)));
            }
            let g_full = jac.transpose() * &r;
            // Bounded variables (pressures at a limit, lambda at 0) whose descent direction
            // points out of the box are held this iteration.
            let held = |c: usize| -> bool {
                if c >= nq && c < nq + np {
                    (z[c] <= p_min && g_full[c] > 0.0) || (z[c] >= p_max && g_full[c] < 0.0)
                } else if c == nq + np {
                    z[c] <= 0.0 && g_full[c] > 0.0
                } else {
                    false
                }
            };
            let free: Vec<usize> = (0..nz).filter(|&c| !held(c)).collect();
            let jf = DMatrix::from_fn(r.len(), free.len(), |i, k| jac[(i, free[k])]);
            let g = jf.transpose() * &r;
            let hm = jf.transpose() * &jf;
            let mut accepted = false;
            for _ in 0..20 {
                let mut hd = hm.clone();
                for d in 0..free.len() {
                    hd[(d, d)] += mu * (1.0 + hm[(d, d)]);
                }
                let Some(ch) = hd.cholesky() else {
                    mu *= 10.0;
                    continue;
                };
                let dzf = -ch.solve(&g);
                let mut zt = z.clone();
                for (k, &c) in free.iter().enumerate() {
                    zt[c] += dzf[k] * scale[c];
                }
                project(&mut zt);
                if zt.iter().any(|v| !v.is_finite()) {
                    mu *= 10.0;
                    continue;
                }
                let rt = prob.residual(&zt);
                if rt.norm_squared() < f0 {
                    z = zt;
                    r = rt;
                    mu = (mu / 5.0).max(1e-12);
                    accepted = true;
                    break;
                }
                mu *= 10.0;
            }
            if !accepted || f0 - r.norm_squared() < 1e-14 * f0.max(1e-300) {
                break;
            }
        }
        let q = z.rows(0, nq).into_owned();
        let p = z.rows(nq, np).into_owned();
        let r = prob.residual(&z);
        let eq_res = (0..nq)
            .map(|i| (r[i] * prob.force_scale[i]).abs())
            .fold(0.0, f64::max);
        let tip_res = Vector3::new(r[nq], r[nq + 1], r[nq + 2]).norm() * 1e-3;
        let gap_res = r[nq + 3].abs() * 1e-3;
        prob.split_kin.update(&q, None);
        let surface = obstacle.closest_surface_point(&prob.split_kin.positions[0]);
        let mut merged = DVector::zeros(self.base.coords());
        for i in 0..self.base.segments {
            for c in 0..3 {
                merged[3 * i + c] = if i < a {
                    q[3 * i + c]
                } else if i == a {
                    q[3 * a + c] + q[3 * (a + 1) + c]
                } else {
                    q[3 * (i + 1) + c]
                };
            }
        }
        let _ = prob.split_segment;
        ContactSolution {
            converged: tip_res < 1e-6 && gap_res < 1e-6 && eq_res < 1e-4,
            normal_force_n: z[nq + np] * weight_n,
            q_split: q,
            q_merged: merged,
            pressures_pa: p,
            surface_point_m: surface,
            tip_residual_m: tip_res,
            gap_residual_m: gap_res,
            equilibrium_residual: eq_res,
            iterations,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Params;
    use crate::model::kinematics::tip_position;
    use crate::model::statics::InverseStatics;

    fn capsule() -> Obstacle {
        Obstacle::Capsule {
            a: Vector3::new(-0.16, -0.3, 0.40),
            b: Vector3::new(-0.16, 0.3, 0.40),
            radius: 0.02,
        }
    }

    /// The non-contact shape for the collide target overlaps the capsule (the collide run must
    /// really make contact: shared/docs/model.md, section 2.5), and the straight start pose does
    /// not.
    #[test]
    fn collide_path_runs_into_the_capsule() {
        let p = Params::default_arm();
        let model = ArmModel::controller(&p.arm);
        let mut inv = InverseStatics::new(model.clone(), p.feedforward.clone());
        let start = inv.solve(&Vector3::new(0.0, 0.0, 0.56), &model.straight(0.56));
        assert!(detect_contact(&start.q, p.arm.contact_radius_m, &[capsule()]).is_none());
        let goal = inv.solve(&Vector3::new(-0.2, 0.0, 0.53), &start.q);
        let c = detect_contact(&goal.q, p.arm.contact_radius_m, &[capsule()]).expect("contact");
        assert!(c.depth_m > 0.01, "{c:?}");
        assert!((c.surface_point_m.x + 0.16).abs() < 0.03, "{c:?}");
    }

    /// The sweep reports the first touch along the path, not the deepest overlap of the last
    /// shape: from the straight start pose to the collide target's shape, the touching shape's
    /// overlap is (almost) zero deep and touches the capsule elsewhere than the final shape's
    /// deepest overlap.
    #[test]
    fn sweep_reports_the_first_touch_along_the_path() {
        let p = Params::default_arm();
        let model = ArmModel::controller(&p.arm);
        let mut inv = InverseStatics::new(model.clone(), p.feedforward.clone());
        let start = inv.solve(&Vector3::new(0.0, 0.0, 0.56), &model.straight(0.56));
        let goal = inv.solve(&Vector3::new(-0.2, 0.0, 0.53), &start.q);
        let r = p.arm.contact_radius_m;
        let obs = [capsule()];
        let deepest = detect_contact(&goal.q, r, &obs).expect("contact");
        let first = first_contact_along(&start.q, &goal.q, r, &obs).expect("contact");
        assert!(first.depth_m < 1e-6, "{first:?}");
        assert!(deepest.depth_m > 0.01);
        // The arm rolls onto the capsule: the first touch is elsewhere on its surface.
        assert!(
            (first.normal - deepest.normal).norm() > 0.1
                && (first.surface_point_m - deepest.surface_point_m).norm() > 3e-3,
            "{first:?} vs {deepest:?}"
        );
        // No overlap at the end: none; overlap at the start: the start's own.
        assert!(first_contact_along(&start.q, &start.q, r, &obs).is_none());
        let again = first_contact_along(&goal.q, &start.q, r, &obs).expect("contact");
        assert_eq!(again, deepest);
    }

    /// The contact-aware solve satisfies its equations: tip at X_d, the split point at r_s from
    /// the obstacle, equilibrium of every arc with a pushing (lambda > 0) normal force, and
    /// pressures inside the limits.
    #[test]
    fn contact_aware_solve_satisfies_its_residuals() {
        let p = Params::default_arm();
        let model = ArmModel::controller(&p.arm);
        let mut inv = InverseStatics::new(model.clone(), p.feedforward.clone());
        let target = Vector3::new(-0.2, 0.0, 0.53);
        let nc = inv.solve(&target, &model.straight(0.56));
        let ob = capsule();
        let touch = detect_contact(&nc.q, p.arm.contact_radius_m, std::slice::from_ref(&ob))
            .expect("contact");
        let solver = ContactStatics::new(model.clone(), 100);
        let sol = solver.solve(&target, &touch, &ob, &nc.q, &nc.pressures_pa);
        assert!(sol.converged, "{sol:?}");
        assert!(
            sol.tip_residual_m < 1e-6 && sol.gap_residual_m < 1e-6,
            "{sol:?}"
        );
        assert!(sol.normal_force_n > 0.1, "the obstacle pushes: {sol:?}");
        for pr in sol.pressures_pa.iter() {
            assert!(*pr >= p.arm.p_min_pa && *pr <= p.arm.p_max_pa);
        }
        // Independent check of the tip through the merged n-segment shape: merging two arcs of
        // different curvature is not exact, so only the split chain's own kinematics is exact.
        let split = model.split(touch.segment, touch.fraction.clamp(0.05, 0.95));
        let mut st = Statics::new(split);
        st.update(&sol.q_split);
        assert!((st.tip() - target).norm() < 1e-6);
        let _ = tip_position(&sol.q_merged);
    }

    /// Splitting a segment keeps the chain's statics: a straight split chain has the same tip
    /// and the same elastic energy as the unsplit one at the same shape.
    #[test]
    fn split_preserves_shape_and_energy() {
        let p = Params::default_arm();
        let model = ArmModel::controller(&p.arm);
        let q = DVector::from_vec(vec![0.27, 0.3, -0.1, 0.28, -0.2, 0.05]);
        let f = 0.4;
        let split = model.split(0, f);
        let qs = DVector::from_vec(vec![
            0.27 * f,
            0.3 * f,
            -0.1 * f,
            0.27 * (1.0 - f),
            0.3 * (1.0 - f),
            -0.1 * (1.0 - f),
            0.28,
            -0.2,
            0.05,
        ]);
        assert!((tip_position(&q) - tip_position(&qs)).norm() < 1e-12);
        assert!((model.elastic_energy(&q) - split.elastic_energy(&qs)).abs() < 1e-12);
        assert_eq!(split.segment_section, vec![0, 0, 1]);
        assert!((split.total_mass_kg() - model.total_mass_kg()).abs() < 1e-12);
    }
}
