//! The Cosserat-rod plant (shared/docs/model.md, "The Cosserat plant"): a discrete
//! Simo-Reissner rod (stretch, shear, two bending curvatures, torsion) of N elements, clamped at
//! the mount and hanging along +z, driven by its chambers as internal loads, with damping,
//! penalty contact, the midpoint disturbance and the pressure actuator. It shares the
//! parameters of `[arm]` with the PCC plant and nothing else: none of the PCC equations.
//!
//! # Discretisation
//! Nodes `x_0..x_N` (node 0 clamped at the origin) and elements `i = 0..N-1` between nodes `i`
//! and `i+1`, each with a rotation `R_i` (columns: the directors d1, d2, d3; d3 the
//! cross-section normal) and a body angular velocity `omega_i`. Reference element length
//! `l = L0 / N`. Strains per unit reference length:
//!
//! - stretch and shear of element i: `sigma_i = R_i^T (x_{i+1} - x_i) / l - e3`;
//! - curvature and twist at joint k (between the base frame and element 0 for `k = 0`, over
//!   the Voronoi length `l_v = l/2`; between elements `k-1` and `k` otherwise, `l_v = l`):
//!   the rotation vector `theta_k = log(R_{k-1}^T R_k)` (`R_{-1} = I`), curvature
//!   `kappa_k = theta_k / l_v`.
//!
//! Potential energy, with `S = diag(k GA, k GA, EA)`, `EA = 3 E A_s`, `k GA = shear_to_axial EA`,
//! `B = diag(E I, E I, G J)`, `G J = (E/3)(2 I)`:
//!
//! ```text
//! U = sum_i  1/2 l sigma_i^T S sigma_i  +  sum_k 1/2 theta_k^T B theta_k / l_v
//!     - sum_j p_j A_d l_j  -  sum_n m_n g . x_n
//! ```
//!
//! A uniformly bent section (constant `kappa`, no shear, stretch `eps`) stores
//! `1/2 EA eps^2 L0 + 1/2 E I kappa^2 L0 = 1/2 k_a (l - l0)^2 + 1/2 k_b theta^2`: exactly the
//! PCC energy of shared/docs/model.md, section 2.3.
//!
//! # Chambers
//! Chamber j at the offset `r_j = r_d (cos beta_j, sin beta_j, 0)` of its section has the length
//! `l_j = sum_i l nu_{3,i} + sum_k w_k theta_k . (r_j x e3)` over the section's elements and
//! joints (`nu = sigma + e3`; `w_k` the share of joint k's Voronoi length inside the section:
//! 1, or 1/2 at the joint between the sections), the discrete form of
//! `int (nu + u x r_j) . e3 ds`, the PCC chamber length
//! `l_ij = l_i - r_d (ux cos beta + uy sin beta)` for a uniform bend (shared/docs/model.md,
//! section 2.2). Its pressure p_j does the virtual work `p_j A_d delta l_j`: an internal force
//! `p_j A_d` along the local tangent d3 in every element of the section and the couple
//! `p_j A_d (r_j x e3)` of that force about the centreline at every joint. Both are internal and
//! self-equilibrated; no end-point force.
//!
//! # Dynamics and integration
//! Node masses `m/N` (half at the two ends; node 0 is clamped), element inertia of a disc of
//! radius r_s: `J = (m/N) diag(r_s^2/4, r_s^2/4, r_s^2/2)`. Forces are the gradients of U:
//! element force `n = R (S sigma - P A_d e3)` on its nodes, couple `l nu x (S sigma - P A_d e3)`,
//! and at joint k with `g = B theta / l_v - (chamber couple)` the couples `-J_l^-1(theta) g` on
//! element k and `+J_r^-1(theta) g` on element k-1 (the inverse left and right Jacobians of
//! SO(3): the exact derivative of the rotation vector). Euler's equations
//! `J omega' = tau - omega x J omega`.
//!
//! One step of length h: a half kick with the forces at `t`, the damping (below) implicitly
//! over h, a drift `x += h v`, `R <- R exp(h omega)`, the forces at `t + h` (with the chamber
//! pressures of the actuator at `t + h`), a half kick. Without damping this is velocity Verlet,
//! symplectic for the translation; the rotation's gyroscopic term is explicit. The step is
//! explicit in the stiffness: the shear modes (element stiffness `k GA / l`, node mass `m/N`)
//! limit it to about `2 / (2 sqrt(k GA N / (l m)))`, 3.2e-4 s at N = 40.
//!
//! # Damping
//! Backward Euler on the velocities, `(M/H + alpha M + C) v' = M v / H`, once per
//! [`DAMPING_INTERVAL_S`] `H` (every `H / h` steps, at the end of the step, on the
//! synchronous velocities: there it only lowers the scheme's conserved quadratic form, where
//! after the first half kick it could raise it and did destabilise the stiff modes): a drag
//! `alpha M` on every node and element, dashpots `beta_a EA / l` along each edge's unit vector
//! (the stretch rate) and couples `beta_b E I / l_v` (bending components) and `beta_t G J / l_v`
//! (twist) on the relative angular velocity at each joint, in world components with the lower
//! element's directors. Two block-tridiagonal solves of 3x3 blocks; unconditionally stable.

use nalgebra::{DVector, Matrix3, Vector3};

use super::{Disturbance, Plant, PlantError, PlantState, Surface};
use crate::actuator::{Actuator, CHAMBERS};
use crate::config::{ContactParams, Params, PlantModel};

/// Local tangent e3.
const E3: Vector3<f64> = Vector3::new(0.0, 0.0, 1.0);

/// Largest strain component (stretch, shear or the rotation of a joint, rad) that counts as a
/// physical state; beyond it the integration has diverged.
const MAX_STRAIN: f64 = 10.0;

/// The skew matrix `[v]x` with `[v]x a = v x a`.
fn skew(v: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

/// The rotation `exp([phi]x) = I + (sin t / t) [phi]x + ((1 - cos t) / t^2) [phi]x^2`,
/// `t = |phi|` (Rodrigues), with the series near 0.
pub fn so3_exp(phi: &Vector3<f64>) -> Matrix3<f64> {
    let t2 = phi.norm_squared();
    let (a, b) = if t2 < 1e-4 {
        // Series to t^4 (the next terms are below 1e-15).
        (
            1.0 - t2 / 6.0 * (1.0 - t2 / 20.0),
            0.5 - t2 / 24.0 * (1.0 - t2 / 30.0),
        )
    } else {
        let t = t2.sqrt();
        (t.sin() / t, (1.0 - t.cos()) / t2)
    };
    let k = skew(phi);
    Matrix3::identity() + k * a + k * k * b
}

/// `r exp([phi]x)` without forming `exp`: with `u = r phi`, `r [phi]x = [u]x r`, so
/// `r exp([phi]x) = r + a [u]x r + b [u]x [u]x r` (the coefficients of [`so3_exp`]): column by
/// column, two cross products each.
fn rotated(r: &Matrix3<f64>, phi: &Vector3<f64>) -> Matrix3<f64> {
    let t2 = phi.norm_squared();
    let (a, b) = if t2 < 1e-4 {
        (
            1.0 - t2 / 6.0 * (1.0 - t2 / 20.0),
            0.5 - t2 / 24.0 * (1.0 - t2 / 30.0),
        )
    } else {
        let t = t2.sqrt();
        (t.sin() / t, (1.0 - t.cos()) / t2)
    };
    let u = r * phi;
    let mut out = *r;
    for j in 0..3 {
        let c = r.column(j).into_owned();
        let uc = u.cross(&c);
        let uuc = u.cross(&uc);
        out.set_column(j, &(c + uc * a + uuc * b));
    }
    out
}

/// The rotation vector `theta` of a rotation `r` (`exp([theta]x) = r`, `|theta| < pi`):
/// `|theta| = atan2(|v|, (tr r - 1) / 2)` along `v = vee((r - r^T) / 2)`.
pub fn so3_log(r: &Matrix3<f64>) -> Vector3<f64> {
    let v = Vector3::new(
        r[(2, 1)] - r[(1, 2)],
        r[(0, 2)] - r[(2, 0)],
        r[(1, 0)] - r[(0, 1)],
    ) * 0.5;
    let s2 = v.norm_squared();
    let c = 0.5 * (r.trace() - 1.0);
    if s2 < 2.5e-3 && c > 0.0 {
        // asin(s) / s = 1 + s^2/6 + 3 s^4/40 + 5 s^6/112 + 35 s^8/1152 (|s| < 0.05: the rest
        // is below 1e-16).
        v * (1.0 + s2 * (1.0 / 6.0 + s2 * (3.0 / 40.0 + s2 * (5.0 / 112.0 + s2 * 35.0 / 1152.0))))
    } else {
        let s = s2.sqrt();
        v * (s.atan2(c) / s)
    }
}

/// The coefficient `c(t) = 1/t^2 - (1 + cos t) / (2 t sin t)` of the inverse Jacobians of
/// SO(3), with its series `1/12 + t^2/720` near 0.
fn jacobian_inverse_coefficient(t2: f64) -> f64 {
    if t2 < 1e-2 {
        // 1/12 + t^2/720 + t^4/30240 + t^6/1209600 (|t| < 0.1: the rest is below 1e-16).
        1.0 / 12.0 + t2 * (1.0 / 720.0 + t2 * (1.0 / 30240.0 + t2 / 1_209_600.0))
    } else {
        let t = t2.sqrt();
        1.0 / t2 - (1.0 + t.cos()) / (2.0 * t * t.sin())
    }
}

/// `(J_l^-1(theta) g, J_r^-1(theta) g)`: the inverse left and right Jacobians of SO(3),
/// `J^-1 g = g -/+ 1/2 theta x g + c theta x (theta x g)`, with
/// `log(exp(-d) exp(theta)) = theta - J_l^-1(theta) d` and
/// `log(exp(theta) exp(d)) = theta + J_r^-1(theta) d` to first order in d.
fn jacobian_inverses_mul(theta: &Vector3<f64>, g: &Vector3<f64>) -> (Vector3<f64>, Vector3<f64>) {
    let c = jacobian_inverse_coefficient(theta.norm_squared());
    let tg = theta.cross(g);
    let even = g + theta.cross(&tg) * c;
    (even - tg * 0.5, even + tg * 0.5)
}

/// Solves the symmetric block-tridiagonal system `D_i x_i - E_{i-1} x_{i-1} - E_i x_{i+1} = b_i`
/// (`diag`: D, `off[i]`: E_i coupling i and i+1) in place by block Gaussian elimination: on
/// return `rhs` holds x. `dinv` is scratch. False if a pivot block is singular.
fn solve_block_tridiagonal(
    diag: &mut [Matrix3<f64>],
    off: &[Matrix3<f64>],
    rhs: &mut [Vector3<f64>],
    dinv: &mut [Matrix3<f64>],
) -> bool {
    let m = diag.len();
    for i in 0..m {
        if i > 0 {
            let l = off[i - 1] * dinv[i - 1];
            diag[i] -= l * off[i - 1];
            let prev = rhs[i - 1];
            rhs[i] += l * prev;
        }
        match diag[i].try_inverse() {
            Some(inv) => dinv[i] = inv,
            None => return false,
        }
    }
    rhs[m - 1] = dinv[m - 1] * rhs[m - 1];
    for i in (0..m - 1).rev() {
        let next = rhs[i + 1];
        rhs[i] = dinv[i] * (rhs[i] + off[i] * next);
    }
    true
}

/// Re-orthonormalises a rotation matrix (Gram-Schmidt on d3, then d1) against rounding drift.
fn orthonormalised(r: &Matrix3<f64>) -> Matrix3<f64> {
    let d3 = r.column(2).normalize();
    let d1 = r.column(0) - d3 * d3.dot(&r.column(0));
    let d1 = d1.normalize();
    let d2 = d3.cross(&d1);
    Matrix3::from_columns(&[d1, d2, d3])
}

/// How the rod's joints share out the chambers' couples: joint k lies in the sections listed,
/// with the share of its Voronoi length in each.
#[derive(Debug, Clone, Copy)]
struct JointSections {
    /// Section and share, twice (a joint between sections is half in each).
    parts: [(usize, f64); 2],
}

/// Share of the explicit step's stability limit that [`stable_step_s`] allows.
pub const STABILITY_FRACTION: f64 = 0.8;

/// The longest step the explicit translational update stays stable at, with a margin: the
/// stiffest element spring (shear, `k = shear_to_axial 3 E A_s / l`) between two node masses
/// `m` gives the chain's highest frequency `2 sqrt(k / m)`, and velocity Verlet is stable below
/// `2 / omega`, so `STABILITY_FRACTION sqrt(m / k)` (shared/docs/model.md, section 6). At the
/// nominal arm that is 2.55e-4 s, above the default 2.5e-4 s; a stiffer or lighter arm (the
/// robustness sweep's E x1.3 with mass x0.8: 2.0e-4 s) gets a shorter step instead of a
/// diverging one.
pub fn stable_step_s(node_mass_kg: f64, spring_n_per_m: f64) -> f64 {
    let limit = STABILITY_FRACTION * (node_mass_kg / spring_n_per_m).sqrt();
    if limit.is_finite() && limit > 0.0 {
        limit
    } else {
        f64::INFINITY
    }
}

/// The Cosserat-rod plant (module docs give the model and the scheme).
#[derive(Debug)]
pub struct CosseratPlant {
    /// Elements N.
    n: usize,
    /// Reference element length l = L0 / N, m.
    l_ref: f64,
    /// Voronoi length of each joint (joint 0: base to element 0), m.
    voronoi: Vec<f64>,
    /// Mass of each node, kg (node 0 clamped).
    node_mass: Vec<f64>,
    /// Body inertia of an element, kg m^2 (diagonal).
    inertia: Vector3<f64>,
    /// Shear and axial stiffness S = diag(k GA, k GA, EA), N.
    shear_axial: Vector3<f64>,
    /// Bending and torsion stiffness B = diag(EI, EI, GJ), N m^2.
    bend_twist: Vector3<f64>,
    /// Gravity, m/s^2, in the base frame.
    gravity: Vector3<f64>,
    /// Section of each element.
    element_section: Vec<usize>,
    /// Sections of each joint.
    joint_sections: Vec<JointSections>,
    /// `A_d (r_j x e3)` of the three chambers of a section, m^3.
    chamber_arm: [Vector3<f64>; 3],
    /// Chamber area A_d, m^2.
    chamber_area: f64,
    /// Contact sphere radius r_s, m.
    contact_radius: f64,
    /// PCC-equivalent segments reported in `q`.
    segments_out: usize,
    /// Drag rate alpha, 1/s.
    alpha: f64,
    /// Edge dashpot, N s/m.
    axial_damping: f64,
    /// Joint damping per unit 1/l_v: (bending, bending, twist), N m^2 s.
    joint_damping: Vector3<f64>,
    /// Integration step limit, s.
    dt_s: f64,
    contact: ContactParams,
    obstacles: Vec<Box<dyn Surface>>,
    disturbance: Option<Disturbance>,
    actuator: Option<Actuator>,
    actuator_params: crate::config::ActuatorParams,
    p_limits: (f64, f64),
    // --- state ---
    t_s: f64,
    x: Vec<Vector3<f64>>,
    v: Vec<Vector3<f64>>,
    r: Vec<Matrix3<f64>>,
    w: Vec<Vector3<f64>>,
    chamber_pa: Vec<f64>,
    commanded_pa: Vec<f64>,
    /// Static offset of each chamber (`[plant] pressure_offsets_pa`): the rod sees
    /// `p - delta`, Pa (empty: none).
    pressure_offsets_pa: Vec<f64>,
    // --- forces at the current state ---
    /// Whether `force`, `torque`, `theta` belong to the current state and pressures.
    forces_valid: bool,
    force: Vec<Vector3<f64>>,
    torque: Vec<Vector3<f64>>,
    theta: Vec<Vector3<f64>>,
    last_contact_force: Vector3<f64>,
    last_penetration: f64,
    // --- scratch of the damping solves ---
    diag: Vec<Matrix3<f64>>,
    off: Vec<Matrix3<f64>>,
    dinv: Vec<Matrix3<f64>>,
    rhs: Vec<Vector3<f64>>,
    steps: u64,
    /// The equivalent coordinates and their time at the last [`Plant::state`] (for q').
    last_q: Option<(f64, DVector<f64>)>,
}

impl CosseratPlant {
    /// The rod of `params` (`[arm]`, `[plant.cosserat]`, `[contact]`, `[actuator]`), straight at
    /// its natural length along +z and at rest, with chamber pressures `p0` (Pa). Not an
    /// equilibrium under gravity: see [`CosseratPlant::settled`].
    ///
    /// Panics if `p0` does not have one entry per chamber (a programming error).
    pub fn new(params: &Params, p0: &[f64]) -> Self {
        let arm = &params.arm;
        let cp = &params.plant.cosserat;
        assert_eq!(p0.len(), arm.chambers(), "one initial pressure per chamber");
        let n = cp.elements;
        let sections = arm.sections;
        assert!(
            n.is_multiple_of(sections),
            "elements must split into the sections"
        );
        let length = arm.section_natural_length_m * sections as f64;
        let l_ref = length / n as f64;
        let per_section = n / sections;
        let m_e = arm.mass_kg / n as f64;
        let mut node_mass = vec![m_e; n + 1];
        node_mass[0] = 0.5 * m_e;
        node_mass[n] = 0.5 * m_e;
        let r2 = arm.contact_radius_m.powi(2);
        let ea = 3.0 * arm.elastic_modulus_pa * arm.solid_area_m2;
        let ei = arm.elastic_modulus_pa * arm.bending_inertia_m4;
        let gj = arm.elastic_modulus_pa / 3.0 * 2.0 * arm.bending_inertia_m4;
        let mut voronoi = vec![l_ref; n];
        voronoi[0] = 0.5 * l_ref;
        let element_section: Vec<usize> = (0..n).map(|i| i / per_section).collect();
        let joint_sections = (0..n)
            .map(|k| {
                let upper = element_section[k];
                let lower = if k == 0 {
                    upper
                } else {
                    element_section[k - 1]
                };
                if lower == upper {
                    JointSections {
                        parts: [(upper, 1.0), (upper, 0.0)],
                    }
                } else {
                    JointSections {
                        parts: [(lower, 0.5), (upper, 0.5)],
                    }
                }
            })
            .collect();
        let chamber_arm = arm.beta_rad().map(|b| {
            let rj = Vector3::new(b.cos(), b.sin(), 0.0) * arm.chamber_radius_m;
            rj.cross(&E3) * arm.chamber_area_m2
        });
        let segments_out = params.plant.segments_per_section * sections;
        let x: Vec<Vector3<f64>> = (0..=n)
            .map(|i| Vector3::new(0.0, 0.0, i as f64 * l_ref))
            .collect();
        Self {
            n,
            l_ref,
            voronoi,
            node_mass,
            inertia: Vector3::new(r2 / 4.0, r2 / 4.0, r2 / 2.0) * m_e,
            shear_axial: Vector3::new(cp.shear_to_axial * ea, cp.shear_to_axial * ea, ea),
            bend_twist: Vector3::new(ei, ei, gj),
            gravity: Vector3::new(0.0, 0.0, arm.gravity_m_s2),
            element_section,
            joint_sections,
            chamber_arm,
            chamber_area: arm.chamber_area_m2,
            contact_radius: arm.contact_radius_m,
            segments_out,
            alpha: cp.damping_mass_rate_per_s,
            axial_damping: cp.damping_axial_time_s * ea / l_ref,
            joint_damping: Vector3::new(
                cp.damping_bending_time_s * ei,
                cp.damping_bending_time_s * ei,
                cp.damping_torsion_time_s * gj,
            ),
            dt_s: cp
                .dt_s
                .min(stable_step_s(m_e, cp.shear_to_axial * ea / l_ref)),
            contact: params.contact.clone(),
            obstacles: Vec::new(),
            disturbance: None,
            actuator: <[f64; CHAMBERS]>::try_from(p0)
                .ok()
                .map(|init| Actuator::new(&params.actuator, arm.p_min_pa, arm.p_max_pa, init)),
            actuator_params: params.actuator.clone(),
            p_limits: (arm.p_min_pa, arm.p_max_pa),
            t_s: 0.0,
            v: vec![Vector3::zeros(); n + 1],
            x,
            r: vec![Matrix3::identity(); n],
            w: vec![Vector3::zeros(); n],
            chamber_pa: p0.to_vec(),
            commanded_pa: p0.to_vec(),
            pressure_offsets_pa: params.plant.pressure_offsets_pa.clone().unwrap_or_default(),
            forces_valid: false,
            force: vec![Vector3::zeros(); n + 1],
            torque: vec![Vector3::zeros(); n],
            theta: vec![Vector3::zeros(); n],
            last_contact_force: Vector3::zeros(),
            last_penetration: 0.0,
            diag: vec![Matrix3::zeros(); n],
            off: vec![Matrix3::zeros(); n],
            dinv: vec![Matrix3::zeros(); n],
            rhs: vec![Vector3::zeros(); n],
            steps: 0,
            last_q: None,
        }
    }

    /// The rod of `params` at rest in its static equilibrium under `p0` (Pa) and gravity:
    /// released straight at its natural length and relaxed (dynamic relaxation) with the drag
    /// raised to [`SETTLE_DRAG_PER_S`] until no node moves faster than [`SETTLE_SPEED_M_S`], or
    /// the speed has stopped falling below [`SETTLE_STALLED_SPEED_M_S`] (at most
    /// [`SETTLE_MAX_S`] of simulated time); then the damping of `params`, at rest, time 0.
    pub fn settled(params: &Params, p0: &[f64]) -> Result<Self, PlantError> {
        let mut rod = Self::new(params, p0);
        let alpha = rod.alpha;
        rod.alpha = alpha.max(SETTLE_DRAG_PER_S);
        let mut speed = f64::INFINITY;
        let chunks = (SETTLE_MAX_S / 0.01).round() as usize;
        // The largest node speed at each whole second, to see the relaxation stall.
        let mut second_ago = f64::INFINITY;
        for k in 1..=chunks {
            rod.step_with_pressures(p0, 0.01)?;
            speed = rod.max_node_speed();
            if speed < SETTLE_SPEED_M_S {
                break;
            }
            if k.is_multiple_of(100) {
                // Stalled at a negligible speed (rounding keeps the stiffest modes ticking):
                // settled too.
                if k >= 300 && speed < SETTLE_STALLED_SPEED_M_S && speed > 0.5 * second_ago {
                    break;
                }
                second_ago = speed;
            }
        }
        if speed.is_nan() || speed >= SETTLE_STALLED_SPEED_M_S {
            return Err(PlantError::NoEquilibrium { residual: speed });
        }
        rod.alpha = alpha;
        for v in rod.v.iter_mut().chain(rod.w.iter_mut()) {
            *v = Vector3::zeros();
        }
        rod.t_s = 0.0;
        rod.forces_valid = false;
        rod.last_q = None;
        Ok(rod)
    }

    /// Number of elements N.
    pub fn elements(&self) -> usize {
        self.n
    }

    /// Node positions `x_0..x_N` in the base frame, m.
    pub fn nodes(&self) -> &[Vector3<f64>] {
        &self.x
    }

    /// Element rotations `R_i` (columns d1, d2, d3).
    pub fn rotations(&self) -> &[Matrix3<f64>] {
        &self.r
    }

    /// The largest node speed, m/s.
    pub fn max_node_speed(&self) -> f64 {
        self.v.iter().map(|v| v.norm()).fold(0.0, f64::max)
    }

    /// Sets the longest integration step, s (accuracy studies).
    pub fn set_step(&mut self, dt_s: f64) {
        assert!(
            dt_s > 0.0 && dt_s.is_finite(),
            "the plant step must be positive"
        );
        self.dt_s = dt_s;
    }

    /// Switches every damping term off (energy conservation tests).
    pub fn set_undamped(&mut self) {
        self.alpha = 0.0;
        self.axial_damping = 0.0;
        self.joint_damping = Vector3::zeros();
    }

    /// Sets node velocities and element body angular velocities (tests: released motions).
    pub fn set_velocities(&mut self, v: &[Vector3<f64>], w: &[Vector3<f64>]) {
        assert!(v.len() == self.n + 1 && w.len() == self.n);
        self.v.copy_from_slice(v);
        self.v[0] = Vector3::zeros();
        self.w.copy_from_slice(w);
        self.forces_valid = false;
    }

    /// Sets the configuration: node positions (node 0 stays clamped at the origin) and element
    /// rotations (tests: a prescribed shape).
    pub fn set_configuration(&mut self, x: &[Vector3<f64>], r: &[Matrix3<f64>]) {
        assert!(x.len() == self.n + 1 && r.len() == self.n);
        self.x.copy_from_slice(x);
        self.x[0] = Vector3::zeros();
        self.r.copy_from_slice(r);
        self.forces_valid = false;
    }

    /// The summed pressure `P_s = sum_j p_j` and the chamber couple `sum_j p_j A_d (r_j x e3)`
    /// of section s.
    fn section_load(&self, s: usize) -> (f64, Vector3<f64>) {
        let mut total = 0.0;
        let mut couple = Vector3::zeros();
        for (j, arm) in self.chamber_arm.iter().enumerate() {
            let p = self.chamber_pa.get(3 * s + j).copied().unwrap_or(0.0)
                - self
                    .pressure_offsets_pa
                    .get(3 * s + j)
                    .copied()
                    .unwrap_or(0.0);
            total += p;
            couple += arm * p;
        }
        (total, couple)
    }

    /// The chamber couple at joint k: `sum_s w_ks sum_j p_j A_d (r_j x e3)`.
    fn joint_chamber_couple(&self, k: usize) -> Vector3<f64> {
        let mut c = Vector3::zeros();
        for &(s, share) in &self.joint_sections[k].parts {
            if share > 0.0 {
                c += self.section_load(s).1 * share;
            }
        }
        c
    }

    /// The rotation of joint k's lower frame (the base frame for k = 0) relative to element k:
    /// `R_{k-1}^T R_k`.
    fn joint_rotation(&self, k: usize) -> Matrix3<f64> {
        if k == 0 {
            self.r[0]
        } else {
            self.r[k - 1].tr_mul(&self.r[k])
        }
    }

    /// Potential energy U of the module docs at the current state, J.
    pub fn potential_energy(&self) -> f64 {
        let mut u = 0.0;
        for i in 0..self.n {
            let e = self.x[i + 1] - self.x[i];
            let nu = self.r[i].tr_mul(&e) / self.l_ref;
            let sigma = nu - E3;
            let (p_sum, _) = self.section_load(self.element_section[i]);
            u += 0.5 * self.l_ref * sigma.dot(&self.shear_axial.component_mul(&sigma));
            u -= p_sum * self.chamber_area * self.l_ref * nu.z;
        }
        for k in 0..self.n {
            let th = so3_log(&self.joint_rotation(k));
            u += 0.5 * th.dot(&self.bend_twist.component_mul(&th)) / self.voronoi[k];
            u -= th.dot(&self.joint_chamber_couple(k));
        }
        for (m, x) in self.node_mass.iter().zip(&self.x) {
            u -= m * self.gravity.dot(x);
        }
        u
    }

    /// Kinetic energy `1/2 sum m v^2 + 1/2 sum omega^T J omega`, J.
    pub fn kinetic_energy(&self) -> f64 {
        let t: f64 = self
            .node_mass
            .iter()
            .zip(&self.v)
            .map(|(m, v)| 0.5 * m * v.norm_squared())
            .sum();
        let r: f64 = self
            .w
            .iter()
            .map(|w| 0.5 * w.dot(&self.inertia.component_mul(w)))
            .sum();
        t + r
    }

    /// The conservative forces (elastic, chamber, gravity) on the nodes and the couples on the
    /// elements (body frame) at the current configuration: `-dU/dx` and `-dU/dphi` (module
    /// docs). Also stores the joints' rotation vectors. False if a strain left the physical
    /// range (divergence).
    fn internal_forces(&mut self) -> bool {
        let mut physical = true;
        for f in &mut self.force {
            *f = Vector3::zeros();
        }
        for t in &mut self.torque {
            *t = Vector3::zeros();
        }
        let mut loads = [(0.0, Vector3::zeros()); 16];
        let sections = (self.element_section[self.n - 1] + 1).min(loads.len());
        for (s, load) in loads.iter_mut().enumerate().take(sections) {
            *load = self.section_load(s);
        }
        for i in 0..self.n {
            let e = self.x[i + 1] - self.x[i];
            let nu = self.r[i].tr_mul(&e) / self.l_ref;
            let sigma = nu - E3;
            physical &= sigma.amax() < MAX_STRAIN;
            let p_sum = loads[self.element_section[i].min(15)].0;
            let n_local = self.shear_axial.component_mul(&sigma) - E3 * (p_sum * self.chamber_area);
            let n_world = self.r[i] * n_local;
            self.force[i] += n_world;
            self.force[i + 1] -= n_world;
            self.torque[i] += nu.cross(&n_local) * self.l_ref;
        }
        for k in 0..self.n {
            let th = so3_log(&self.joint_rotation(k));
            physical &= th.amax() < MAX_STRAIN;
            self.theta[k] = th;
            let mut g = self.bend_twist.component_mul(&th) / self.voronoi[k];
            for &(s, share) in &self.joint_sections[k].parts {
                if share > 0.0 {
                    g -= loads[s.min(15)].1 * share;
                }
            }
            let (left, right) = jacobian_inverses_mul(&th, &g);
            self.torque[k] -= left;
            if k > 0 {
                self.torque[k - 1] += right;
            }
        }
        for (f, m) in self.force.iter_mut().zip(&self.node_mass) {
            *f += self.gravity * *m;
        }
        physical
    }

    /// Adds the contact forces on the node spheres (penalty `max(0, k_c delta + d_c delta')`
    /// along the obstacle normal and regularised Coulomb friction
    /// `-mu f_n v_t / sqrt(|v_t|^2 + eps^2)`, shared/docs/model.md, section 2.10) and the
    /// disturbance (split between the two nodes around its reference arc-length fraction).
    fn external_forces(&mut self) {
        let mut total = Vector3::zeros();
        let mut deepest: f64 = 0.0;
        if !self.obstacles.is_empty() {
            for i in 0..=self.n {
                let (x, v) = (self.x[i], self.v[i]);
                for ob in &self.obstacles {
                    let Some((depth, normal)) = ob.sphere_contact(&x, self.contact_radius) else {
                        continue;
                    };
                    deepest = deepest.max(depth);
                    let f = super::contact_force(&self.contact, depth, &normal, &v);
                    total += f;
                    self.force[i] += f;
                }
            }
        }
        self.last_contact_force = total;
        self.last_penetration = deepest;
        if let Some(d) = self.disturbance
            && self.t_s >= d.start_s
            && self.t_s < d.end_s
        {
            let s = d.arc_fraction.clamp(0.0, 1.0) * self.n as f64;
            let j = (s.floor() as usize).min(self.n - 1);
            let share = s - j as f64;
            self.force[j] += d.force_n * (1.0 - share);
            self.force[j + 1] += d.force_n * share;
        }
    }

    /// Every force and couple at the current state; false on divergence.
    fn forces(&mut self) -> bool {
        let ok = self.internal_forces();
        self.external_forces();
        self.forces_valid = true;
        ok
    }

    /// Half a kick: `v += h/2 f / m`, `omega += h/2 J^-1 (tau - omega x J omega)`.
    fn half_kick(&mut self, h: f64) {
        let half = 0.5 * h;
        for i in 1..=self.n {
            self.v[i] += self.force[i] * (half / self.node_mass[i]);
        }
        for i in 0..self.n {
            let w = self.w[i];
            let jw = self.inertia.component_mul(&w);
            let dw = (self.torque[i] - w.cross(&jw)).component_div(&self.inertia);
            self.w[i] += dw * half;
        }
    }

    /// The damping over `h` by backward Euler (module docs): two block-tridiagonal solves.
    /// False if a pivot is singular (a degenerate state).
    fn damp(&mut self, h: f64) -> bool {
        if self.alpha == 0.0 && self.axial_damping == 0.0 && self.joint_damping == Vector3::zeros()
        {
            return true;
        }
        let n = self.n;
        // Translation: unknowns v_1..v_N (index i - 1).
        let drag = 1.0 + h * self.alpha;
        for i in 1..=n {
            self.diag[i - 1] = Matrix3::identity() * (self.node_mass[i] * drag);
            self.rhs[i - 1] = self.v[i] * self.node_mass[i];
        }
        for i in 0..n {
            let e = self.x[i + 1] - self.x[i];
            let u = e / e.norm().max(1e-12);
            let c = u * u.transpose() * (h * self.axial_damping);
            // Edge i joins node i and node i + 1 (unknowns i - 1 and i).
            self.diag[i] += c;
            if i > 0 {
                self.diag[i - 1] += c;
                self.off[i - 1] = c;
            }
        }
        if !solve_block_tridiagonal(&mut self.diag, &self.off, &mut self.rhs, &mut self.dinv) {
            return false;
        }
        for i in 1..=n {
            self.v[i] = self.rhs[i - 1];
        }
        // Rotation: world angular velocities of the elements.
        for i in 0..n {
            let ri = self.r[i];
            let jw = ri * Matrix3::from_diagonal(&self.inertia) * ri.transpose();
            self.diag[i] = jw * drag;
            self.rhs[i] = jw * (ri * self.w[i]);
        }
        for k in 0..n {
            let frame = if k == 0 { self.r[0] } else { self.r[k - 1] };
            let c = frame
                * Matrix3::from_diagonal(&(self.joint_damping * (h / self.voronoi[k])))
                * frame.transpose();
            self.diag[k] += c;
            if k > 0 {
                self.diag[k - 1] += c;
                self.off[k - 1] = c;
            }
        }
        if !solve_block_tridiagonal(&mut self.diag, &self.off, &mut self.rhs, &mut self.dinv) {
            return false;
        }
        for i in 0..n {
            self.w[i] = self.r[i].tr_mul(&self.rhs[i]);
        }
        true
    }

    /// One step of length `h` (module docs), the chamber pressures set to `next_pa` (Pa) for
    /// the forces at its end.
    fn substep(&mut self, h: f64, next_pa: Option<[f64; CHAMBERS]>) -> Result<(), PlantError> {
        let diverged = PlantError::Diverged { t_s: self.t_s };
        if !self.forces_valid && !self.forces() {
            return Err(diverged);
        }
        self.half_kick(h);
        for i in 1..=self.n {
            let v = self.v[i];
            self.x[i] += v * h;
        }
        for i in 0..self.n {
            self.r[i] = rotated(&self.r[i], &(self.w[i] * h));
        }
        self.steps += 1;
        if self.steps.is_multiple_of(64) {
            for r in &mut self.r {
                *r = orthonormalised(r);
            }
        }
        self.t_s += h;
        if let Some(p) = next_pa {
            self.chamber_pa.copy_from_slice(&p);
        }
        if !self.forces() {
            return Err(diverged);
        }
        self.half_kick(h);
        let every = ((DAMPING_INTERVAL_S / h).round() as u64).max(1);
        if self.steps.is_multiple_of(every) && !self.damp(h * every as f64) {
            return Err(diverged);
        }
        let finite = self.x[self.n].iter().all(|c| c.is_finite())
            && self.v[self.n].iter().all(|c| c.is_finite())
            && self.w.iter().all(|w| w.iter().all(|c| c.is_finite()));
        if finite { Ok(()) } else { Err(diverged) }
    }

    /// The longest integration step, s: `[plant.cosserat] dt_s`, or less where the arm's
    /// stiffness and mass need it ([`stable_step_s`]).
    pub fn step_s(&self) -> f64 {
        self.dt_s
    }

    /// The number and length of the equal steps that make up `dt`.
    fn split(&self, dt: f64) -> (usize, f64) {
        let steps = (dt / self.dt_s).ceil().max(1.0) as usize;
        (steps, dt / steps as f64)
    }

    /// The frame at node j (between elements j-1 and j): the base frame at j = 0, the lower
    /// element's rotated by half the joint's rotation inside, and at the tip the last
    /// element's rotated by half its lower joint's rotation (the curvature extrapolated).
    fn node_frame(&self, j: usize) -> Matrix3<f64> {
        if j == 0 {
            Matrix3::identity()
        } else if j == self.n {
            let th = if self.n > 1 {
                so3_log(&self.joint_rotation(self.n - 1))
            } else {
                Vector3::zeros()
            };
            self.r[self.n - 1] * so3_exp(&(th * 0.5))
        } else {
            self.r[j - 1] * so3_exp(&(so3_log(&self.joint_rotation(j)) * 0.5))
        }
    }

    /// The PCC-equivalent coordinates (l, ux, uy) of each of the `segments_out` equal parts of
    /// the rod (shared/docs/wire-format.md): the part's arc length `l = sum |x_{i+1} - x_i|`,
    /// and `(ux, uy) = (w_y, -w_x)` of the rotation vector `w = log(F_a^T F_b)` between the
    /// frames at the part's ends, in the part's base frame (shared/docs/model.md, section 2.1:
    /// `w = [-uy, ux, 0]`; the twist `w_z` has no PCC coordinate and is dropped).
    pub fn equivalent_coordinates(&self) -> DVector<f64> {
        let per = self.n / self.segments_out;
        let mut q = DVector::zeros(3 * self.segments_out);
        let mut base = self.node_frame(0);
        for c in 0..self.segments_out {
            let (a, b) = (c * per, (c + 1) * per);
            let l: f64 = (a..b).map(|i| (self.x[i + 1] - self.x[i]).norm()).sum();
            let end = self.node_frame(b);
            let w = so3_log(&base.tr_mul(&end));
            q[3 * c] = l;
            q[3 * c + 1] = w.y;
            q[3 * c + 2] = -w.x;
            base = end;
        }
        q
    }
}

/// The damping acts once per this interval (every `round(interval / h)` steps, over that
/// time), s: backward Euler is stable for any interval, and once per millisecond keeps its
/// cost off most steps.
pub const DAMPING_INTERVAL_S: f64 = 1e-3;

/// Drag rate of the start's dynamic relaxation, 1/s (about twice the lowest bending
/// frequency: near critical damping of the slowest mode).
pub const SETTLE_DRAG_PER_S: f64 = 12.0;
/// Largest node speed of a settled rod, m/s.
pub const SETTLE_SPEED_M_S: f64 = 1e-7;
/// Largest node speed accepted from a relaxation that has stopped improving (after 3 s), m/s:
/// an oscillation of 1e-5 m/s at the lowest mode is 2 um.
pub const SETTLE_STALLED_SPEED_M_S: f64 = 1e-5;
/// Longest relaxation, s of simulated time.
pub const SETTLE_MAX_S: f64 = 30.0;

impl Plant for CosseratPlant {
    fn model_kind(&self) -> PlantModel {
        PlantModel::Cosserat
    }

    fn add_obstacle(&mut self, obstacle: Box<dyn Surface>) {
        self.obstacles.push(obstacle);
        self.forces_valid = false;
    }

    fn set_disturbance(&mut self, disturbance: Option<Disturbance>) {
        self.disturbance = disturbance;
        self.forces_valid = false;
    }

    /// The actuator advances by exact steps of `h` with the command held (its own model), the
    /// rod by the scheme of the module docs with the chamber pressures of the actuator at the
    /// end of each step; `h = dt / ceil(dt / dt_s)`.
    fn step(&mut self, command_pa: &[f64], dt: f64) -> Result<PlantState, PlantError> {
        if command_pa.len() != self.chamber_pa.len() {
            return Err(PlantError::CommandLength {
                expected: self.chamber_pa.len(),
                got: command_pa.len(),
            });
        }
        self.commanded_pa.copy_from_slice(command_pa);
        let (steps, h) = self.split(dt);
        let cmd = <[f64; CHAMBERS]>::try_from(command_pa).ok();
        for _ in 0..steps {
            let next = match (&mut self.actuator, cmd) {
                (Some(act), Some(c)) => Some(act.step(c, h)),
                _ => cmd,
            };
            if next.is_none() {
                // A rod of another chamber count has no actuator model: pressures as commanded.
                self.chamber_pa.copy_from_slice(command_pa);
                self.forces_valid = false;
            }
            self.substep(h, next)?;
        }
        Ok(self.state())
    }

    fn step_with_pressures(&mut self, chamber_pa: &[f64], dt: f64) -> Result<(), PlantError> {
        if chamber_pa.len() != self.chamber_pa.len() {
            return Err(PlantError::CommandLength {
                expected: self.chamber_pa.len(),
                got: chamber_pa.len(),
            });
        }
        if self.chamber_pa != chamber_pa {
            self.chamber_pa.copy_from_slice(chamber_pa);
            self.forces_valid = false;
        }
        self.commanded_pa.copy_from_slice(chamber_pa);
        if let (Some(act), Ok(p)) = (&mut self.actuator, <[f64; CHAMBERS]>::try_from(chamber_pa)) {
            // Keep the actuator in step with the pressures forced on the chambers.
            *act = Actuator::new(&self.actuator_params, self.p_limits.0, self.p_limits.1, p);
        }
        let (steps, h) = self.split(dt);
        for _ in 0..steps {
            self.substep(h, None)?;
        }
        Ok(())
    }

    /// `q` holds the PCC-equivalent coordinates ([`CosseratPlant::equivalent_coordinates`]) and
    /// `q'` their difference quotient since the previous call (zero on the first).
    fn state(&mut self) -> PlantState {
        if !self.forces_valid {
            // Contact summary of the current state.
            self.forces();
        }
        let q = self.equivalent_coordinates();
        let qd = match &self.last_q {
            Some((t, q0)) if self.t_s > *t => (&q - q0) / (self.t_s - t),
            _ => DVector::zeros(q.len()),
        };
        self.last_q = Some((self.t_s, q.clone()));
        PlantState {
            t_s: self.t_s,
            q,
            qd,
            tip_m: self.x[self.n],
            tip_velocity_m_s: self.v[self.n],
            chamber_pa: self.chamber_pa.clone(),
            contact_force_n: self.last_contact_force,
            max_penetration_m: self.last_penetration,
        }
    }

    fn commanded_pa(&self) -> &[f64] {
        &self.commanded_pa
    }

    fn time_s(&self) -> f64 {
        self.t_s
    }

    fn energy(&mut self) -> f64 {
        self.kinetic_energy() + self.potential_energy()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::arm::{ArmModel, Statics};
    use crate::model::statics::solve_equilibrium;

    /// The PCC plant's static tip under `p` (shared/docs/model.md, section 2.4, on the plant's
    /// n = 4 model).
    fn pcc_static_tip(params: &Params, p: &[f64]) -> Vector3<f64> {
        let model = ArmModel::plant(&params.arm, &params.plant);
        let mut st = Statics::new(model.clone());
        let eq = solve_equilibrium(&mut st, p, &model.straight(0.5), 1e-10, 200);
        assert!(eq.converged, "PCC statics under {p:?}");
        st.update(&eq.q);
        st.tip()
    }

    /// A bent, sheared, twisted, stretched configuration with some velocity (deterministic).
    fn perturbed(params: &Params, p: &[f64]) -> CosseratPlant {
        let mut rod = CosseratPlant::new(params, p);
        let n = rod.n;
        let mut x = rod.x.clone();
        let mut r = rod.r.clone();
        let mut pos = Vector3::zeros();
        let mut frame = Matrix3::identity();
        for i in 0..n {
            let s = i as f64;
            frame *= so3_exp(&Vector3::new(
                0.03 * (0.3 * s).sin(),
                0.02 + 0.01 * (0.2 * s).cos(),
                0.01 * (0.5 * s).sin(),
            ));
            r[i] = frame * so3_exp(&Vector3::new(0.01, -0.02, 0.005));
            let stretch = 1.0 + 0.05 * (0.4 * s).cos();
            let shear = Vector3::new(0.01 * (0.7 * s).sin(), -0.008, stretch);
            pos += frame * shear * rod.l_ref;
            x[i + 1] = pos;
        }
        rod.set_configuration(&x, &r);
        rod
    }

    /// Virtual work: the forces and couples of the model are minus the gradient of its energy
    /// U, checked against central finite differences of U in every node coordinate and every
    /// element's three body rotations, with the chamber pressures on (so the chambers' internal
    /// loads do the virtual work `p A_d delta l_j`).
    #[test]
    fn forces_are_the_gradient_of_the_energy() {
        let mut params = Params::default_arm();
        params.plant.cosserat.elements = 8;
        let p = [1.0e5, 3.0e5, 2.0e5, 4.0e5, 0.5e5, 2.5e5];
        let mut rod = perturbed(&params, &p);
        assert!(rod.internal_forces());
        let h = 1e-7;
        let mut worst: f64 = 0.0;
        let scale = rod.force.iter().map(|f| f.norm()).fold(0.0, f64::max);
        for i in 1..=rod.n {
            for a in 0..3 {
                let x0 = rod.x[i];
                rod.x[i][a] = x0[a] + h;
                let up = rod.potential_energy();
                rod.x[i][a] = x0[a] - h;
                let down = rod.potential_energy();
                rod.x[i] = x0;
                let fd = -(up - down) / (2.0 * h);
                worst = worst.max((fd - rod.force[i][a]).abs() / scale);
            }
        }
        assert!(worst < 1e-6, "node forces: relative error {worst:e}");
        let tscale = rod.torque.iter().map(|t| t.norm()).fold(0.0, f64::max);
        let mut worst: f64 = 0.0;
        for i in 0..rod.n {
            for a in 0..3 {
                let r0 = rod.r[i];
                let mut d = Vector3::zeros();
                d[a] = h;
                rod.r[i] = r0 * so3_exp(&d);
                let up = rod.potential_energy();
                rod.r[i] = r0 * so3_exp(&-d);
                let down = rod.potential_energy();
                rod.r[i] = r0;
                let fd = -(up - down) / (2.0 * h);
                worst = worst.max((fd - rod.torque[i][a]).abs() / tscale);
            }
        }
        assert!(worst < 1e-6, "element couples: relative error {worst:e}");
    }

    /// The chamber lengths `l_j` of the module docs, by sections and chambers.
    fn chamber_lengths(rod: &CosseratPlant) -> Vec<f64> {
        let sections = rod.element_section[rod.n - 1] + 1;
        let mut out = vec![0.0; 3 * sections];
        for i in 0..rod.n {
            let nu = rod.r[i].tr_mul(&(rod.x[i + 1] - rod.x[i])) / rod.l_ref;
            for j in 0..3 {
                out[3 * rod.element_section[i] + j] += rod.l_ref * nu.z;
            }
        }
        for k in 0..rod.n {
            let th = so3_log(&rod.joint_rotation(k));
            for &(s, share) in &rod.joint_sections[k].parts {
                for j in 0..3 {
                    out[3 * s + j] += share * th.dot(&rod.chamber_arm[j]) / rod.chamber_area;
                }
            }
        }
        out
    }

    /// The chambers' internal loads do the virtual work `p_j A_d delta l_j` along a random
    /// virtual motion (every node and element moved): the difference of the forces with and
    /// without one chamber's pressure, paired with the motion, equals `p A_d` times the
    /// chamber length's central difference along it. And a uniformly bent section's chamber
    /// lengths are the PCC model's `l - r_d (ux cos beta + uy sin beta)` (shared/docs/model.md,
    /// section 2.2).
    #[test]
    fn chamber_loads_do_the_virtual_work_of_their_length_change() {
        let mut params = Params::default_arm();
        params.plant.cosserat.elements = 8;
        params.arm.gravity_m_s2 = 0.0;
        let mut rod = perturbed(&params, &[0.0; 6]);
        let n = rod.n;
        let dx: Vec<Vector3<f64>> = (0..=n)
            .map(|i| Vector3::new((i as f64).sin(), (2.0 * i as f64).cos(), 0.3) * 1e-3)
            .collect();
        let dphi: Vec<Vector3<f64>> = (0..n)
            .map(|i| Vector3::new((3.0 * i as f64).cos(), 0.5, (i as f64).sin()) * 1e-3)
            .collect();
        for chamber in 0..6 {
            let mut p = [0.0; 6];
            p[chamber] = 2.0e5;
            rod.chamber_pa.copy_from_slice(&[0.0; 6]);
            rod.internal_forces();
            let (f0, t0) = (rod.force.clone(), rod.torque.clone());
            rod.chamber_pa.copy_from_slice(&p);
            rod.internal_forces();
            let work: f64 = (1..=n)
                .map(|i| (rod.force[i] - f0[i]).dot(&dx[i]))
                .chain((0..n).map(|i| (rod.torque[i] - t0[i]).dot(&dphi[i])))
                .sum();
            let (x0, r0) = (rod.x.clone(), rod.r.clone());
            let eps = 1e-4;
            let mut lengths = [0.0; 2];
            for (sign, l) in [1.0, -1.0].iter().zip(lengths.iter_mut()) {
                for i in 1..=n {
                    rod.x[i] = x0[i] + dx[i] * (sign * eps);
                }
                for i in 0..n {
                    rod.r[i] = r0[i] * so3_exp(&(dphi[i] * (sign * eps)));
                }
                *l = chamber_lengths(&rod)[chamber];
            }
            rod.x = x0;
            rod.r = r0;
            let expected = 2.0e5 * rod.chamber_area * (lengths[0] - lengths[1]) / (2.0 * eps);
            assert!(
                (work - expected).abs() < 1e-6 * expected.abs().max(1e-3),
                "chamber {chamber}: virtual work {work} vs p A_d dl {expected}"
            );
        }
        // A uniform bend (ux, uy) of the whole rod, stretched: the PCC chamber lengths
        // (shared/docs/model.md, section 2.2).
        let (ux, uy, stretch) = (0.4, -0.25, 1.1);
        let kappa = Vector3::new(-uy, ux, 0.0) / 0.46;
        let mut x = vec![Vector3::zeros(); n + 1];
        let mut r = vec![Matrix3::identity(); n];
        for i in 0..n {
            r[i] = so3_exp(&(kappa * ((i as f64 + 0.5) * rod.l_ref)));
            x[i + 1] = x[i] + r[i] * Vector3::new(0.0, 0.0, stretch * rod.l_ref);
        }
        rod.set_configuration(&x, &r);
        let lengths = chamber_lengths(&rod);
        let beta = params.arm.beta_rad();
        for (j, l) in lengths.iter().enumerate() {
            let b = beta[j % 3];
            // The base section's joints cover its whole length; the tip section's stop half an
            // element short of the free end (no frame beyond the last element).
            let bent = if j < 3 { 0.23 } else { 0.23 - 0.5 * rod.l_ref };
            let pcc = stretch * 0.23 - 0.035 * (ux * b.cos() + uy * b.sin()) * bent / 0.46;
            assert!((l - pcc).abs() < 1e-12, "chamber {j}: {l} vs {pcc}");
        }
    }

    /// The straight hanging equilibrium, vented and at a uniform 150 kPa, is the PCC plant's
    /// static equilibrium within 0.5 mm (both hang straight; they differ only in how the
    /// weight stretches the arm).
    #[test]
    fn straight_hanging_equilibrium_matches_the_pcc_statics() {
        let params = Params::default_arm();
        for p in [0.0, 1.5e5] {
            let rod = CosseratPlant::settled(&params, &[p; 6]).expect("settles");
            let tip = rod.x[rod.n];
            let pcc = pcc_static_tip(&params, &[p; 6]);
            let d = (tip - pcc).norm();
            eprintln!("straight at {p} Pa: rod {tip:?} pcc {pcc:?}: {d:e} m");
            assert!(d < 0.5e-3, "at {p} Pa: rod tip {tip:?}, PCC {pcc:?}: {d} m");
            assert!(tip.x.abs() < 1e-9 && tip.y.abs() < 1e-9);
        }
    }

    /// Speed (not a check): simulated seconds per wall second at the default 40 elements in
    /// 1 ms chunks under the actuator.
    #[test]
    #[ignore = "a measurement: run with --ignored --nocapture"]
    fn realtime_factor() {
        let params = Params::default_arm();
        let mut rod = CosseratPlant::settled(&params, &[1.5e5; 6]).expect("settles");
        let cmd = [1.5e5, 3.0e5, 2.0e5, 1.5e5, 2.5e5, 1.0e5];
        let start = std::time::Instant::now();
        for _ in 0..2000 {
            rod.step(&cmd, 1e-3).expect("stable");
        }
        let wall = start.elapsed().as_secs_f64();
        eprintln!(
            "2 s simulated in {wall} s: {}x, tip {:?}",
            2.0 / wall,
            rod.x[rod.n]
        );
    }

    /// The fast rotation update is `r exp(phi)`, and `so3_log` inverts `so3_exp` on both
    /// sides of their series switches.
    #[test]
    fn rotation_update_and_log_invert_the_exponential() {
        let r = so3_exp(&Vector3::new(0.3, -1.1, 0.7));
        for scale in [1e-9, 1e-3, 0.009, 0.011, 0.05, 0.3, 2.0] {
            let phi = Vector3::new(0.6, -0.3, 0.74) * scale;
            let d = rotated(&r, &phi) - r * so3_exp(&phi);
            assert!(d.amax() < 1e-15, "{scale}: {d}");
            let back = so3_log(&so3_exp(&phi));
            assert!(
                (back - phi).amax() < 1e-15 * (1.0 + scale),
                "{scale}: {back} vs {phi}"
            );
        }
    }

    /// A copy of the dynamic state, to run several motions from one point.
    type Snapshot = (
        Vec<Vector3<f64>>,
        Vec<Vector3<f64>>,
        Vec<Matrix3<f64>>,
        Vec<Vector3<f64>>,
        f64,
        u64,
    );

    fn snapshot(rod: &CosseratPlant) -> Snapshot {
        (
            rod.x.clone(),
            rod.v.clone(),
            rod.r.clone(),
            rod.w.clone(),
            rod.t_s,
            rod.steps,
        )
    }

    fn restore(rod: &mut CosseratPlant, s: &Snapshot) {
        rod.x.clone_from(&s.0);
        rod.v.clone_from(&s.1);
        rod.r.clone_from(&s.2);
        rod.w.clone_from(&s.3);
        rod.t_s = s.4;
        rod.steps = s.5;
        rod.forces_valid = false;
    }

    /// The decoupled motions of the straight hanging rod.
    #[derive(Debug, Clone, Copy, PartialEq)]
    enum Motion {
        /// Node x and element rotation about y, with their rates.
        Bending,
        /// Node z and its rate.
        Axial,
        /// Element rotation about z and its rate.
        Torsion,
    }

    /// The state coordinate `index` of `motion`: (what, element or node index - 1, axis);
    /// what = 0 position, 1 rotation, 2 velocity, 3 angular velocity.
    fn coordinate(motion: Motion, n: usize, index: usize) -> (usize, usize, usize) {
        let (block, i) = (index / n, index % n);
        match motion {
            Motion::Bending => [(0, i, 0), (1, i, 1), (2, i, 0), (3, i, 1)][block],
            Motion::Axial => [(0, i, 2), (2, i, 2)][block],
            Motion::Torsion => [(1, i, 2), (3, i, 2)][block],
        }
    }

    /// A damped mode: frequency `|s| / 2 pi` (Hz) and damping ratio `-Re s / |s|` of a root s.
    #[derive(Debug, Clone, Copy)]
    struct RodMode {
        hz: f64,
        zeta: f64,
    }

    /// The modes of `motion` about the rod's current (straight, equilibrium) state under the
    /// pressures `p`: the eigenvalues `lambda` of the linearised 1 ms map of the simulation
    /// itself (integrator and damping included; central differences), `s = ln(lambda) / 1 ms`.
    /// This is the free decay of every small motion at once. Underdamped modes below 100 Hz,
    /// by frequency.
    fn modes(rod: &mut CosseratPlant, p: &[f64], motion: Motion) -> Vec<RodMode> {
        let n = rod.n;
        let dim = if motion == Motion::Bending {
            4 * n
        } else {
            2 * n
        };
        let snap = snapshot(rod);
        let dt = 1e-3;
        let eps = 1e-7;
        let mut phi = nalgebra::DMatrix::zeros(dim, dim);
        let mut out = [nalgebra::DVector::zeros(dim), nalgebra::DVector::zeros(dim)];
        for col in 0..dim {
            for (sign, o) in [1.0, -1.0].iter().zip(out.iter_mut()) {
                restore(rod, &snap);
                let (what, i, axis) = coordinate(motion, n, col);
                let mut d = Vector3::zeros();
                d[axis] = sign * eps;
                match what {
                    0 => rod.x[i + 1] += d,
                    1 => rod.r[i] *= so3_exp(&d),
                    2 => rod.v[i + 1] += d,
                    _ => rod.w[i] += d,
                }
                rod.step_with_pressures(p, dt).expect("stable");
                for row in 0..dim {
                    let (what, i, axis) = coordinate(motion, n, row);
                    o[row] = match what {
                        0 => rod.x[i + 1][axis] - snap.0[i + 1][axis],
                        1 => so3_log(&snap.2[i].tr_mul(&rod.r[i]))[axis],
                        2 => rod.v[i + 1][axis] - snap.1[i + 1][axis],
                        _ => rod.w[i][axis] - snap.3[i][axis],
                    };
                }
            }
            phi.set_column(col, &((&out[0] - &out[1]) / (2.0 * eps)));
        }
        restore(rod, &snap);
        let mut modes: Vec<RodMode> = phi
            .complex_eigenvalues()
            .iter()
            .filter(|l| l.im > 1e-12)
            .map(|l| {
                let s = l.ln() / dt;
                RodMode {
                    hz: s.norm() / std::f64::consts::TAU,
                    zeta: -s.re / s.norm(),
                }
            })
            .filter(|m| m.hz < 100.0)
            .collect();
        modes.sort_by(|a, b| a.hz.total_cmp(&b.hz));
        modes
    }

    /// The default damping gives the modes of a real arm at the start pose (straight, 150
    /// kPa): the first bending mode zeta in [0.15, 0.25], the second bending mode near 4-5 Hz
    /// with zeta in [0.1, 0.2], the first torsion mode lightly damped (zeta < 0.1). Prints the
    /// table of shared/docs/model.md beside the PCC plant's modes.
    #[test]
    fn modes_have_the_damping_of_a_real_arm() {
        let params = Params::default_arm();
        let p = [1.5e5; 6];
        let mut rod = CosseratPlant::settled(&params, &p).expect("settles");
        let bending = modes(&mut rod, &p, Motion::Bending);
        let axial = modes(&mut rod, &p, Motion::Axial);
        let torsion = modes(&mut rod, &p, Motion::Torsion);
        eprintln!("cosserat bending: {:?}", &bending[..bending.len().min(4)]);
        eprintln!("cosserat axial: {:?}", &axial[..axial.len().min(3)]);
        eprintln!("cosserat torsion: {:?}", &torsion[..torsion.len().min(3)]);
        let model = ArmModel::plant(&params.arm, &params.plant);
        let mut st = Statics::new(model.clone());
        let eq = solve_equilibrium(&mut st, &p, &model.straight(0.5), 1e-10, 200);
        let pcc = super::super::modal_analysis(
            &model,
            &super::super::joint_damping(&model, &params.plant),
            &eq.q,
        );
        for m in &pcc {
            eprintln!(
                "pcc mode: {:.3} Hz zeta {:.3} axial share {:.2}",
                m.omega_rad_s / std::f64::consts::TAU,
                m.damping_ratio,
                m.axial_share
            );
        }
        assert!((0.15..=0.25).contains(&bending[0].zeta), "{bending:?}");
        assert!((3.5..=6.0).contains(&bending[1].hz), "{bending:?}");
        assert!((0.1..=0.2).contains(&bending[1].zeta), "{bending:?}");
        assert!(torsion[0].zeta < 0.1, "{torsion:?}");
    }

    /// Which damping term damps which mode: the modes with one damping term at a time (a
    /// tuning aid, not a check).
    #[test]
    #[ignore = "a measurement: run with --ignored --nocapture"]
    fn damping_contributions() {
        let p = [1.5e5; 6];
        for term in 1..5 {
            let mut params = Params::default_arm();
            let c = &mut params.plant.cosserat;
            let (a, b, t, x) = (
                c.damping_mass_rate_per_s,
                c.damping_bending_time_s,
                c.damping_torsion_time_s,
                c.damping_axial_time_s,
            );
            c.damping_mass_rate_per_s = if term == 1 { a } else { 0.0 };
            c.damping_bending_time_s = if term == 2 { b } else { 0.0 };
            c.damping_torsion_time_s = if term == 3 { t } else { 0.0 };
            c.damping_axial_time_s = if term == 4 { x } else { 0.0 };
            let mut rod = CosseratPlant::settled(&params, &p).expect("settles");
            let bending = modes(&mut rod, &p, Motion::Bending);
            let axial = modes(&mut rod, &p, Motion::Axial);
            let torsion = modes(&mut rod, &p, Motion::Torsion);
            eprintln!(
                "term {term}: bending {:?}\n  axial {:?}\n  torsion {:?}",
                &bending[..3],
                &axial[..2],
                &torsion[..2]
            );
        }
    }

    /// The free decay of the first bending mode (the tip released from a 1 N side push) has
    /// the frequency and damping ratio of the linearised map's first bending mode (10 %, 0.03).
    #[test]
    fn free_decay_of_the_first_bending_mode_matches_the_modes() {
        let params = Params::default_arm();
        let p = [1.5e5; 6];
        let mut rod = CosseratPlant::settled(&params, &p).expect("settles");
        let first = modes(&mut rod, &p, Motion::Bending)[0];
        rod.set_disturbance(Some(Disturbance {
            force_n: Vector3::new(1.0, 0.0, 0.0),
            start_s: 0.0,
            end_s: f64::INFINITY,
            arc_fraction: 1.0,
        }));
        for _ in 0..300 {
            rod.step_with_pressures(&p, 0.01).expect("stable");
        }
        rod.set_disturbance(None);
        let x0 = 0.0;
        let mut trace = Vec::new();
        for _ in 0..4000 {
            rod.step_with_pressures(&p, 1e-3).expect("stable");
            trace.push((rod.t_s, rod.x[rod.n].x - x0));
        }
        // Peaks after the higher modes have died out.
        let t_release = trace[0].0 - 1e-3;
        let peaks: Vec<(f64, f64)> = trace
            .windows(3)
            .filter(|w| w[1].1 > w[0].1 && w[1].1 >= w[2].1 && w[1].1 > 0.0)
            .map(|w| w[1])
            .filter(|(t, _)| t - t_release > 0.6)
            .collect();
        assert!(peaks.len() >= 2, "{peaks:?}");
        let period = peaks[1].0 - peaks[0].0;
        let dec = (peaks[0].1 / peaks[1].1).ln();
        let zeta = dec / (4.0 * std::f64::consts::PI.powi(2) + dec * dec).sqrt();
        let hz = 1.0 / period / (1.0 - zeta * zeta).sqrt();
        eprintln!("free decay: {hz} Hz zeta {zeta}; linearised {first:?}");
        assert!((hz / first.hz - 1.0).abs() < 0.1, "{hz} Hz vs {first:?}");
        assert!((zeta - first.zeta).abs() < 0.03, "{zeta} vs {first:?}");
    }

    /// The constant-curvature arc `x(s) = (1 + eps) int_0^s exp(t [kappa]x) e3 dt` (midpoint
    /// rule, 20000 steps).
    fn arc_point(kappa: &Vector3<f64>, stretch: f64, s: f64) -> Vector3<f64> {
        let steps = 20_000;
        let ds = s / steps as f64;
        (0..steps)
            .map(|k| so3_exp(&(kappa * ((k as f64 + 0.5) * ds))) * E3 * (stretch * ds))
            .sum()
    }

    /// Without gravity, equal pressures in both sections bend the whole rod uniformly: every
    /// node lies on the constant-curvature arc (curvature `B^-1 sum p_j A_d (r_j x e3)`, stretch
    /// `1 + sum p_j A_d / (3 E A_s)`) within 0.1 mm; and the equivalent coordinates of each
    /// segment are the PCC coordinates (l, ux, uy) of that arc (shared/docs/model.md, section 1).
    /// `[plant] pressure_offsets_pa`: the rod's load of every section under `p` with offsets
    /// `delta` is its load under `p - delta` without them.
    #[test]
    fn chamber_offsets_shift_the_rods_load() {
        let params = Params::default_arm();
        let delta = [8.0e3, -5.0e3, 3.0e3, -6.0e3, 4.0e3, 1.0e4];
        let p = [0.5e5, 3.0e5, 1.0e5, 2.0e5, 1.5e5, 1.0e5];
        let shifted: Vec<f64> = p.iter().zip(&delta).map(|(p, d)| p - d).collect();
        let mut with = params.clone();
        with.plant.pressure_offsets_pa = Some(delta.to_vec());
        let rod = CosseratPlant::new(&with, &p);
        let reference = CosseratPlant::new(&params, &shifted);
        for s in 0..2 {
            let (a, b) = (rod.section_load(s), reference.section_load(s));
            assert!((a.0 - b.0).abs() < 1e-6, "section {s}: {a:?} vs {b:?}");
            assert!((a.1 - b.1).norm() < 1e-9, "section {s}: {a:?} vs {b:?}");
        }
        let plain = CosseratPlant::new(&params, &p);
        assert!((plain.section_load(0).0 - rod.section_load(0).0).abs() > 1e3);
    }

    #[test]
    fn uniform_bend_without_gravity_is_the_constant_curvature_arc() {
        let mut params = Params::default_arm();
        params.arm.gravity_m_s2 = 0.0;
        let p = [0.5e5, 3.0e5, 1.0e5, 0.5e5, 3.0e5, 1.0e5];
        let rod = CosseratPlant::settled(&params, &p).expect("settles");
        let (p_sum, couple) = rod.section_load(0);
        let kappa = couple.component_div(&rod.bend_twist);
        let stretch = 1.0 + p_sum * rod.chamber_area / rod.shear_axial.z;
        let mut worst: f64 = 0.0;
        for (j, x) in rod.x.iter().enumerate() {
            let expected = arc_point(&kappa, stretch, j as f64 * rod.l_ref);
            worst = worst.max((x - expected).norm());
        }
        let tip = arc_point(&kappa, stretch, 0.46);
        eprintln!(
            "uniform bend: tip {:?} vs arc {tip:?}; worst node {worst:e} m",
            rod.x[rod.n]
        );
        assert!(worst < 1e-4, "worst node off the arc by {worst} m");
        assert!((tip - Vector3::zeros()).norm() > 0.1);
        // The PCC coordinates of a quarter: l = stretch L0 / 4, (ux, uy) = (w_y, -w_x) of
        // its rotation vector w = kappa L0 / 4.
        let q = rod.equivalent_coordinates();
        for c in 0..4 {
            let w = kappa * (0.46 / 4.0);
            let expected = [stretch * 0.46 / 4.0, w.y, -w.x];
            for a in 0..3 {
                assert!(
                    (q[3 * c + a] - expected[a]).abs() < 2e-4 * expected[0].max(w.norm()),
                    "segment {c}: {q:?} vs {expected:?}"
                );
            }
        }
    }

    /// Energy is conserved without damping: the undamped rod under constant pressures,
    /// released swinging and twisting, keeps its total energy within 1e-3 of its peak kinetic
    /// energy over 2 s at the default step (velocity Verlet: a bounded O(h^2) oscillation, no
    /// drift).
    #[test]
    fn energy_is_conserved_without_damping() {
        let params = Params::default_arm();
        let p = [1.0e5, 2.0e5, 1.5e5, 1.0e5, 2.5e5, 1.0e5];
        let mut rod = CosseratPlant::settled(&params, &p).expect("settles");
        rod.set_undamped();
        let n = rod.n;
        let v: Vec<Vector3<f64>> = (0..=n)
            .map(|i| {
                let s = i as f64 / n as f64;
                Vector3::new(0.4 * s * s, -0.2 * s, 0.05 * s)
            })
            .collect();
        let w: Vec<Vector3<f64>> = (0..n).map(|_| Vector3::new(0.1, 0.3, 2.0)).collect();
        rod.set_velocities(&v, &w);
        let e0 = rod.energy();
        let mut worst: f64 = 0.0;
        let mut first_half: f64 = 0.0;
        let mut peak: f64 = 0.0;
        for k in 0..2000 {
            rod.step_with_pressures(&p, 1e-3).expect("stable");
            peak = peak.max(rod.kinetic_energy());
            let d = (rod.energy() - e0).abs();
            worst = worst.max(d);
            if k < 1000 {
                first_half = first_half.max(d);
            }
        }
        eprintln!(
            "energy: peak kinetic {peak} J, largest deviation {worst:e} J ({:e} of it), first second {first_half:e} J",
            worst / peak
        );
        assert!(peak > 0.05, "the rod moves: {peak} J");
        assert!(
            worst < 1e-3 * peak,
            "energy deviation {worst} J of {peak} J"
        );
    }

    /// The feedforward pressures (controller model, static) of the paper's waypoints.
    fn waypoint_pressures(params: &Params) -> Vec<(Vector3<f64>, Vec<f64>)> {
        use crate::control::feedforward::{Feedforward, FeedforwardModel};
        use crate::trajectory::TrajectorySample;
        let mut ff = Feedforward::new(params, Vec::new(), FeedforwardModel::Static);
        [
            (0.0, 0.56),
            (0.1, 0.57),
            (0.2, 0.53),
            (0.16, 0.53),
            (-0.2, 0.53),
        ]
        .iter()
        .map(|&(x, z)| {
            let target = Vector3::new(x, 0.0, z);
            let sp = ff.setpoint(0.0, &TrajectorySample::at_rest(target));
            (target, sp.p_ff_pa.as_slice().to_vec())
        })
        .collect()
    }

    /// Convergence in N and the static tips at the waypoints' feedforward pressures beside the
    /// PCC plant's (printed for shared/docs/model.md): 40 and 80 elements agree within 0.5 mm,
    /// and the rod is within 15 mm of the PCC plant at every waypoint (not the same model:
    /// the differences are the point).
    #[test]
    fn static_tips_converge_in_n_and_stay_near_the_pcc_plant() {
        let params = Params::default_arm();
        let waypoints = waypoint_pressures(&params);
        for (target, p) in &waypoints {
            let rod = CosseratPlant::settled(&params, p).expect("settles");
            let tip = rod.x[rod.n];
            let pcc = pcc_static_tip(&params, p);
            eprintln!(
                "waypoint {:?}: p {:?} kPa, rod {:?}, pcc {:?}, |rod - pcc| {:.2} mm",
                target.as_slice(),
                p.iter().map(|v| (v / 1e3).round()).collect::<Vec<_>>(),
                tip.as_slice(),
                pcc.as_slice(),
                (tip - pcc).norm() * 1e3
            );
            assert!((tip - pcc).norm() < 0.015, "{tip:?} vs {pcc:?}");
        }
        let p = &waypoints[2].1;
        let mut tips = Vec::new();
        for (n, dt) in [(20, 5e-4), (40, 2.5e-4), (80, 1.25e-4)] {
            let mut params = Params::default_arm();
            params.plant.cosserat.elements = n;
            params.plant.cosserat.dt_s = dt;
            let rod = CosseratPlant::settled(&params, p).expect("settles");
            eprintln!("N = {n}: tip {:?}", rod.x[rod.n].as_slice());
            tips.push(rod.x[rod.n]);
        }
        let d = (tips[1] - tips[2]).norm();
        eprintln!(
            "20 -> 40: {:.3} mm, 40 -> 80: {:.3} mm",
            (tips[0] - tips[1]).norm() * 1e3,
            d * 1e3
        );
        assert!(d < 0.5e-3, "40 -> 80 elements moved the tip {d} m");
        assert!(d < (tips[0] - tips[1]).norm(), "converging");
    }

    /// The default step against a step 8 times finer: the tip of a 1 s pressure-step response
    /// (through the actuator) agrees within 0.05 mm.
    #[test]
    fn default_step_is_accurate_against_a_fine_step() {
        let params = Params::default_arm();
        let p0 = [1.5e5; 6];
        let cmd = [1.0e5, 3.5e5, 2.0e5, 1.0e5, 3.0e5, 1.5e5];
        let mut coarse = CosseratPlant::settled(&params, &p0).expect("settles");
        let mut fine = CosseratPlant::settled(&params, &p0).expect("settles");
        fine.set_step(params.plant.cosserat.dt_s / 8.0);
        let mut worst: f64 = 0.0;
        for _ in 0..1000 {
            let a = coarse.step(&cmd, 1e-3).expect("stable").tip_m;
            let b = fine.step(&cmd, 1e-3).expect("stable").tip_m;
            worst = worst.max((a - b).norm());
        }
        eprintln!(
            "step {} vs {}: worst tip difference {worst:e} m",
            params.plant.cosserat.dt_s,
            params.plant.cosserat.dt_s / 8.0
        );
        assert!(worst < 5e-5, "{worst} m");
    }

    /// A step beyond the stability limit ends in a clean `Diverged` error with the time, not a
    /// panic or non-finite state handed out.
    #[test]
    fn an_unstable_step_is_reported_as_divergence() {
        let params = Params::default_arm();
        let mut rod = CosseratPlant::settled(&params, &[1.5e5; 6]).expect("settles");
        rod.set_step(2e-3);
        let mut result = Ok(());
        for _ in 0..2000 {
            result = rod
                .step(&[3.0e5, 0.0, 0.0, 0.0, 3.0e5, 0.0], 1e-3)
                .map(|_| ());
            if result.is_err() {
                break;
            }
        }
        match result {
            Err(PlantError::Diverged { t_s }) => assert!(t_s > 0.0 && t_s < 2.1),
            other => panic!("expected a divergence, got {other:?}"),
        }
    }

    /// A stiff, light arm (E x1.3, mass x0.8, the corner of the robustness sweep's family)
    /// diverges at the default 2.5e-4 s step within a second of a step in pressure; the step
    /// the plant takes by itself is below its stability limit and holds. The nominal arm keeps
    /// the configured step.
    #[test]
    fn a_stiff_light_arm_gets_a_stable_step() {
        let nominal = Params::default_arm();
        let rod = CosseratPlant::settled(&nominal, &[1.5e5; 6]).expect("settles");
        assert_eq!(rod.step_s(), nominal.plant.cosserat.dt_s);
        let mut params = nominal.clone();
        params.arm.elastic_modulus_pa *= 1.3;
        params.arm.mass_kg *= 0.8;
        let run = |fixed: Option<f64>| {
            let mut rod = CosseratPlant::settled(&params, &[1.5e5; 6]).expect("settles");
            if let Some(dt) = fixed {
                rod.set_step(dt);
            }
            let step = rod.step_s();
            let result = (0..1000).try_for_each(|_| {
                rod.step(&[3.0e5, 0.0, 0.0, 0.0, 3.0e5, 0.0], 1e-3)
                    .map(|_| ())
            });
            (step, result)
        };
        let (step, result) = run(None);
        assert!(step < 0.85 * nominal.plant.cosserat.dt_s, "{step}");
        assert!(result.is_ok(), "{result:?}");
        let (_, result) = run(Some(nominal.plant.cosserat.dt_s));
        assert!(
            matches!(result, Err(PlantError::Diverged { .. })),
            "the configured step was expected to diverge: {result:?}"
        );
    }
}
