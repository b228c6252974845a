//! The simulated plants behind one trait (shared/docs/model.md, "The plants"): the
//! piecewise-constant-curvature arm of shared/docs/model.md, section 2.10 ([`pcc::PccPlant`]) and
//! an independent Cosserat rod ([`cosserat::CosseratPlant`]). The controller, the estimator and the
//! feedforward never learn which one runs: the simulation and `rig-sim` hold a `Box<dyn Plant>`
//! built by [`start`] from `[plant] model` of the plant's parameters.

pub mod cosserat;
pub mod pcc;

use nalgebra::{DVector, Vector3};

use crate::config::{ContactParams, Params, PlantModel};
use crate::model::arm::{ArmModel, Statics};
use crate::model::statics::solve_equilibrium;

pub use cosserat::CosseratPlant;
pub use pcc::{Mode, PccPlant, arc_length_point, joint_damping, modal_analysis};

/// A rigid obstacle surface that the arm's backbone spheres can touch.
pub trait Surface: std::fmt::Debug + Send {
    /// Penetration of the sphere (`centre`, `radius`): `Some((depth, outward unit normal))` if
    /// the sphere overlaps the obstacle, depth > 0 in m.
    fn sphere_contact(&self, centre: &Vector3<f64>, radius: f64) -> Option<(f64, Vector3<f64>)>;
}

/// A time-windowed point force at the arc-length midpoint (paper Fig. 8).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Disturbance {
    /// Force in the base frame, N.
    pub force_n: Vector3<f64>,
    /// Switch-on time, s.
    pub start_s: f64,
    /// Switch-off time, s (infinite: stays on).
    pub end_s: f64,
    /// Arc-length fraction of the whole backbone where it acts (0.5: midpoint).
    pub arc_fraction: f64,
}

/// The plant's observable state.
#[derive(Debug, Clone, PartialEq)]
pub struct PlantState {
    /// Simulated time, s.
    pub t_s: f64,
    /// Configuration q (3 per segment: l, ux, uy).
    pub q: DVector<f64>,
    /// Velocity q'.
    pub qd: DVector<f64>,
    /// Tip position, m.
    pub tip_m: Vector3<f64>,
    /// Tip velocity, m/s.
    pub tip_velocity_m_s: Vector3<f64>,
    /// Actual chamber pressures, Pa.
    pub chamber_pa: Vec<f64>,
    /// Sum of the contact forces on the arm, N.
    pub contact_force_n: Vector3<f64>,
    /// Deepest penetration of a backbone sphere into an obstacle, m (0 without contact).
    pub max_penetration_m: f64,
}

/// Errors of the plant.
#[derive(Debug, thiserror::Error)]
pub enum PlantError {
    /// The mass matrix lost positive definiteness, the state became non-finite, or (the rod) a
    /// strain left the physical range: the integration diverged (step too large for the
    /// stiffness, or a degenerate shape).
    #[error("plant integration diverged at t = {t_s} s")]
    Diverged {
        /// Time of the failure, s.
        t_s: f64,
    },
    /// A command of the wrong length.
    #[error("expected {expected} chamber pressures, got {got}")]
    CommandLength {
        /// Chambers of the plant.
        expected: usize,
        /// Length given.
        got: usize,
    },
    /// No static equilibrium was found to start from (the parameters or the start pressures
    /// admit none the solver reaches).
    #[error("the plant has no equilibrium under the start pressures (residual {residual})")]
    NoEquilibrium {
        /// The residual of the best attempt (PCC: generalised force, N or N m; Cosserat:
        /// largest node speed, m/s, after the relaxation).
        residual: f64,
    },
}
/// A simulated arm: chamber pressure commands and a time step in, its state out. Object safe,
/// so that the simulation and `rig-sim` hold any plant as a `Box<dyn Plant>`.
pub trait Plant: std::fmt::Debug + Send {
    /// Which model this is.
    fn model_kind(&self) -> PlantModel;

    /// Adds an obstacle that the arm's backbone spheres (radius r_s) can touch.
    fn add_obstacle(&mut self, obstacle: Box<dyn Surface>);

    /// Sets (or clears) the point disturbance.
    fn set_disturbance(&mut self, disturbance: Option<Disturbance>);

    /// Advances the plant by `dt` (s) under the chamber pressure command `command_pa` (Pa, held
    /// over `dt`, passed through the actuator of `[actuator]`); returns the state at the end.
    fn step(&mut self, command_pa: &[f64], dt: f64) -> Result<PlantState, PlantError>;

    /// Advances the mechanics by `dt` (s) with the chamber pressures `chamber_pa` (Pa) acting
    /// directly (no actuator dynamics).
    fn step_with_pressures(&mut self, chamber_pa: &[f64], dt: f64) -> Result<(), PlantError>;

    /// The observable state now.
    fn state(&mut self) -> PlantState;

    /// The last pressure command, Pa.
    fn commanded_pa(&self) -> &[f64];

    /// Simulated time, s.
    fn time_s(&self) -> f64;

    /// Total mechanical energy (kinetic, elastic, gravity and the potential `-p A_d l_ij` of
    /// the chamber pressures now acting), J.
    fn energy(&mut self) -> f64;
}

/// The pressures of vented valves: `p_min` in every chamber (the valve controller's power-up
/// state).
pub fn vented_pressures(params: &Params) -> Vec<f64> {
    vec![params.arm.p_min_pa; params.arm.chambers()]
}

/// The plant of `params` (its own parameters: [`Params::plant_params`]) at rest in its static
/// equilibrium under the chamber pressures `p0` (Pa), of the kind `[plant] model` names.
///
/// PCC: the equilibrium `A(p0) = N(q)` (shared/docs/model.md, section 2.4) solved from the straight
/// arm at `arm.work_length_m`. Cosserat: the rod relaxed from straight at its natural length under
/// `p0` and gravity ([`CosseratPlant::settled`]).
pub fn start(params: &Params, p0: &[f64]) -> Result<Box<dyn Plant>, PlantError> {
    let params = params.plant_params();
    if p0.len() != params.arm.chambers() {
        return Err(PlantError::CommandLength {
            expected: params.arm.chambers(),
            got: p0.len(),
        });
    }
    match params.plant.model {
        PlantModel::Pcc => {
            let model = ArmModel::plant(&params.arm, &params.plant);
            let mut st = Statics::new(model.clone());
            // The mechanics see the chamber pressures less their static offsets.
            let acting: Vec<f64> = p0
                .iter()
                .enumerate()
                .map(|(j, p)| p - params.plant.pressure_offset_pa(j))
                .collect();
            let eq = solve_equilibrium(
                &mut st,
                &acting,
                &model.straight(params.arm.work_length_m),
                1e-9,
                200,
            );
            if !eq.converged {
                return Err(PlantError::NoEquilibrium {
                    residual: eq.residual,
                });
            }
            Ok(Box::new(PccPlant::new(params, eq.q, p0)))
        }
        PlantModel::Cosserat => Ok(Box::new(CosseratPlant::settled(params, p0)?)),
    }
}

/// The contact force on one backbone sphere (shared/docs/model.md, section 2.10): the normal
/// force `max(0, k_c delta + d_c delta')` along the obstacle's outward `normal` at penetration
/// `depth` (m), with `delta' = -v . normal`, plus regularised Coulomb friction
/// `-mu F_n v_t / sqrt(|v_t|^2 + v_eps^2)` against the tangential velocity `v_t` (N).
pub fn contact_force(
    contact: &ContactParams,
    depth: f64,
    normal: &Vector3<f64>,
    v: &Vector3<f64>,
) -> Vector3<f64> {
    let depth_rate = -v.dot(normal);
    let normal_n =
        (contact.stiffness_n_per_m * depth + contact.damping_n_s_per_m * depth_rate).max(0.0);
    let vt = v - normal * v.dot(normal);
    let eps = contact.friction_slip_speed_m_s;
    let friction =
        -vt * (contact.friction_coefficient * normal_n / (vt.norm_squared() + eps * eps).sqrt());
    normal * normal_n + friction
}
