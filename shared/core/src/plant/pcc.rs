//! The piecewise-constant-curvature plant (shared/docs/model.md, section 2.10): the n = 4
//! point-mass arm with joint damping, penalty contact with obstacles, a point disturbance, and the
//! pressure actuator, integrated with a documented fixed-step scheme. A plain struct: command and
//! dt in, state out; no IO.
//!
//! Integration: the actuator is advanced by exact-exponential steps of `h` (its own model), and
//! the mechanics by the classical fourth-order Runge-Kutta scheme over the same `h` with the
//! chamber pressures of the step held constant (zero-order hold). `h = dt / ceil(dt / dt_s)`
//! where `dt_s` is the configured plant step, so any outer step (a control period) is split into
//! equal plant steps.

use nalgebra::{DVector, Vector3};

use crate::actuator::{Actuator, CHAMBERS};
use crate::config::{ContactParams, Params};
use crate::model::arm::ArmModel;
use crate::model::dynamics::{Dynamics, PointForce};
use crate::model::kinematics::{BackbonePoint, COORDS_PER_SEGMENT};

use super::{Disturbance, PlantError, PlantState, Surface};

/// The simulated arm.
#[derive(Debug)]
pub struct PccPlant {
    dynamics: Dynamics,
    contact: ContactParams,
    obstacles: Vec<Box<dyn Surface>>,
    disturbance: Option<Disturbance>,
    plant_dt_s: f64,
    actuator_params: crate::config::ActuatorParams,
    p_limits: (f64, f64),
    t_s: f64,
    q: DVector<f64>,
    qd: DVector<f64>,
    /// Chamber pressures acting on the mechanics, Pa.
    chamber_pa: Vec<f64>,
    /// The pressure actuator between command and chambers.
    actuator: Option<Actuator>,
    /// Last command given to [`PccPlant::step`], Pa.
    commanded_pa: Vec<f64>,
    contact_points: usize,
    last_contact_force: Vector3<f64>,
    last_penetration: f64,
    /// Buffers of the Runge-Kutta step.
    work: Rk4Work,
    /// The generalised force `-A delta` of the chambers' static offsets (`[plant]
    /// pressure_offsets_pa`: the mechanics see `p - delta`); None without offsets.
    offset_force: Option<DVector<f64>>,
}

/// The buffers of one Runge-Kutta step, kept so that a step does not allocate.
#[derive(Debug, Clone, Default)]
struct Rk4Work {
    /// Stage configuration.
    q: DVector<f64>,
    /// Stage velocities (the first: the step's initial velocity).
    v: [DVector<f64>; 4],
    /// Stage accelerations.
    a: [DVector<f64>; 4],
    /// Pressure force `A p` of the step's held pressures.
    pressure_force: DVector<f64>,
    /// External force of the current stage.
    force: DVector<f64>,
}

impl Rk4Work {
    /// Sizes every buffer for `n` coordinates (allocates only when `n` changes).
    fn resize(&mut self, n: usize) {
        let all = std::iter::once(&mut self.q)
            .chain(&mut self.v)
            .chain(&mut self.a)
            .chain([&mut self.pressure_force, &mut self.force]);
        for b in all {
            if b.len() != n {
                *b = DVector::zeros(n);
            }
        }
    }
}

/// One Runge-Kutta stage state: `q = q0 + v h`, `v_out = v0 + a h`.
fn rk4_stage(
    q0: &DVector<f64>,
    v0: &DVector<f64>,
    v: &DVector<f64>,
    a: &DVector<f64>,
    h: f64,
    q: &mut DVector<f64>,
    v_out: &mut DVector<f64>,
) {
    for i in 0..q.len() {
        q[i] = q0[i] + v[i] * h;
        v_out[i] = v0[i] + a[i] * h;
    }
}

impl PccPlant {
    /// The plant of `params` at rest in configuration `q0` with chamber pressures `p0`.
    pub fn new(params: &Params, q0: DVector<f64>, p0: &[f64]) -> Self {
        let model = ArmModel::plant(&params.arm, &params.plant);
        Self::with_model(model, params, q0, p0)
    }

    /// A plant on an explicit model (scaling studies use other segment counts).
    pub fn with_model(model: ArmModel, params: &Params, q0: DVector<f64>, p0: &[f64]) -> Self {
        assert_eq!(q0.len(), model.coords(), "q0 must have 3n entries");
        assert_eq!(
            p0.len(),
            model.chambers(),
            "one initial pressure per chamber"
        );
        let damping = joint_damping(&model, &params.plant);
        // Contact spheres: the mass points plus every segment's ends (the tip included).
        let mut extra = vec![BackbonePoint {
            segment: 0,
            fraction: 0.0,
        }];
        extra.extend((0..model.segments).map(BackbonePoint::segment_tip));
        let contact_points = model.mass_points.len() + extra.len();
        let n = model.coords();
        // The pressure force is linear in p and constant in q: the offsets' part once.
        let offset_force = params.plant.pressure_offsets_pa.as_ref().map(|o| {
            let minus: Vec<f64> = (0..model.chambers())
                .map(|j| -o.get(j).copied().unwrap_or(0.0))
                .collect();
            let mut f = DVector::zeros(n);
            model.add_pressure_force(&minus, &mut f);
            f
        });
        let dynamics = Dynamics::new(model, damping, &extra);
        Self {
            dynamics,
            contact: params.contact.clone(),
            obstacles: Vec::new(),
            disturbance: None,
            plant_dt_s: params.plant.dt_s,
            actuator_params: params.actuator.clone(),
            p_limits: (params.arm.p_min_pa, params.arm.p_max_pa),
            t_s: 0.0,
            q: q0,
            qd: DVector::zeros(n),
            chamber_pa: p0.to_vec(),
            actuator: <[f64; CHAMBERS]>::try_from(p0).ok().map(|init| {
                Actuator::new(
                    &params.actuator,
                    params.arm.p_min_pa,
                    params.arm.p_max_pa,
                    init,
                )
            }),
            commanded_pa: p0.to_vec(),
            contact_points,
            last_contact_force: Vector3::zeros(),
            last_penetration: 0.0,
            work: Rk4Work::default(),
            offset_force,
        }
    }

    /// Adds an obstacle.
    pub fn add_obstacle(&mut self, obstacle: Box<dyn Surface>) {
        self.obstacles.push(obstacle);
    }

    /// Sets (or clears) the disturbance.
    pub fn set_disturbance(&mut self, disturbance: Option<Disturbance>) {
        self.disturbance = disturbance;
    }

    /// Sets the longest internal integration step, s (finer steps for accuracy studies).
    pub fn set_step(&mut self, dt_s: f64) {
        assert!(
            dt_s > 0.0 && dt_s.is_finite(),
            "the plant step must be positive"
        );
        self.plant_dt_s = dt_s;
    }

    /// Sets the joint damping (tests: D = 0 for energy conservation).
    pub fn set_damping(&mut self, damping: DVector<f64>) {
        assert_eq!(damping.len(), self.dynamics.model.coords());
        self.dynamics.damping = damping;
    }

    /// The plant's model.
    pub fn model(&self) -> &ArmModel {
        &self.dynamics.model
    }

    /// Simulated time, s.
    pub fn time_s(&self) -> f64 {
        self.t_s
    }

    /// Configuration q.
    pub fn q(&self) -> &DVector<f64> {
        &self.q
    }

    /// Velocity q'.
    pub fn qd(&self) -> &DVector<f64> {
        &self.qd
    }

    /// Total mechanical energy at the current state, J.
    pub fn energy(&mut self) -> f64 {
        let (q, qd) = (self.q.clone(), self.qd.clone());
        self.dynamics.evaluate(&q, &qd);
        self.dynamics.total_energy(&q, &qd)
    }

    /// Generalised forces of contact, disturbance and pressure at a stage state: `f` is set to
    /// `pressure_force` (the pressure force `A p`, held over the step) plus the contact and
    /// disturbance forces. Returns the sum of the contact forces and the deepest penetration.
    fn external_into(
        &mut self,
        q: &DVector<f64>,
        t: f64,
        pressure_force: &DVector<f64>,
        f: &mut DVector<f64>,
    ) -> (Vector3<f64>, f64) {
        f.copy_from(pressure_force);
        let mut total = Vector3::zeros();
        let mut deepest: f64 = 0.0;
        if !self.obstacles.is_empty() {
            let r = self.dynamics.model.contact_radius_m;
            let kin = &self.dynamics.kin;
            for k in 0..self.contact_points {
                let x = kin.positions[k];
                let v = kin.velocities[k];
                for ob in &self.obstacles {
                    let Some((depth, normal)) = ob.sphere_contact(&x, r) else {
                        continue;
                    };
                    deepest = deepest.max(depth);
                    let force = super::contact_force(&self.contact, depth, &normal, &v);
                    total += force;
                    f.gemv_tr(1.0, &kin.jacobian(k), &force, 1.0);
                }
            }
        }
        if let Some(d) = self.disturbance
            && t >= d.start_s
            && t < d.end_s
        {
            let point = arc_length_point(q, d.arc_fraction);
            let pf = PointForce {
                point,
                force_n: d.force_n,
            };
            self.dynamics.add_point_force(q, &pf, f);
        }
        (total, deepest)
    }

    /// The acceleration `q''` at a stage state `(q, q', t)` into `qdd`, with the pressure force
    /// `pressure_force` and `force` as scratch for the external force.
    fn derivative(
        &mut self,
        q: &DVector<f64>,
        qd: &DVector<f64>,
        t: f64,
        pressure_force: &DVector<f64>,
        force: &mut DVector<f64>,
        qdd: &mut DVector<f64>,
    ) -> Result<(), PlantError> {
        self.dynamics
            .evaluate_with(q, qd, !self.obstacles.is_empty());
        let (total, deepest) = self.external_into(q, t, pressure_force, force);
        self.last_contact_force = total;
        self.last_penetration = deepest;
        if self.dynamics.acceleration_into(qd, force, qdd) && qdd.iter().all(|v| v.is_finite()) {
            Ok(())
        } else {
            Err(PlantError::Diverged { t_s: t })
        }
    }

    /// One classical Runge-Kutta step of length `h` with the chamber pressures held.
    fn rk4(&mut self, h: f64) -> Result<(), PlantError> {
        // The buffers are taken out of `self` for the step (no allocation) and always put back.
        let mut w = std::mem::take(&mut self.work);
        let result = self.rk4_with(h, &mut w);
        self.work = w;
        result
    }

    /// [`PccPlant::rk4`] on the buffers `w`; on success the new state is swapped in from `w`.
    fn rk4_with(&mut self, h: f64, w: &mut Rk4Work) -> Result<(), PlantError> {
        w.resize(self.q.len());
        let Rk4Work {
            q: qs,
            v: [v1, v2, v3, v4],
            a: [a1, a2, a3, a4],
            pressure_force: pf,
            force,
        } = w;
        pf.fill(0.0);
        self.dynamics.model.add_pressure_force(&self.chamber_pa, pf);
        if let Some(f) = &self.offset_force {
            *pf += f;
        }
        let t0 = self.t_s;
        let half = 0.5 * h;
        qs.copy_from(&self.q);
        v1.copy_from(&self.qd);
        self.derivative(qs, v1, t0, pf, force, a1)?;
        rk4_stage(&self.q, &self.qd, v1, a1, half, qs, v2);
        self.derivative(qs, v2, t0 + half, pf, force, a2)?;
        rk4_stage(&self.q, &self.qd, v2, a2, half, qs, v3);
        self.derivative(qs, v3, t0 + half, pf, force, a3)?;
        rk4_stage(&self.q, &self.qd, v3, a3, h, qs, v4);
        self.derivative(qs, v4, t0 + h, pf, force, a4)?;
        // The new state into `qs` and `v1`.
        let sixth = h / 6.0;
        for i in 0..qs.len() {
            qs[i] = self.q[i] + (self.qd[i] + v2[i] * 2.0 + v3[i] * 2.0 + v4[i]) * sixth;
            v1[i] = self.qd[i] + (a1[i] + a2[i] * 2.0 + a3[i] * 2.0 + a4[i]) * sixth;
        }
        if qs.iter().chain(v1.iter()).any(|v| !v.is_finite()) {
            return Err(PlantError::Diverged { t_s: t0 });
        }
        std::mem::swap(&mut self.q, qs);
        std::mem::swap(&mut self.qd, v1);
        self.t_s = t0 + h;
        Ok(())
    }

    /// Advances the mechanics by `dt` with the chamber pressures `chamber_pa` acting (no
    /// actuator dynamics), in equal steps no longer than the configured plant step.
    pub fn step_with_pressures(&mut self, chamber_pa: &[f64], dt: f64) -> Result<(), PlantError> {
        if chamber_pa.len() != self.chamber_pa.len() {
            return Err(PlantError::CommandLength {
                expected: self.chamber_pa.len(),
                got: chamber_pa.len(),
            });
        }
        self.chamber_pa.copy_from_slice(chamber_pa);
        self.commanded_pa.copy_from_slice(chamber_pa);
        if let (Some(act), Ok(p)) = (&mut self.actuator, <[f64; CHAMBERS]>::try_from(chamber_pa)) {
            // Keep the actuator in step with the pressures forced on the chambers.
            *act = Actuator::new(&self.actuator_params, self.p_limits.0, self.p_limits.1, p);
        }
        let steps = (dt / self.plant_dt_s).ceil().max(1.0) as usize;
        let h = dt / steps as f64;
        for _ in 0..steps {
            self.rk4(h)?;
        }
        Ok(())
    }

    /// Advances the plant by `dt` under the chamber pressure command `command_pa` (held over
    /// `dt`): the actuator and the mechanics advance together in equal steps no longer than the
    /// configured plant step (the module docs give the scheme). Returns the state at the end.
    pub fn step(&mut self, command_pa: &[f64], dt: f64) -> Result<PlantState, PlantError> {
        if command_pa.len() != self.chamber_pa.len() {
            return Err(PlantError::CommandLength {
                expected: self.chamber_pa.len(),
                got: command_pa.len(),
            });
        }
        self.commanded_pa.copy_from_slice(command_pa);
        let steps = (dt / self.plant_dt_s).ceil().max(1.0) as usize;
        let h = dt / steps as f64;
        for _ in 0..steps {
            match (&mut self.actuator, <[f64; CHAMBERS]>::try_from(command_pa)) {
                (Some(act), Ok(cmd)) => {
                    let p = act.step(cmd, h);
                    self.chamber_pa.copy_from_slice(&p);
                }
                // A plant of another chamber count (scaling studies) has no actuator model.
                _ => self.chamber_pa.copy_from_slice(command_pa),
            }
            self.rk4(h)?;
        }
        Ok(self.state())
    }

    /// Last pressure command, Pa.
    pub fn commanded_pa(&self) -> &[f64] {
        &self.commanded_pa
    }

    /// The observable state.
    pub fn state(&mut self) -> PlantState {
        let (q, qd) = (self.q.clone(), self.qd.clone());
        self.dynamics.evaluate(&q, &qd);
        let p = self.chamber_pa.clone();
        let mut pressure_force = DVector::zeros(q.len());
        self.dynamics
            .model
            .add_pressure_force(&p, &mut pressure_force);
        let mut f = DVector::zeros(q.len());
        let (total, deepest) = self.external_into(&q, self.t_s, &pressure_force, &mut f);
        let tip = self.dynamics.extra_index(self.dynamics.model.segments);
        PlantState {
            t_s: self.t_s,
            tip_m: self.dynamics.kin.positions[tip],
            tip_velocity_m_s: self.dynamics.kin.velocities[tip],
            q,
            qd,
            chamber_pa: p,
            contact_force_n: total,
            max_penetration_m: deepest,
        }
    }
}

impl super::Plant for PccPlant {
    fn model_kind(&self) -> crate::config::PlantModel {
        crate::config::PlantModel::Pcc
    }

    fn add_obstacle(&mut self, obstacle: Box<dyn Surface>) {
        PccPlant::add_obstacle(self, obstacle);
    }

    fn set_disturbance(&mut self, disturbance: Option<Disturbance>) {
        PccPlant::set_disturbance(self, disturbance);
    }

    fn step(&mut self, command_pa: &[f64], dt: f64) -> Result<PlantState, PlantError> {
        PccPlant::step(self, command_pa, dt)
    }

    fn step_with_pressures(&mut self, chamber_pa: &[f64], dt: f64) -> Result<(), PlantError> {
        PccPlant::step_with_pressures(self, chamber_pa, dt)
    }

    fn state(&mut self) -> PlantState {
        PccPlant::state(self)
    }

    fn commanded_pa(&self) -> &[f64] {
        PccPlant::commanded_pa(self)
    }

    fn time_s(&self) -> f64 {
        PccPlant::time_s(self)
    }

    /// `1/2 q'^T M q' + U_e + U_g - sum_ij p_ij A_d l_ij` (the last term: the chamber pressures'
    /// potential at the pressures now acting).
    fn energy(&mut self) -> f64 {
        let mut f = DVector::zeros(self.q.len());
        self.dynamics
            .model
            .add_pressure_force(&self.chamber_pa, &mut f);
        if let Some(o) = &self.offset_force {
            f += o;
        }
        // The pressure force A p is constant in q (shared/docs/model.md, section 2.2): its
        // potential is -f.q.
        let q = self.q.clone();
        PccPlant::energy(self) - f.dot(&q)
    }
}

/// The plant's diagonal joint damping `D = alpha diag(M(q_ref)) + beta diag(K_e)` with `q_ref`
/// straight at the natural length (a chosen parameter: shared/docs/model.md, section 3
/// item 10; see `launch/arm.toml`).
pub fn joint_damping(model: &ArmModel, plant: &crate::config::PlantParams) -> DVector<f64> {
    let n = model.coords();
    let q_ref = model.straight(model.natural_length_m.iter().sum());
    let mut dy = Dynamics::new(model.clone(), DVector::zeros(n), &[]);
    dy.evaluate(&q_ref, &DVector::zeros(n));
    DVector::from_fn(n, |i, _| {
        let seg = i / COORDS_PER_SEGMENT;
        let k = if i % COORDS_PER_SEGMENT == 0 {
            model.axial_stiffness_n_per_m[seg]
        } else {
            model.bending_stiffness_n_m_per_rad[seg]
        };
        plant.damping_mass_rate_per_s * dy.mass_matrix[(i, i)] + plant.damping_stiffness_time_s * k
    })
}

/// The backbone point at arc-length fraction `fraction` of the whole arm in configuration `q`.
pub fn arc_length_point(q: &DVector<f64>, fraction: f64) -> BackbonePoint {
    let n = q.len() / COORDS_PER_SEGMENT;
    let total: f64 = (0..n).map(|i| q[3 * i].max(0.0)).sum();
    let mut remaining = fraction.clamp(0.0, 1.0) * total;
    for i in 0..n {
        let l = q[3 * i].max(0.0);
        if remaining <= l || i == n - 1 {
            let f = if l > 0.0 {
                (remaining / l).clamp(0.0, 1.0)
            } else {
                1.0
            };
            return BackbonePoint {
                segment: i,
                fraction: f,
            };
        }
        remaining -= l;
    }
    BackbonePoint::segment_tip(n - 1)
}

/// One vibration mode of the linearised, damped plant about an equilibrium.
#[derive(Debug, Clone, PartialEq)]
pub struct Mode {
    /// Undamped natural angular frequency, rad/s.
    pub omega_rad_s: f64,
    /// Modal damping ratio `v^T D v / (2 omega)` of the mass-normalised mode shape v.
    pub damping_ratio: f64,
    /// Share of the mode's (mass-normalised) amplitude in the length coordinates, in [0, 1]:
    /// near 1 for axial modes, near 0 for bending modes.
    pub axial_share: f64,
}

/// Modes of `model` with damping `damping` linearised about the equilibrium `q` (sorted by
/// frequency): the generalised eigenproblem `K v = omega^2 M v` with K = dN/dq.
pub fn modal_analysis(model: &ArmModel, damping: &DVector<f64>, q: &DVector<f64>) -> Vec<Mode> {
    let n = model.coords();
    let mut st = crate::model::arm::Statics::new(model.clone());
    let k = st.stiffness(q);
    let mut dy = Dynamics::new(model.clone(), damping.clone(), &[]);
    dy.evaluate(q, &DVector::zeros(n));
    let Some(ch) = dy.mass_matrix.clone().cholesky() else {
        return Vec::new();
    };
    let Some(linv) = ch.l().try_inverse() else {
        return Vec::new();
    };
    let eig = (&linv * k * linv.transpose()).symmetric_eigen();
    let mut modes: Vec<Mode> = (0..n)
        .map(|i| {
            let omega = eig.eigenvalues[i].max(0.0).sqrt();
            let v = linv.transpose() * eig.eigenvectors.column(i);
            let c: f64 = (0..n).map(|r| damping[r] * v[r] * v[r]).sum();
            let axial: f64 = (0..n)
                .step_by(COORDS_PER_SEGMENT)
                .map(|r| v[r] * v[r])
                .sum();
            Mode {
                omega_rad_s: omega,
                damping_ratio: if omega > 0.0 {
                    c / (2.0 * omega)
                } else {
                    f64::INFINITY
                },
                axial_share: axial / v.norm_squared(),
            }
        })
        .collect();
    modes.sort_by(|a, b| a.omega_rad_s.total_cmp(&b.omega_rad_s));
    modes
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::arm::Statics;
    use crate::model::statics::{nearest_equilibrium, solve_equilibrium};

    /// A test sphere obstacle.
    #[derive(Debug)]
    struct Ball {
        centre: Vector3<f64>,
        radius: f64,
    }

    impl Surface for Ball {
        fn sphere_contact(&self, c: &Vector3<f64>, r: f64) -> Option<(f64, Vector3<f64>)> {
            let d = c - self.centre;
            let dist = d.norm();
            let depth = self.radius + r - dist;
            (depth > 0.0 && dist > 0.0).then(|| (depth, d / dist))
        }
    }

    fn start_equilibrium(params: &Params) -> (DVector<f64>, Vec<f64>) {
        let model = ArmModel::plant(&params.arm, &params.plant);
        let mut st = Statics::new(model.clone());
        let near = nearest_equilibrium(
            &mut st,
            &Vector3::new(0.0, 0.0, 0.56),
            &[1.5e5; 6],
            &model.straight(0.56),
            60,
        );
        assert!(near.tip_error_m < 1e-9);
        (near.q, near.pressures_pa.as_slice().to_vec())
    }

    /// The default damping gives the lowest bending pair and the lowest axial mode a damping
    /// ratio in [0.1, 0.3] at the start pose (the target of shared/docs/model.md,
    /// section 3 item 10).
    #[test]
    fn lowest_modes_have_damping_ratio_between_0_1_and_0_3() {
        let params = Params::default_arm();
        let model = ArmModel::plant(&params.arm, &params.plant);
        let (q, _) = start_equilibrium(&params);
        let modes = modal_analysis(&model, &joint_damping(&model, &params.plant), &q);
        let bending: Vec<&Mode> = modes.iter().filter(|m| m.axial_share < 0.5).collect();
        let axial: Vec<&Mode> = modes.iter().filter(|m| m.axial_share >= 0.5).collect();
        for m in [bending[0], bending[1], axial[0]] {
            assert!((0.1..=0.3).contains(&m.damping_ratio), "{m:?}");
        }
        // The pendulum pair is the slowest motion, about 1 Hz.
        assert!((0.5..2.0).contains(&(bending[0].omega_rad_s / std::f64::consts::TAU)));
    }

    /// With D = 0, no pressure and no contact, the total energy is conserved by the dynamics
    /// (relative drift < 1e-6 of the energy exchanged over 10 s at a fine step).
    #[test]
    fn energy_is_conserved_without_damping() {
        let params = Params::default_arm();
        let model = ArmModel::plant(&params.arm, &params.plant);
        let n = model.coords();
        let mut q0 = model.straight(0.5);
        for i in 0..model.segments {
            q0[3 * i + 1] = 0.3;
            q0[3 * i + 2] = -0.1;
        }
        let mut plant = PccPlant::new(&params, q0, &[0.0; 6]);
        plant.set_damping(DVector::zeros(n));
        plant.set_step(1e-4);
        let e0 = plant.energy();
        let mut lo = e0;
        let mut hi = e0;
        let mut drift: f64 = 0.0;
        let mut kinetic_peak: f64 = 0.0;
        for _ in 0..1000 {
            plant.step_with_pressures(&[0.0; 6], 0.01).expect("stable");
            let e = plant.energy();
            let ke = plant.dynamics.kinetic_energy(&plant.qd.clone());
            kinetic_peak = kinetic_peak.max(ke);
            drift = drift.max((e - e0).abs());
            lo = lo.min(e);
            hi = hi.max(e);
        }
        assert!(
            kinetic_peak > 0.1,
            "the arm swings: peak kinetic energy {kinetic_peak} J"
        );
        assert!(
            drift / kinetic_peak < 1e-6,
            "drift {drift} J of {kinetic_peak} J"
        );
    }

    /// The hanging rest pose at zero pressure matches the static solve of the same model to
    /// < 0.1 mm once the motion has decayed.
    #[test]
    fn hanging_rest_pose_matches_static_solve() {
        let params = Params::default_arm();
        let model = ArmModel::plant(&params.arm, &params.plant);
        let mut q0 = model.straight(0.46);
        q0[1] = 0.2; // released slightly bent
        let mut plant = PccPlant::new(&params, q0.clone(), &[0.0; 6]);
        for _ in 0..30 {
            plant.step_with_pressures(&[0.0; 6], 1.0).expect("stable");
        }
        let sim_tip = plant.state().tip_m;
        let mut st = Statics::new(model.clone());
        let eq = solve_equilibrium(&mut st, &[0.0; 6], &q0, 1e-10, 200);
        assert!(eq.converged);
        st.update(&eq.q);
        let d = (sim_tip - st.tip()).norm();
        assert!(
            d < 1e-4,
            "dynamic rest {sim_tip:?} vs static {:?}: {d} m",
            st.tip()
        );
        // Hanging straight down, stretched by its own weight.
        assert!(st.tip().x.abs() < 1e-9 && st.tip().z > 0.46);
    }

    /// `[plant] pressure_offsets_pa`: the plant with offsets `delta` under the chamber pressures
    /// `p` moves as the plant without them under `p - delta` (the mechanics see `p - delta`;
    /// the recorded chamber pressures stay `p`); all-zero offsets change no bit.
    #[test]
    fn chamber_offsets_act_as_a_pressure_shift() {
        let params = Params::default_arm();
        let (q, p0) = start_equilibrium(&params);
        let delta = [8.0e3, -5.0e3, 3.0e3, -6.0e3, 4.0e3, 1.0e4];
        let mut with = params.clone();
        with.plant.pressure_offsets_pa = Some(delta.to_vec());
        let mut zero = params.clone();
        zero.plant.pressure_offsets_pa = Some(vec![0.0; 6]);
        let mut p = p0.clone();
        p[0] += 1.0e5;
        p[4] += 0.5e5;
        let shifted: Vec<f64> = p.iter().zip(&delta).map(|(p, d)| p - d).collect();
        let mut offset_plant = PccPlant::new(&with, q.clone(), &p0);
        let mut plain = PccPlant::new(&params, q.clone(), &p0);
        let mut zero_plant = PccPlant::new(&zero, q.clone(), &p0);
        let mut reference = PccPlant::new(&params, q.clone(), &p0);
        for _ in 0..20 {
            offset_plant.step_with_pressures(&p, 0.05).expect("stable");
            plain.step_with_pressures(&p, 0.05).expect("stable");
            zero_plant.step_with_pressures(&p, 0.05).expect("stable");
            reference
                .step_with_pressures(&shifted, 0.05)
                .expect("stable");
        }
        let (a, b) = (offset_plant.state(), reference.state());
        assert!(
            (a.tip_m - b.tip_m).norm() < 1e-9,
            "{:?} vs {:?}",
            a.tip_m,
            b.tip_m
        );
        assert_eq!(a.chamber_pa, p, "the recorded pressures are the chambers'");
        assert!(
            (a.tip_m - plain.state().tip_m).norm() > 1e-3,
            "the offsets moved nothing"
        );
        assert_eq!(
            zero_plant.state(),
            plain.state(),
            "zero offsets changed the run"
        );
    }

    /// Raising one chamber's pressure bends the arm away from that chamber.
    #[test]
    fn pressure_step_bends_away_from_the_chamber() {
        let params = Params::default_arm();
        let (q, p0) = start_equilibrium(&params);
        let beta = params.arm.beta_rad();
        for chamber in 0..3 {
            let mut plant = PccPlant::new(&params, q.clone(), &p0);
            let mut p = p0.clone();
            p[chamber] += 1.5e5;
            p[3 + chamber] += 1.5e5;
            for _ in 0..40 {
                plant.step_with_pressures(&p, 0.1).expect("stable");
            }
            let tip = plant.state().tip_m;
            let dir = Vector3::new(beta[chamber].cos(), beta[chamber].sin(), 0.0);
            let lateral = Vector3::new(tip.x, tip.y, 0.0);
            assert!(
                lateral.norm() > 0.02,
                "chamber {chamber}: tip {tip:?} did not bend"
            );
            assert!(
                lateral.normalize().dot(&dir) < -0.99,
                "chamber {chamber}: tip {tip:?} not away from {dir:?}"
            );
        }
    }

    /// Through the actuator the chambers follow a command step with the configured lag: after
    /// one time constant about 63 % of the step (and never beyond the command).
    #[test]
    fn step_passes_commands_through_the_actuator() {
        let params = Params::default_arm();
        let (q, p0) = start_equilibrium(&params);
        let mut plant = PccPlant::new(&params, q, &p0);
        let mut cmd = p0.clone();
        cmd[0] += 1e5;
        let lag = params.actuator.lag_s;
        let s = plant.step(&cmd, lag).expect("stable");
        let rise = (s.chamber_pa[0] - p0[0]) / 1e5;
        assert!(rise > 0.55 && rise < 0.66, "rise after one lag: {rise}");
        assert_eq!(plant.commanded_pa(), cmd.as_slice());
        for _ in 0..20 {
            plant.step(&cmd, 0.05).expect("stable");
        }
        let s = plant.state();
        assert!(
            (s.chamber_pa[0] - cmd[0]).abs() < params.actuator.hysteresis_pa,
            "{:?}",
            s.chamber_pa
        );
    }

    /// The fixed run of the regression tests: the default plant released from a bent
    /// configuration under fixed pressures, 500 steps of 1 ms; with `contact` a sphere in the
    /// way and a disturbance switched on part-way (contact and point-force paths).
    fn regression_run(contact: bool) -> DVector<f64> {
        let params = Params::default_arm();
        let q0 = DVector::from_vec(vec![
            0.121, 0.31, -0.12, 0.118, 0.22, 0.17, 0.124, -0.15, 0.26, 0.119, 0.28, -0.09,
        ]);
        let p = [2.0e5, 1.0e5, 1.5e5, 1.0e5, 3.0e5, 0.5e5];
        let mut plant = PccPlant::new(&params, q0, &p);
        if contact {
            plant.add_obstacle(Box::new(Ball {
                centre: Vector3::new(0.15, 0.05, 0.40),
                radius: 0.04,
            }));
            plant.set_disturbance(Some(Disturbance {
                force_n: Vector3::new(0.0, -2.0, 0.5),
                start_s: 0.1,
                end_s: 0.3,
                arc_fraction: 0.5,
            }));
        }
        let mut touched = false;
        for _ in 0..500 {
            plant.step_with_pressures(&p, 0.001).expect("stable");
            touched |= plant.last_penetration > 0.0;
        }
        assert_eq!(
            touched, contact,
            "the sphere is touched in the contact run only"
        );
        plant.q().clone()
    }

    /// Asserts that `q` is the recorded `expected` to 1e-12 relative in every component.
    fn assert_regression(q: &DVector<f64>, expected: &[f64]) {
        assert_eq!(q.len(), expected.len());
        let worst = q
            .iter()
            .zip(expected)
            .map(|(a, b)| (a - b).abs() / b.abs())
            .fold(0.0, f64::max);
        let printed: Vec<String> = q.iter().map(|v| format!("{v:.16e}")).collect();
        assert!(
            worst <= 1e-12,
            "largest relative deviation {worst:e}; run: [{}]",
            printed.join(", ")
        );
    }

    /// Regression: the free run gives the final q recorded before the performance work (to
    /// 1e-12 relative: floating-point reassociation may change the last bits).
    #[test]
    #[allow(clippy::excessive_precision)] // recorded with 17 significant digits
    fn regression_free_run_final_q() {
        assert_regression(
            &regression_run(false),
            &[
                1.4108169567272347e-1,
                -2.5983875065394574e-1,
                -1.4203936243917953e-1,
                1.4019321551244179e-1,
                -2.3679330715943217e-1,
                -1.5846348123461027e-1,
                1.3929209061104839e-1,
                4.6231065142135119e-1,
                1.8980004418865137e-1,
                1.3833819868521166e-1,
                5.3654567659384844e-1,
                1.9022910756938027e-1,
            ],
        );
    }

    /// Regression: as [`regression_free_run_final_q`], with contact and a disturbance.
    #[test]
    #[allow(clippy::excessive_precision)] // recorded with 17 significant digits
    fn regression_contact_run_final_q() {
        assert_regression(
            &regression_run(true),
            &[
                1.4719592382774438e-1,
                -3.0830668190641253e-1,
                -4.0412414690814930e-1,
                1.4573198307666885e-1,
                -8.2229716999582939e-2,
                -2.0163990438485858e-2,
                1.4374230800830518e-1,
                4.3092437217016044e-1,
                2.2119627415900284e-1,
                1.4011738027461726e-1,
                5.0297149976685585e-1,
                1.8560856863533509e-1,
            ],
        );
    }

    /// Contact with a sphere stops the arm: penetration stays below 2 mm at the paper's
    /// pressures, and the tip ends up short of where it goes without the sphere.
    #[test]
    fn sphere_contact_stops_penetration() {
        let params = Params::default_arm();
        let (q, p0) = start_equilibrium(&params);
        // Bends toward +x in the xoz plane (chamber 2 twice chamber 1's increment), about 0.35
        // MPa peak like the reach feedforward.
        let mut p = p0.clone();
        p[0] += 1.0e5;
        p[1] += 2.0e5;
        p[3] += 0.5e5;
        p[4] += 1.0e5;
        let mut free = PccPlant::new(&params, q.clone(), &p0);
        let mut blocked = PccPlant::new(&params, q.clone(), &p0);
        blocked.add_obstacle(Box::new(Ball {
            centre: Vector3::new(0.12, 0.0, 0.45),
            radius: 0.04,
        }));
        let mut deepest: f64 = 0.0;
        for _ in 0..3000 {
            free.step_with_pressures(&p, 0.001).expect("stable");
            blocked.step_with_pressures(&p, 0.001).expect("stable");
            deepest = deepest.max(blocked.state().max_penetration_m);
        }
        let (tf, tb) = (free.state().tip_m, blocked.state().tip_m);
        assert!(
            blocked.state().contact_force_n.norm() > 0.5,
            "contact happened"
        );
        assert!(deepest < 2e-3, "penetration {deepest} m");
        assert!(tb.x < tf.x - 0.01, "blocked tip {tb:?} vs free {tf:?}");
    }
}
