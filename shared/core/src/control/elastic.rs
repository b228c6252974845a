//! The arm's elastic scale, estimated at the start pose (shared/docs/model.md, section 9.7).
//!
//! The static feedforward is `p_ff = f_gp(q_ff) = H (K q_ff + G(q_ff))` (`H` the holding map of
//! [`ArmModel::holding_pressures`](crate::model::arm::ArmModel::holding_pressures)), with the
//! stiffness `K` from the model's modulus. A real arm's modulus is rarely known to better than
//! 10-30 %, and such an error scales the elastic part alone: the arm needs
//! `H (theta K q + G(q))`. This stage commands
//!
//! ```text
//! p_cmd_ff = p_ff + (theta - 1) e_ff,      e_ff = H K q_ff
//! ```
//!
//! and estimates `theta` during the run's first hold (the pre-roll at the start pose, before
//! the setpoint first moves), from what the static integral has to add there: `p_s = H J^T
//! f_s`, the pressures of its force. Each tick of the hold
//!
//! ```text
//! theta += r dt (p_s . e_ff) / |e_ff|^2
//! ```
//!
//! moves `theta` until the static integral no longer adds pressure along `e_ff`; the static
//! integral, five times faster at its default rate, keeps the tip on target meanwhile and hands
//! its force over. Once the setpoint moves, `theta` is frozen for the run: in motion the static
//! integral also takes up the loop's lag, which is not a modulus. At the straight start pose
//! `e_ff` is the sections' axial load, so `theta` would also take up whatever else the model
//! misses there along it. One such miss is known: the model lumps each section's mass at its
//! tip (paper eq. 8), and a real arm's mass is spread along it, so gravity helps a section's
//! stretch less than the model says (its own mass moves only partly with it) and the arm needs
//! more pressure to stretch (measured: `theta` +0.04 on both plants, whatever the modulus). [`LumpingBias`]
//! computes those pressures from the model's own parameters, and the estimate learns from
//! `p_s - b` instead of `p_s`.

use nalgebra::DVector;
use serde::{Deserialize, Serialize};

use crate::config::{ArmParams, RangeResult, Validator};
use crate::model::arm::ArmModel;
use crate::model::kinematics::{COORDS_PER_SEGMENT, Kinematics};

/// `[elastic_scale]` of `launch/control.toml`. Never applied with the `paper` preset.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ElasticScaleParams {
    /// `r`, 1/s, in [0, 50]: the estimate's rate in the first hold; 0: none (theta stays 1).
    pub rate_per_s: f64,
    /// Least scale, in [0.1, 1].
    pub min_scale: f64,
    /// Largest scale, in [1, 10].
    pub max_scale: f64,
    /// True: on a soft arm the loop shaping's notch (`[loop_shaping] notch_hz`) moves down
    /// with its modes, to `min(1, sqrt(theta))` times its centre (shared/docs/model.md,
    /// section 9.7); absent: false.
    #[serde(default)]
    pub notch_follows: bool,
}

impl ElasticScaleParams {
    /// Validates the settings (the error names the key).
    pub fn validate(&self) -> RangeResult<()> {
        let v = Validator::new("elastic_scale");
        v.within("rate_per_s", self.rate_per_s, 0.0, 50.0)?;
        v.within("min_scale", self.min_scale, 0.1, 1.0)?;
        v.within("max_scale", self.max_scale, 1.0, 10.0)?;
        Ok(())
    }
}

/// The estimate of one run (see the module docs).
#[derive(Debug, Clone)]
pub struct ElasticScale {
    params: ElasticScaleParams,
    band: (f64, f64),
    theta: f64,
    frozen: bool,
}

impl ElasticScale {
    /// A fresh estimate (theta = 1) whose feedforward stays in the pressure band `band` (Pa),
    /// the feedforward's margin band `[p_min + margin, p_max - margin]`.
    pub fn new(params: ElasticScaleParams, band: (f64, f64)) -> Self {
        Self {
            params,
            band,
            theta: 1.0,
            frozen: false,
        }
    }

    /// `theta`.
    pub fn scale(&self) -> f64 {
        self.theta
    }

    /// Whether the loop shaping's notch follows the scale (`notch_follows`).
    pub fn notch_follows(&self) -> bool {
        self.params.notch_follows
    }

    /// True once the setpoint has moved (theta no longer changes).
    pub fn frozen(&self) -> bool {
        self.frozen
    }

    /// Freezes the estimate (the setpoint moves).
    pub fn freeze(&mut self) {
        self.frozen = true;
    }

    /// The feedforward to command: `p_ff + (theta - 1) e_ff`, each chamber kept in the margin
    /// band (or where `p_ff` already is, if that lies outside it): the feedforward's solve
    /// keeps its pressures inside the band, and on a softer arm the scaled pressure of a
    /// chamber at the band's floor would otherwise fall towards the hard limit, where the
    /// command saturates. Mis-sized or non-finite inputs give `p_ff` unchanged.
    pub fn apply(&self, p_ff: &DVector<f64>, e_ff: &DVector<f64>) -> DVector<f64> {
        if e_ff.len() != p_ff.len() || e_ff.iter().any(|v| !v.is_finite()) {
            return p_ff.clone();
        }
        let (lo, hi) = self.band;
        DVector::from_fn(p_ff.len(), |i, _| {
            let p = p_ff[i];
            (p + (self.theta - 1.0) * e_ff[i]).clamp(p.min(lo), p.max(hi))
        })
    }

    /// One tick of length `dt_s` of the first hold: `static_pa` are the pressures of the static
    /// integral's force (`p_s`), `e_ff` the feedforward's elastic part. Skipped once frozen,
    /// and for mis-sized, non-finite or zero inputs.
    pub fn learn(&mut self, static_pa: &DVector<f64>, e_ff: &DVector<f64>, dt_s: f64) {
        let e2 = e_ff.norm_squared();
        if self.frozen
            || static_pa.len() != e_ff.len()
            || !(e2.is_finite() && e2 > 0.0)
            || !dt_s.is_finite()
            || dt_s <= 0.0
            || static_pa.iter().any(|v| !v.is_finite())
        {
            return;
        }
        let step = self.params.rate_per_s * dt_s * static_pa.dot(e_ff) / e2;
        self.theta = (self.theta + step).clamp(self.params.min_scale, self.params.max_scale);
    }
}

/// Segments per section of [`LumpingBias`]'s reference arm.
pub const REFERENCE_SEGMENTS_PER_SECTION: usize = 4;

/// Point masses per segment of [`LumpingBias`]'s reference arm.
pub const REFERENCE_POINTS_PER_SEGMENT: usize = 4;

/// The pressures `b(q)` by which an arm with its mass spread along the backbone needs more
/// than the controller's lumped model to hold the model's shape `q`
/// (shared/docs/model.md, section 9.7).
///
/// The reference arm has the model's sections, each cut into
/// [`REFERENCE_SEGMENTS_PER_SECTION`] arcs of equal length with
/// [`REFERENCE_POINTS_PER_SEGMENT`] equal masses each. The model's shape `q` is the same
/// backbone as the reference's with each section's length and bending angles shared out evenly
/// over its arcs, and there the two elastic loads agree (springs in series); only gravity
/// differs. A section's arcs share its chambers, so the pressures that hold the reference
/// best (least squares over the arcs) hold the mean of its arcs' loads: `b = H (mean_arcs
/// G_ref - G_lumped)`.
#[derive(Debug, Clone)]
pub struct LumpingBias {
    lumped: ArmModel,
    reference: ArmModel,
    lumped_kin: Kinematics,
    reference_kin: Kinematics,
    q_ref: DVector<f64>,
    g_lumped: DVector<f64>,
    g_ref: DVector<f64>,
}

impl LumpingBias {
    /// The bias of `lumped` (one segment per section, the controller's model) against the arm
    /// of `arm` with its mass spread. None for a model of more than one segment per section,
    /// and for a model whose tip masses were fitted (`[arm.controller_model] mass_fractions`
    /// other than the equal split, e.g. from `softarm identify`): such a model is already
    /// fitted to the arm's statics.
    pub fn new(lumped: &ArmModel, arm: &ArmParams) -> Option<Self> {
        let equal = 1.0 / arm.sections.max(1) as f64;
        let fitted = arm
            .controller_model
            .as_ref()
            .and_then(|c| c.mass_fractions.as_ref())
            .is_some_and(|f| f.iter().any(|v| (v - equal).abs() > 1e-12));
        if fitted || lumped.coords() != COORDS_PER_SEGMENT * lumped.sections() {
            return None;
        }
        let reference = ArmModel::distributed(
            arm,
            REFERENCE_SEGMENTS_PER_SECTION,
            REFERENCE_POINTS_PER_SEGMENT,
        );
        Some(Self {
            lumped_kin: lumped.kinematics(&[]),
            reference_kin: reference.kinematics(&[]),
            q_ref: DVector::zeros(reference.coords()),
            g_lumped: DVector::zeros(lumped.coords()),
            g_ref: DVector::zeros(reference.coords()),
            lumped: lumped.clone(),
            reference,
        })
    }

    /// `b(q)`, Pa per chamber; None for a mis-sized or non-finite `q`.
    pub fn pressures(&mut self, q: &DVector<f64>) -> Option<DVector<f64>> {
        let n = REFERENCE_SEGMENTS_PER_SECTION;
        if q.len() != self.lumped.coords() || q.iter().any(|v| !v.is_finite()) {
            return None;
        }
        for (i, v) in self.q_ref.iter_mut().enumerate() {
            *v = q[COORDS_PER_SEGMENT * (i / (COORDS_PER_SEGMENT * n)) + i % COORDS_PER_SEGMENT]
                / n as f64;
        }
        self.lumped_kin.update(q, None);
        self.reference_kin.update(&self.q_ref, None);
        self.g_lumped.fill(0.0);
        self.g_ref.fill(0.0);
        self.lumped
            .add_gravity_force(&self.lumped_kin, &mut self.g_lumped);
        self.reference
            .add_gravity_force(&self.reference_kin, &mut self.g_ref);
        let miss = DVector::from_fn(self.lumped.coords(), |i, _| {
            let (section, a) = (i / COORDS_PER_SEGMENT, i % COORDS_PER_SEGMENT);
            let mean = (0..n)
                .map(|k| self.g_ref[COORDS_PER_SEGMENT * (section * n + k) + a])
                .sum::<f64>()
                / n as f64;
            mean - self.g_lumped[i]
        });
        let b = self.lumped.holding_pressures(&miss);
        b.iter().all(|v| v.is_finite()).then_some(b)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn params() -> ElasticScaleParams {
        ElasticScaleParams {
            rate_per_s: 3.0,
            min_scale: 0.5,
            max_scale: 1.5,
            notch_follows: true,
        }
    }

    /// A hold on an arm whose elastic part is `truth` times the model's, with a static
    /// integral at rate 5/s taking up what the feedforward still misses, and a load `other`
    /// the model also misses.
    fn hold(truth: f64, other: &DVector<f64>, seconds: f64) -> (ElasticScale, DVector<f64>) {
        let mut s = ElasticScale::new(params(), (0.0, 1e9));
        let e = DVector::from_vec(vec![120e3, 118e3, 121e3, 60e3, 59e3, 61e3]);
        let mut p_s: DVector<f64> = DVector::zeros(6);
        let dt = 1e-3;
        for _ in 0..(seconds / dt) as usize {
            let missing = &e * (truth - s.scale()) + other - &p_s;
            p_s += missing * (5.0 * dt);
            s.learn(&p_s, &e, dt);
        }
        (s, p_s)
    }

    /// The hold finds the arm's scale, and the static integral hands its force over.
    #[test]
    fn the_first_hold_finds_the_elastic_scale() {
        for truth in [0.7, 0.9, 1.0, 1.2, 1.3] {
            let (s, p_s) = hold(truth, &DVector::zeros(6), 3.0);
            assert!((s.scale() - truth).abs() < 2e-3, "{truth}: {}", s.scale());
            assert!(p_s.norm() < 0.01 * 120e3, "{truth}: {}", p_s.norm());
        }
    }

    /// A miss across the elastic part stays with the static integral; one along it is taken
    /// as a scale (the bias the module docs name).
    #[test]
    fn only_the_miss_along_the_elastic_part_moves_the_scale() {
        let across = DVector::from_vec(vec![5e3, -5e3, 0.0, 0.0, 0.0, 0.0]);
        let (s, p_s) = hold(1.0, &across, 3.0);
        assert!((s.scale() - 1.0).abs() < 1e-3, "{}", s.scale());
        assert!((&p_s - &across).norm() < 100.0, "{p_s}");
        let along = DVector::from_vec(vec![4.8e3, 4.72e3, 4.84e3, 2.4e3, 2.36e3, 2.44e3]);
        let (s, _) = hold(1.0, &along, 3.0);
        assert!((s.scale() - 1.04).abs() < 2e-3, "{}", s.scale());
    }

    /// Frozen, clamped, and deaf to bad input.
    #[test]
    fn frozen_clamped_and_robust() {
        let e = DVector::from_element(6, 1e5);
        let mut s = ElasticScale::new(params(), (0.0, 1e9));
        s.learn(&DVector::from_element(6, 1e9), &e, 1.0);
        assert_eq!(s.scale(), 1.5);
        s.learn(&DVector::from_element(6, -1e9), &e, 1.0);
        assert_eq!(s.scale(), 0.5);
        let before = s.scale();
        s.learn(&DVector::from_element(6, f64::NAN), &e, 1e-3);
        s.learn(&DVector::from_element(5, 1e3), &e, 1e-3);
        s.learn(&DVector::from_element(6, 1e3), &DVector::zeros(6), 1e-3);
        s.learn(&DVector::from_element(6, 1e3), &e, f64::NAN);
        assert_eq!(s.scale(), before);
        s.freeze();
        s.learn(&DVector::from_element(6, 1e9), &e, 1.0);
        assert_eq!(s.scale(), before);
        let p = DVector::from_element(6, 2e5);
        assert_eq!(s.apply(&p, &e), &p + &e * (before - 1.0));
        assert_eq!(s.apply(&p, &DVector::from_element(6, f64::NAN)), p);
    }

    /// The scaled feedforward stays in the margin band, and a chamber already outside it is
    /// not pushed further out.
    #[test]
    fn the_scaled_feedforward_keeps_the_margin_band() {
        let mut s = ElasticScale::new(params(), (50e3, 1150e3));
        let e = DVector::from_element(6, 1e5);
        // theta falls to 0.5 (a hold where the static integral pulls down).
        for _ in 0..1000 {
            s.learn(&DVector::from_element(6, -1e5), &e, 1e-2);
        }
        assert_eq!(s.scale(), 0.5);
        let p = DVector::from_vec(vec![50e3, 80e3, 300e3, 40e3, 120e3, 1180e3]);
        let q = s.apply(&p, &e);
        assert_eq!(q[0], 50e3, "at the floor: kept there");
        assert_eq!(q[1], 50e3, "would fall below the floor: clamped");
        assert_eq!(q[2], 250e3, "inside: scaled");
        assert_eq!(q[3], 40e3, "below the floor already: not lowered");
        assert_eq!(q[4], 70e3);
        assert_eq!(
            q[5], 1130e3,
            "above the ceiling: scaled (down, towards the band)"
        );
        // theta rises to 1.5: the ceiling.
        for _ in 0..1000 {
            s.learn(&DVector::from_element(6, 1e5), &e, 1e-2);
        }
        assert_eq!(s.scale(), 1.5);
        let p = DVector::from_vec(vec![1120e3, 1180e3, 300e3, 40e3, 120e3, 600e3]);
        let q = s.apply(&p, &e);
        assert_eq!(q[0], 1150e3, "would rise above the ceiling: clamped");
        assert_eq!(q[1], 1180e3, "above the ceiling already: not raised");
        assert_eq!(q[2], 350e3);
        assert_eq!(q[3], 90e3, "below the floor: scaled (up, towards the band)");
    }

    fn arm() -> ArmParams {
        crate::config::Params::default_arm().arm
    }

    /// Hanging straight, each section's upper part carries the weight below it: in the lumped
    /// model a section's stretch lifts every mass below its top (m g on the first, m g / 2 on
    /// the second), with the mass spread it lifts the masses inside the section on average by
    /// half as much (3 m g / 4 and m g / 4). The bias pressures make up the difference, m g / 4
    /// along each section's axis, and bend nothing.
    #[test]
    fn hanging_straight_the_bias_is_a_quarter_of_the_weight_per_section() {
        let a = arm();
        let lumped = ArmModel::controller(&a);
        let mut bias = LumpingBias::new(&lumped, &a).expect("one segment per section");
        let q = lumped.straight(2.0 * a.section_natural_length_m * 1.1);
        let b = bias.pressures(&q).expect("finite");
        let force = lumped.pressure_matrix() * &b;
        let quarter = a.mass_kg * a.gravity_m_s2 / 4.0;
        for s in 0..2 {
            approx::assert_relative_eq!(force[3 * s], quarter, max_relative = 1e-9);
            assert!(
                force[3 * s + 1].abs() < 1e-9 && force[3 * s + 2].abs() < 1e-9,
                "{force}"
            );
        }
        assert!(b.iter().all(|&p| p > 0.0), "stretching takes pressure: {b}");
    }

    /// Bent, the bias is the gradient of the two gravity energies' difference: the reference's
    /// at the lumped shape shared out over its arcs, less the lumped model's (central
    /// differences of `gravity_energy`, an independent route).
    #[test]
    fn bent_the_bias_is_the_gradient_of_the_gravity_energies_difference() {
        let a = arm();
        let lumped = ArmModel::controller(&a);
        let reference = ArmModel::distributed(
            &a,
            REFERENCE_SEGMENTS_PER_SECTION,
            REFERENCE_POINTS_PER_SEGMENT,
        );
        let share = |q: &DVector<f64>| {
            let n = REFERENCE_SEGMENTS_PER_SECTION;
            DVector::from_fn(reference.coords(), |i, _| {
                q[3 * (i / (3 * n)) + i % 3] / n as f64
            })
        };
        let energy = |q: &DVector<f64>| {
            let mut kl = lumped.kinematics(&[]);
            kl.update(q, None);
            let qr = share(q);
            let mut kr = reference.kinematics(&[]);
            kr.update(&qr, None);
            reference.gravity_energy(&kr) - lumped.gravity_energy(&kl)
        };
        let q = DVector::from_vec(vec![0.27, 0.35, -0.2, 0.26, -0.5, 0.15]);
        let h = 1e-6;
        let gradient = DVector::from_fn(6, |i, _| {
            let (mut up, mut down) = (q.clone(), q.clone());
            up[i] += h;
            down[i] -= h;
            (energy(&up) - energy(&down)) / (2.0 * h)
        });
        let mut bias = LumpingBias::new(&lumped, &a).expect("one segment per section");
        let b = bias.pressures(&q).expect("finite");
        let force = lumped.pressure_matrix() * &b;
        for (f, g) in force.iter().zip(gradient.iter()) {
            approx::assert_relative_eq!(*f, *g, epsilon = 1e-6, max_relative = 1e-5);
        }
        assert!(
            gradient.amax() > 0.1,
            "a bent arm's bias is not small: {gradient}"
        );
    }

    /// No bias for a model of fitted tip masses, for a finer model, or for bad input.
    #[test]
    fn no_bias_where_it_does_not_apply() {
        let mut a = arm();
        let lumped = ArmModel::controller(&a);
        let mut bias = LumpingBias::new(&lumped, &a).expect("one segment per section");
        assert!(bias.pressures(&DVector::zeros(3)).is_none());
        let mut nan = lumped.straight(0.5);
        nan[1] = f64::NAN;
        assert!(bias.pressures(&nan).is_none());
        assert!(LumpingBias::new(&ArmModel::controller_with_segments(&a, 2), &a).is_none());
        a.controller_model = Some(crate::config::ControllerModelParams {
            mass_fractions: Some(vec![0.5, 0.5]),
            ..Default::default()
        });
        assert!(
            LumpingBias::new(&ArmModel::controller(&a), &a).is_some(),
            "the equal split is the paper's lumping"
        );
        a.controller_model = Some(crate::config::ControllerModelParams {
            mass_fractions: Some(vec![0.8, 0.2]),
            ..Default::default()
        });
        assert!(LumpingBias::new(&ArmModel::controller(&a), &a).is_none());
    }
}
