//! The arm as a chain of constant-curvature segments with elastic, gravity and pressure forces
//! (shared/docs/model.md, sections 2.2, 2.3 and 2.10): the part shared by the controller's model
//! and the plant.
//!
//! Potential energy per segment with natural length `l0_i` (eq. 7 corrected: shared/docs/model.md,
//! section 2.3 and section 3 item 3):
//!
//! ```text
//! U_e = 1/2 k_a (l - l0)^2 + 1/2 k_b theta^2,   k_a = 3 E A_s / l0,   k_b = E I / l0
//! U_g = - sum_k m_k g z_k(q)
//! N(q) = dU_e/dq + dU_g/dq
//! ```
//!
//! A physical section split into several model segments drives all of them with the same three
//! pressures; its natural length and stiffnesses are split accordingly (springs in series).

use nalgebra::{DMatrix, DVector, Vector3};

use super::actuation::ChamberActuation;
use super::kinematics::{BackbonePoint, COORDS_PER_SEGMENT, Kinematics};
use crate::config::{ArmParams, PlantParams};

/// Chambers per section.
pub const CHAMBERS_PER_SECTION: usize = 3;

/// The mechanical model of an arm discretised into `segments` constant-curvature segments.
#[derive(Debug, Clone)]
pub struct ArmModel {
    /// Number of model segments n.
    pub segments: usize,
    /// Model segments per physical section (they share its chambers); 0 if the split is uneven
    /// (a contact-split chain).
    pub segments_per_section: usize,
    /// The section whose chambers drive each segment.
    pub segment_section: Vec<usize>,
    /// Natural length l0 of each segment, m.
    pub natural_length_m: Vec<f64>,
    /// Axial stiffness k_a = 3 E A_s / l0 of each segment, N/m.
    pub axial_stiffness_n_per_m: Vec<f64>,
    /// Bending stiffness k_b = E I / l0 of each segment, N m/rad.
    pub bending_stiffness_n_m_per_rad: Vec<f64>,
    /// Point masses: where they sit on the backbone and their mass (kg).
    pub mass_points: Vec<(BackbonePoint, f64)>,
    /// Gravitational acceleration along +z, m/s^2.
    pub gravity_m_s2: f64,
    /// Chamber actuation of one section (the same for every section).
    pub actuation: ChamberActuation,
    /// Lowest chamber pressure, Pa.
    pub p_min_pa: f64,
    /// Highest chamber pressure, Pa.
    pub p_max_pa: f64,
    /// Arm cross-section radius r_s (contact), m.
    pub contact_radius_m: f64,
}

impl ArmModel {
    fn build(arm: &ArmParams, per_section: usize, mass_points_per_segment: Option<usize>) -> Self {
        let segments = arm.sections * per_section;
        let l0 = arm.section_natural_length_m / per_section as f64;
        // The controller's model (lumped masses) takes the effective values of
        // `[arm.controller_model]` where given; the plant never does.
        let own = mass_points_per_segment
            .is_none()
            .then_some(arm.controller_model.as_ref())
            .flatten();
        let per_section_value = |values: Option<&Vec<f64>>, default: f64, s: usize| {
            values.and_then(|v| v.get(s)).copied().unwrap_or(default)
        };
        let section_of = |i: usize| i / per_section;
        let modulus = |i: usize| {
            per_section_value(
                own.and_then(|c| c.elastic_modulus_pa.as_ref()),
                arm.elastic_modulus_pa,
                section_of(i),
            )
        };
        let solid_area = |i: usize| {
            per_section_value(
                own.and_then(|c| c.solid_area_m2.as_ref()),
                arm.solid_area_m2,
                section_of(i),
            )
        };
        let k_a: Vec<f64> = (0..segments)
            .map(|i| 3.0 * modulus(i) * solid_area(i) / l0)
            .collect();
        let k_b: Vec<f64> = (0..segments)
            .map(|i| modulus(i) * arm.bending_inertia_m4 / l0)
            .collect();
        let mut mass_points = Vec::new();
        match mass_points_per_segment {
            // Paper eq. 8: m/n lumped at each segment's tip.
            None => match own.and_then(|c| c.mass_fractions.as_ref()) {
                None => {
                    for i in 0..segments {
                        mass_points
                            .push((BackbonePoint::segment_tip(i), arm.mass_kg / segments as f64));
                    }
                }
                // Section s's fraction of the mass, split evenly over its segments' tips.
                Some(fractions) => {
                    for i in 0..segments {
                        let f = fractions.get(section_of(i)).copied().unwrap_or(0.0);
                        mass_points.push((
                            BackbonePoint::segment_tip(i),
                            arm.mass_kg * f / per_section as f64,
                        ));
                    }
                }
            },
            // The plant (shared/docs/model.md, section 2.3): `count` points per segment at arc
            // fractions (k - 1/2)/count.
            Some(count) => {
                let m = arm.mass_kg / (segments * count) as f64;
                for segment in 0..segments {
                    for k in 0..count {
                        let fraction = (k as f64 + 0.5) / count as f64;
                        mass_points.push((BackbonePoint { segment, fraction }, m));
                    }
                }
            }
        }
        let actuation =
            ChamberActuation::new(arm.chamber_radius_m, arm.beta_rad(), arm.chamber_area_m2)
                .unwrap_or_else(|| {
                    // Validated in config: the chambers span the cross-section.
                    panic!(
                        "chamber matrix B is singular for angles {:?}",
                        arm.chamber_angles_deg
                    )
                });
        Self {
            segments,
            segments_per_section: per_section,
            segment_section: (0..segments).map(|i| i / per_section).collect(),
            natural_length_m: vec![l0; segments],
            axial_stiffness_n_per_m: k_a,
            bending_stiffness_n_m_per_rad: k_b,
            mass_points,
            gravity_m_s2: arm.gravity_m_s2,
            actuation,
            p_min_pa: arm.p_min_pa,
            p_max_pa: arm.p_max_pa,
            contact_radius_m: arm.contact_radius_m,
        }
    }

    /// The controller's model: one segment per section, the mass lumped at the segment tips
    /// (the paper's n = 2 with eq. 8).
    pub fn controller(arm: &ArmParams) -> Self {
        Self::build(arm, 1, None)
    }

    /// The controller's model with `per_section` segments per section (scaling studies).
    pub fn controller_with_segments(arm: &ArmParams, per_section: usize) -> Self {
        Self::build(arm, per_section, None)
    }

    /// The plant's model (shared/docs/model.md, sections 2.3 and 2.10): `segments_per_section`
    /// segments per section, the mass spread over `mass_points_per_segment` points per segment.
    pub fn plant(arm: &ArmParams, plant: &PlantParams) -> Self {
        Self::build(
            arm,
            plant.segments_per_section,
            Some(plant.mass_points_per_segment),
        )
    }

    /// The arm with its mass spread along the backbone: `per_section` segments per section,
    /// `points` equal point masses per segment at arc fractions (k - 1/2)/points, the
    /// datasheet's modulus (no `[arm.controller_model]`).
    pub fn distributed(arm: &ArmParams, per_section: usize, points: usize) -> Self {
        Self::build(arm, per_section.max(1), Some(points.max(1)))
    }

    /// Number of generalised coordinates 3n.
    pub fn coords(&self) -> usize {
        COORDS_PER_SEGMENT * self.segments
    }

    /// Number of sections.
    pub fn sections(&self) -> usize {
        self.segment_section.iter().max().map_or(0, |s| s + 1)
    }

    /// Number of chambers (3 per section).
    pub fn chambers(&self) -> usize {
        CHAMBERS_PER_SECTION * self.sections()
    }

    /// Section that drives segment `segment`.
    pub fn section_of(&self, segment: usize) -> usize {
        self.segment_section[segment]
    }

    /// This chain with segment `segment` split at arc fraction `fraction` into a front and a
    /// rear arc of constant curvature each, driven by the same chambers (paper Fig. 4). The
    /// arcs' natural lengths split in proportion and their stiffnesses scale inversely (springs
    /// in series); a point mass on the split segment moves to the arc that holds its fraction.
    pub fn split(&self, segment: usize, fraction: f64) -> ArmModel {
        assert!(
            segment < self.segments && fraction > 0.0 && fraction < 1.0,
            "split inside a segment"
        );
        let mut m = self.clone();
        let l0 = self.natural_length_m[segment];
        let (ka, kb) = (
            self.axial_stiffness_n_per_m[segment],
            self.bending_stiffness_n_m_per_rad[segment],
        );
        m.segments += 1;
        m.segments_per_section = 0;
        m.segment_section
            .insert(segment, self.segment_section[segment]);
        m.natural_length_m[segment] = l0 * fraction;
        m.natural_length_m
            .insert(segment + 1, l0 * (1.0 - fraction));
        m.axial_stiffness_n_per_m[segment] = ka / fraction;
        m.axial_stiffness_n_per_m
            .insert(segment + 1, ka / (1.0 - fraction));
        m.bending_stiffness_n_m_per_rad[segment] = kb / fraction;
        m.bending_stiffness_n_m_per_rad
            .insert(segment + 1, kb / (1.0 - fraction));
        for (bp, _) in m.mass_points.iter_mut() {
            if bp.segment > segment {
                bp.segment += 1;
            } else if bp.segment == segment {
                if bp.fraction <= fraction {
                    bp.fraction /= fraction;
                } else {
                    bp.segment += 1;
                    bp.fraction = (bp.fraction - fraction) / (1.0 - fraction);
                }
            }
        }
        m
    }

    /// Total mass, kg.
    pub fn total_mass_kg(&self) -> f64 {
        self.mass_points.iter().map(|(_, m)| m).sum()
    }

    /// The straight configuration with every segment at `length_fraction` of the total length
    /// `total_length_m` (equal split).
    pub fn straight(&self, total_length_m: f64) -> DVector<f64> {
        let mut q = DVector::zeros(self.coords());
        for i in 0..self.segments {
            q[3 * i] = total_length_m / self.segments as f64;
        }
        q
    }

    /// A kinematics evaluator at the mass points followed by `extra` points.
    pub fn kinematics(&self, extra: &[BackbonePoint]) -> Kinematics {
        let mut pts: Vec<BackbonePoint> = self.mass_points.iter().map(|(p, _)| *p).collect();
        pts.extend_from_slice(extra);
        Kinematics::new(self.segments, pts)
    }

    /// Elastic energy U_e(q), J.
    pub fn elastic_energy(&self, q: &DVector<f64>) -> f64 {
        (0..self.segments)
            .map(|i| {
                let dl = q[3 * i] - self.natural_length_m[i];
                let t2 = q[3 * i + 1].powi(2) + q[3 * i + 2].powi(2);
                0.5 * self.axial_stiffness_n_per_m[i] * dl * dl
                    + 0.5 * self.bending_stiffness_n_m_per_rad[i] * t2
            })
            .sum()
    }

    /// Elastic force dU_e/dq: `[k_a (l - l0), k_b ux, k_b uy]` per segment.
    pub fn elastic_force(&self, q: &DVector<f64>, out: &mut DVector<f64>) {
        for i in 0..self.segments {
            out[3 * i] = self.axial_stiffness_n_per_m[i] * (q[3 * i] - self.natural_length_m[i]);
            out[3 * i + 1] = self.bending_stiffness_n_m_per_rad[i] * q[3 * i + 1];
            out[3 * i + 2] = self.bending_stiffness_n_m_per_rad[i] * q[3 * i + 2];
        }
    }

    /// Gravity energy U_g = - sum m_k g z_k from a kinematics evaluator updated at q (its first
    /// points are the mass points), J.
    pub fn gravity_energy(&self, kin: &Kinematics) -> f64 {
        self.mass_points
            .iter()
            .enumerate()
            .map(|(k, (_, m))| -m * self.gravity_m_s2 * kin.positions[k].z)
            .sum()
    }

    /// Adds the gravity force dU_g/dq = - sum m_k g J_k,z^T to `out`.
    pub fn add_gravity_force(&self, kin: &Kinematics, out: &mut DVector<f64>) {
        let rows = kin.jacobians.nrows();
        let columns = kin.jacobians.as_slice().chunks_exact(rows);
        for (k, (bp, m)) in self.mass_points.iter().enumerate() {
            let mg = m * self.gravity_m_s2;
            // J_k is zero beyond the columns of the segments up to its own.
            let cols = (bp.segment + 1) * COORDS_PER_SEGMENT;
            for (o, column) in out.iter_mut().zip(columns.clone()).take(cols) {
                *o -= mg * column[3 * k + 2];
            }
        }
    }

    /// The static load N(q) = dU_e/dq + dU_g/dq (shared/docs/model.md, section 2.3), from a
    /// kinematics evaluator already updated at q.
    pub fn static_load(&self, q: &DVector<f64>, kin: &Kinematics, out: &mut DVector<f64>) {
        self.elastic_force(q, out);
        self.add_gravity_force(kin, out);
    }

    /// Generalised force A(p) of the chamber pressures `p` (3 per section, section-major), added
    /// to `out`.
    pub fn add_pressure_force(&self, p: &[f64], out: &mut DVector<f64>) {
        assert_eq!(p.len(), self.chambers(), "one pressure per chamber");
        for i in 0..self.segments {
            let s = self.section_of(i);
            let ps = Vector3::new(p[3 * s], p[3 * s + 1], p[3 * s + 2]);
            let tau = self.actuation.generalised_force(&ps);
            for a in 0..3 {
                out[3 * i + a] += tau[a];
            }
        }
    }

    /// The generalised pressure-force matrix `A` (3n x chambers): `A(p) = A p`.
    pub fn pressure_matrix(&self) -> DMatrix<f64> {
        let mut a = DMatrix::zeros(self.coords(), self.chambers());
        let block = self.actuation.area_m2 * self.actuation.b.transpose();
        for i in 0..self.segments {
            let s = self.section_of(i);
            a.view_mut((3 * i, 3 * s), (3, 3)).copy_from(&block);
        }
        a
    }

    /// `f_gp(q)`: the pressures that hold configuration `q` (paper section 2.1.2;
    /// shared/docs/model.md, section 2.4), given its static load `n = N(q)`: `(A_d B^T)^-1 N_i` per
    /// segment. Only defined for one segment per section (the controller's model); may be negative.
    pub fn holding_pressures(&self, static_load: &DVector<f64>) -> DVector<f64> {
        assert!(
            self.segments_per_section == 1,
            "f_gp needs one segment per section"
        );
        let mut p = DVector::zeros(self.chambers());
        for i in 0..self.segments {
            let n = Vector3::new(
                static_load[3 * i],
                static_load[3 * i + 1],
                static_load[3 * i + 2],
            );
            let pi = self.actuation.pressures_for(&n);
            for a in 0..3 {
                p[3 * i + a] = pi[a];
            }
        }
        p
    }
}

/// A reusable evaluator of the statics of one model: kinematics at the mass points (plus the
/// tip), the static load and its derivative.
#[derive(Debug, Clone)]
pub struct Statics {
    /// The model.
    pub model: ArmModel,
    kin: Kinematics,
    kin_fd: Kinematics,
    load: DVector<f64>,
    tmp: DVector<f64>,
    tmp_plus: DVector<f64>,
    jty_plus: DVector<f64>,
}

impl Statics {
    /// An evaluator for `model`.
    pub fn new(model: ArmModel) -> Self {
        let tip = [BackbonePoint::segment_tip(model.segments - 1)];
        let kin = model.kinematics(&tip);
        // The same points: the perturbed tip Jacobians give the tip's curvature.
        let kin_fd = model.kinematics(&tip);
        let n = model.coords();
        Self {
            model,
            kin,
            kin_fd,
            load: DVector::zeros(n),
            tmp: DVector::zeros(n),
            tmp_plus: DVector::zeros(n),
            jty_plus: DVector::zeros(n),
        }
    }

    /// Index of the tip among the evaluated points.
    fn tip_index(&self) -> usize {
        self.model.mass_points.len()
    }

    /// Updates kinematics and the static load at `q`.
    pub fn update(&mut self, q: &DVector<f64>) {
        self.kin.update(q, None);
        self.model.static_load(q, &self.kin, &mut self.load);
    }

    /// N(q) after [`Statics::update`].
    pub fn static_load(&self) -> &DVector<f64> {
        &self.load
    }

    /// Tip position after [`Statics::update`], m.
    pub fn tip(&self) -> Vector3<f64> {
        self.kin.positions[self.tip_index()]
    }

    /// Tip Jacobian (3 x 3n) after [`Statics::update`].
    pub fn tip_jacobian(&self) -> nalgebra::DMatrixView<'_, f64> {
        self.kin.jacobian(self.tip_index())
    }

    /// Total potential energy U_e + U_g after [`Statics::update`], J.
    pub fn potential_energy(&self, q: &DVector<f64>) -> f64 {
        self.model.elastic_energy(q) + self.model.gravity_energy(&self.kin)
    }

    /// The stiffness dN/dq at `q` (3n x 3n, symmetric): the elastic part exactly, the gravity
    /// part by central differences of the exact gravity force (step 1e-6).
    pub fn stiffness(&mut self, q: &DVector<f64>) -> DMatrix<f64> {
        self.stiffness_and_curvature(q, None).0
    }

    /// [`Statics::stiffness`] and, with a tip force `y`, the curvature `d(J^T y)/dq` of the tip
    /// position along `y` (the Hessian of `y . f_gx(q)`, 3n x 3n, symmetric), by central
    /// differences of the exact tip Jacobian on the same perturbed kinematics (step 1e-6). The
    /// stiffness is the same with or without `y`.
    pub fn stiffness_and_curvature(
        &mut self,
        q: &DVector<f64>,
        y: Option<&Vector3<f64>>,
    ) -> (DMatrix<f64>, Option<DMatrix<f64>>) {
        let n = self.model.coords();
        let mut k = DMatrix::zeros(n, n);
        for i in 0..self.model.segments {
            k[(3 * i, 3 * i)] = self.model.axial_stiffness_n_per_m[i];
            k[(3 * i + 1, 3 * i + 1)] = self.model.bending_stiffness_n_m_per_rad[i];
            k[(3 * i + 2, 3 * i + 2)] = self.model.bending_stiffness_n_m_per_rad[i];
        }
        let mut curvature = y.map(|_| DMatrix::zeros(n, n));
        let tip = self.tip_index();
        // J_tip^T y at the last update of the perturbed kinematics, into `out`.
        let jty = |kin: &Kinematics, y: &Vector3<f64>, out: &mut DVector<f64>| {
            let j = kin.jacobian(tip);
            for (c, o) in out.iter_mut().enumerate() {
                *o = j[(0, c)] * y.x + j[(1, c)] * y.y + j[(2, c)] * y.z;
            }
        };
        let h = 1e-6;
        let mut qp = q.clone();
        for c in 0..n {
            qp[c] = q[c] + h;
            self.kin_fd.update(&qp, None);
            self.tmp_plus.fill(0.0);
            self.model
                .add_gravity_force(&self.kin_fd, &mut self.tmp_plus);
            if let Some(y) = y {
                jty(&self.kin_fd, y, &mut self.jty_plus);
            }
            qp[c] = q[c] - h;
            self.kin_fd.update(&qp, None);
            self.tmp.fill(0.0);
            self.model.add_gravity_force(&self.kin_fd, &mut self.tmp);
            qp[c] = q[c];
            for r in 0..n {
                k[(r, c)] += (self.tmp_plus[r] - self.tmp[r]) / (2.0 * h);
            }
            if let (Some(y), Some(cm)) = (y, curvature.as_mut()) {
                jty(&self.kin_fd, y, &mut self.tmp);
                for r in 0..n {
                    cm[(r, c)] = (self.jty_plus[r] - self.tmp[r]) / (2.0 * h);
                }
            }
        }
        // Symmetrise away the finite-difference noise: the exact matrices are Hessians.
        for m in std::iter::once(&mut k).chain(curvature.as_mut()) {
            for c in 0..n {
                for r in 0..c {
                    let v = (m[(r, c)] + m[(c, r)]) * 0.5;
                    m[(r, c)] = v;
                    m[(c, r)] = v;
                }
            }
        }
        (k, curvature)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Params;

    /// N(q) is the gradient of the potential energy (central differences).
    #[test]
    fn static_load_is_gradient_of_potential() {
        let p = Params::default_arm();
        for model in [
            ArmModel::controller(&p.arm),
            ArmModel::plant(&p.arm, &p.plant),
        ] {
            let mut st = Statics::new(model);
            let n = st.model.coords();
            let q = DVector::from_fn(n, |i, _| match i % 3 {
                0 => 0.12 + 0.01 * i as f64,
                1 => 0.3 - 0.05 * i as f64,
                _ => 0.1 + 0.02 * i as f64,
            });
            st.update(&q);
            let load = st.static_load().clone();
            let h = 1e-6;
            for c in 0..n {
                let mut qp = q.clone();
                qp[c] += h;
                st.update(&qp);
                let ep = st.potential_energy(&qp);
                qp[c] -= 2.0 * h;
                st.update(&qp);
                let em = st.potential_energy(&qp);
                let fd = (ep - em) / (2.0 * h);
                assert!(
                    (fd - load[c]).abs() < 1e-6 * (1.0 + fd.abs()),
                    "coord {c}: {fd} vs {}",
                    load[c]
                );
            }
        }
    }

    #[test]
    fn plant_mass_is_spread_and_totals_arm_mass() {
        let p = Params::default_arm();
        let plant = ArmModel::plant(&p.arm, &p.plant);
        assert_eq!(plant.segments, 4);
        assert_eq!(plant.mass_points.len(), 16);
        assert!((plant.total_mass_kg() - p.arm.mass_kg).abs() < 1e-12);
        let ctrl = ArmModel::controller(&p.arm);
        assert_eq!(ctrl.segments, 2);
        assert!((ctrl.total_mass_kg() - p.arm.mass_kg).abs() < 1e-12);
        // Springs in series: the plant's two half segments have the section's compliance.
        assert!(
            (plant.axial_stiffness_n_per_m[0] - 2.0 * ctrl.axial_stiffness_n_per_m[0]).abs() < 1e-9
        );
    }

    /// f_gp inverts the equilibrium: A(f_gp(q)) = N(q).
    #[test]
    fn holding_pressures_balance_static_load() {
        let p = Params::default_arm();
        let mut st = Statics::new(ArmModel::controller(&p.arm));
        let q = DVector::from_vec(vec![0.27, 0.2, -0.05, 0.28, -0.1, 0.3]);
        st.update(&q);
        let load = st.static_load().clone();
        let pr = st.model.holding_pressures(&load);
        let mut f = DVector::zeros(6);
        st.model.add_pressure_force(pr.as_slice(), &mut f);
        assert!((f - &load).norm() < 1e-9 * load.norm());
        let a = st.model.pressure_matrix();
        assert!((a * &pr - load).norm() < 1e-9);
    }
}
