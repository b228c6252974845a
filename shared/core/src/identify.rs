//! Identification of the arm from its own runs (`softarm identify`; README, "A new arm").
//!
//! Two nonlinear least-squares fits, each solved by the `levenberg-marquardt` crate (the
//! Jacobian by central differences):
//!
//! * **Statics.** The settled holds of the runs ([`find_holds`]: a command held constant for at
//!   least [`HOLD_MIN_S`], the tip at rest over its last [`SETTLE_WINDOW_S`]) pair measured chamber
//!   pressures with a measured tip. The model is the forward equilibrium `A p = N(q)` of
//!   [`crate::model::statics::solve_equilibrium`] on the discretisation of
//!   [`ModelStructure`], the unknowns the elastic modulus `E` (with the bending inertia fixed: the
//!   bending stiffness `k_b = E I / l0`), the chamber wall's solid area `A_s` (the axial
//!   stiffness `k_a = 3 E A_s / l0`), the chamber area `A_d`, the three chamber angles
//!   `beta_j`, and the chambers' static pressure offsets `delta_j` (the equilibrium is
//!   `A (p - delta) = N(q)`; in the coordinates of [`OFFSET_COORDS`]: the arm's common mode,
//!   its split between the sections, two differences per section). The arm's total mass is given (`--mass-kg`): scaling `E`, `A_d`, `A_s` and the mass
//!   together changes no static pose, so one of them must be known. The residuals are the tip
//!   errors of the fitted holds; every [`HOLDOUT_EVERY`]-th hold is kept out of the fit and
//!   predicted.
//! * **The controller's model** ([`fit_controller_model`]). The controller's own n = 2 model
//!   with the mass lumped at the section tips cannot match an arm with its physical values; on
//!   the same holds, with the chamber area and angles of the statics, it gets its own
//!   per-section moduli and solid areas and the split of the given total mass between the tips
//!   (`[arm.controller_model]`, shared/docs/model.md section 10).
//! * **Actuator** ([`fit_actuator`]). The recorded command and chamber pressures of every
//!   tick: the chambers are replayed through [`crate::actuator::Actuator`] under the recorded
//!   commands, the unknowns the lag, the rate limit and the hysteresis band. The lag and the
//!   rate limit act differently: a step of `dp` asks for the slope `dp / tau`, which the rate
//!   limit `r` clips only while the gap exceeds `r tau`, so the large steps' slopes show `r`
//!   and the small steps (and every step's end) show `tau`. The rate limit counts as
//!   identified only if the fitted chambers move at it for at least [`RATE_LIMIT_REACHED_S`];
//!   a run that never reaches it shows only a lower bound (the chambers' fastest slope).
//! * **Damping** ([`fit_damping`]). The dynamic segments after settled holds
//!   ([`dynamic_windows`]: the steps and chirps) are replayed on the PCC plant of the identified
//!   statics, offsets and actuator from rest; the unknowns the plant's `[plant]` alpha and beta,
//!   the residuals the tip's motion from the hold.
//!
//! Each parameter is reported with a 95 % interval from the Jacobian at the optimum,
//! `cov = s^2 (J^T J)^-1` with `s^2 = RSS / (m - n)`, `+- 1.96 sigma`. A parameter is not
//! identifiable when `J` is rank-deficient in its direction (a singular value below
//! [`RANK_TOLERANCE`] of the largest, the parameters named by that singular vector) or when its
//! interval is wider than the parameter itself: for the physical statics and the lag that is
//! an error ([`IdentifyError::NotIdentifiable`], never a silent guess); the offset coordinates,
//! the hysteresis, the damping and the controller model's parameters are then kept at the
//! given configuration's values and reported as kept; so is the rate limit, unless the runs
//! show the chambers moving faster than the given one (then it is raised to that lower bound,
//! also reported).
//!
//! Not identified by this version (kept from the given configuration and listed in the
//! report): the plants' own mass distribution, the rod's own damping keys, and the natural
//! length, bending inertia and chamber radius (taken as given).

use std::cell::RefCell;

use levenberg_marquardt::{LeastSquaresProblem, LevenbergMarquardt};
use lm_nalgebra::{DMatrix as LmMatrix, DVector as LmVector, Dyn, Owned};
use nalgebra::{DVector, Vector3};
use serde::Serialize;

use crate::actuator::Actuator;
use crate::config::{ArmParams, Params};
use crate::model::actuation::chamber_matrix;
use crate::model::arm::{ArmModel, Statics};
use crate::model::statics::solve_equilibrium;
use crate::sim::TickRecord;

/// Shortest constant command that counts as a hold, s.
pub const HOLD_MIN_S: f64 = 2.0;
/// The end of a hold averaged as its settled statics, s.
pub const SETTLE_WINDOW_S: f64 = 0.8;
/// Largest tip motion (standard deviation of any axis over the window) of a settled hold, m.
pub const SETTLED_TIP_STD_M: f64 = 1.0e-3;
/// Commands equal within this count as one constant command, Pa.
pub const PATTERN_TOL_PA: f64 = 1.0;
/// Every this-many-th hold (the 4th, 8th, ...) is held out of the fit and predicted.
pub const HOLDOUT_EVERY: usize = 4;
/// An offset coordinate whose 95 % half-width reaches this is not determined by the holds
/// (an offset known no better than the few kPa an offset is), Pa.
pub const OFFSET_UNDETERMINED_PA: f64 = 5.0e3;
/// Fewest fitted holds.
pub const MIN_FITTED_HOLDS: usize = 4;
/// A singular value of the scaled Jacobian below this fraction of the largest: rank-deficient.
pub const RANK_TOLERANCE: f64 = 1.0e-6;
/// Two holds of the same pressures (within 1 kPa) in different logs whose tips lie further
/// apart than this are of different arms, m.
pub const SAME_ARM_TIP_M: f64 = 3.0e-3;

/// Errors of an identification.
#[derive(Debug, thiserror::Error)]
pub enum IdentifyError {
    /// The logs cannot be used as given.
    #[error("{0}")]
    Input(String),
    /// The logs do not excite some parameters.
    #[error(
        "too little excitation: {} not identifiable from these logs ({why}); run the excitation scenario launch/scenarios/identify.toml",
        params.join(", ")
    )]
    NotIdentifiable {
        /// The parameters.
        params: Vec<String>,
        /// Why, in words.
        why: String,
    },
    /// The logs are of different arms.
    #[error("the logs are not of one arm: {0}")]
    MixedArms(String),
}

/// Result alias of this module.
pub type Result<T> = std::result::Result<T, IdentifyError>;

/// The discretisation the statics are fitted on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "snake_case")]
pub enum ModelStructure {
    /// The controller's model (one segment per section, the mass lumped at the segment tips):
    /// the parameters that make the controller's own statics predict the arm (effective
    /// values: they absorb what the coarse model lacks).
    Controller,
    /// The plant's discretisation of `[plant]` (segments per section, mass points): the
    /// physical parameters of an arm of that model family.
    Plant,
}

/// One settled hold of a run.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Hold {
    /// Index of the log among the inputs.
    pub log: usize,
    /// Start and end of the averaged window, s of the run.
    pub window_s: (f64, f64),
    /// The constant command, Pa.
    pub command_pa: [f64; 6],
    /// Mean measured chamber pressures over the window, Pa.
    pub pressures_pa: [f64; 6],
    /// Mean measured tip over the window, m.
    pub tip_m: [f64; 3],
    /// Largest standard deviation of a tip coordinate over the window, m.
    pub tip_std_m: f64,
}

/// The settled holds of one run's ticks and the number of holds that had not settled.
pub fn find_holds(log: usize, ticks: &[TickRecord]) -> (Vec<Hold>, usize) {
    let mut holds = Vec::new();
    let mut unsettled = 0;
    let same = |a: &[f64; 6], b: &[f64; 6]| {
        a.iter()
            .zip(b)
            .all(|(x, y)| (x - y).abs() <= PATTERN_TOL_PA)
    };
    let mut start = 0;
    while start < ticks.len() {
        let mut end = start + 1;
        while end < ticks.len() && same(&ticks[end].command_pa, &ticks[start].command_pa) {
            end += 1;
        }
        let run = &ticks[start..end];
        let (t0, t1) = (run[0].t_s, run[run.len() - 1].t_s);
        if t1 - t0 >= HOLD_MIN_S - 1e-9 {
            let from = t1 - SETTLE_WINDOW_S;
            let window: Vec<&TickRecord> = run.iter().filter(|t| t.t_s >= from).collect();
            let n = window.len() as f64;
            let mut p = [0.0; 6];
            let mut tip = [0.0; 3];
            for t in &window {
                for (pj, c) in p.iter_mut().zip(&t.chamber_pa) {
                    *pj += c / n;
                }
                for (ta, m) in tip.iter_mut().zip(&t.tip_m) {
                    *ta += m / n;
                }
            }
            let std = (0..3)
                .map(|a| {
                    (window
                        .iter()
                        .map(|t| (t.tip_m[a] - tip[a]).powi(2))
                        .sum::<f64>()
                        / n)
                        .sqrt()
                })
                .fold(0.0, f64::max);
            let finite = p.iter().chain(&tip).all(|v| v.is_finite());
            if finite && std <= SETTLED_TIP_STD_M {
                holds.push(Hold {
                    log,
                    window_s: (from, t1),
                    command_pa: run[0].command_pa,
                    pressures_pa: p,
                    tip_m: tip,
                    tip_std_m: std,
                });
            } else {
                unsettled += 1;
            }
        }
        start = end;
    }
    (holds, unsettled)
}

/// Refuses holds of the same pressures in different logs at tips further apart than
/// [`SAME_ARM_TIP_M`] (logs of different arms, or an arm that changed between runs).
pub fn check_one_arm(holds: &[Hold], names: &[String]) -> Result<()> {
    for (i, a) in holds.iter().enumerate() {
        for b in &holds[i + 1..] {
            if a.log == b.log {
                continue;
            }
            let same = a
                .command_pa
                .iter()
                .zip(&b.command_pa)
                .all(|(x, y)| (x - y).abs() <= 1.0e3);
            let d = (Vector3::from(a.tip_m) - Vector3::from(b.tip_m)).norm();
            if same && d > SAME_ARM_TIP_M + 3.0 * (a.tip_std_m + b.tip_std_m) {
                let name = |k: usize| names.get(k).map_or("?", String::as_str);
                return Err(IdentifyError::MixedArms(format!(
                    "{} (t = {:.1}-{:.1} s) and {} (t = {:.1}-{:.1} s) hold the same pressures with tips {:.1} mm apart (at most {:.1} mm for one arm)",
                    name(a.log),
                    a.window_s.0,
                    a.window_s.1,
                    name(b.log),
                    b.window_s.0,
                    b.window_s.1,
                    d * 1e3,
                    SAME_ARM_TIP_M * 1e3
                )));
            }
        }
    }
    Ok(())
}

/// One identified parameter.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Estimate {
    /// Its key in the parameter file (e.g. `arm.elastic_modulus_pa`).
    pub key: String,
    /// The given configuration's value.
    pub nominal: f64,
    /// The identified value (the nominal one if kept).
    pub value: f64,
    /// Half-width of the 95 % interval, same unit (NaN if kept).
    pub ci95: f64,
    /// False if the logs do not determine it and the nominal value was kept.
    pub identified: bool,
}

/// The fit of a least-squares problem: parameters, the residuals and the Jacobian at the
/// optimum.
struct Solved {
    x: Vec<f64>,
    residuals: Vec<f64>,
    jacobian: DMatrix64,
    evaluations: usize,
}

type DMatrix64 = nalgebra::DMatrix<f64>;

/// A least-squares problem for the solver: residuals of a parameter vector (None: the model
/// cannot be evaluated there).
trait Residuals {
    fn residuals(&self, x: &[f64]) -> Option<Vec<f64>>;
    fn step(&self, i: usize) -> f64;
}

struct Problem<'a, R: Residuals> {
    r: &'a R,
    x: LmVector<f64>,
}

impl<R: Residuals> Problem<'_, R> {
    fn jac(&self, x: &[f64]) -> Option<DMatrix64> {
        let r0 = self.r.residuals(x)?;
        let mut j = DMatrix64::zeros(r0.len(), x.len());
        for i in 0..x.len() {
            let h = self.r.step(i);
            let mut xp = x.to_vec();
            let mut xm = x.to_vec();
            xp[i] += h;
            xm[i] -= h;
            let rp = self.r.residuals(&xp)?;
            let rm = self.r.residuals(&xm)?;
            for (k, (p, m)) in rp.iter().zip(&rm).enumerate() {
                j[(k, i)] = (p - m) / (2.0 * h);
            }
        }
        Some(j)
    }
}

impl<R: Residuals> LeastSquaresProblem<f64, Dyn, Dyn> for Problem<'_, R> {
    type ResidualStorage = Owned<f64, Dyn>;
    type JacobianStorage = Owned<f64, Dyn, Dyn>;
    type ParameterStorage = Owned<f64, Dyn>;

    fn set_params(&mut self, x: &LmVector<f64>) {
        self.x.copy_from(x);
    }

    fn params(&self) -> LmVector<f64> {
        self.x.clone()
    }

    fn residuals(&self) -> Option<LmVector<f64>> {
        self.r.residuals(self.x.as_slice()).map(LmVector::from_vec)
    }

    fn jacobian(&self) -> Option<LmMatrix<f64>> {
        let j = self.jac(self.x.as_slice())?;
        Some(LmMatrix::from_column_slice(
            j.nrows(),
            j.ncols(),
            j.as_slice(),
        ))
    }
}

/// Solves `r` from `x0`; `what` names the fit in errors.
fn solve<R: Residuals>(what: &str, r: &R, x0: &[f64]) -> Result<Solved> {
    let problem = Problem {
        r,
        x: LmVector::from_column_slice(x0),
    };
    let (problem, report) = LevenbergMarquardt::new()
        .with_patience(200)
        .minimize(problem);
    if report.termination.was_usage_issue() {
        return Err(IdentifyError::Input(format!(
            "the solver refused the problem: {:?}",
            report.termination
        )));
    }
    let x = problem.x.as_slice().to_vec();
    let residuals = r.residuals(&x).ok_or_else(|| {
        IdentifyError::Input(format!(
            "the {what} fit: the model cannot be evaluated at the fit's optimum"
        ))
    })?;
    let jacobian = problem.jac(&x).ok_or_else(|| {
        IdentifyError::Input(format!(
            "the {what} fit: the model cannot be differentiated at the fit's optimum"
        ))
    })?;
    Ok(Solved {
        x,
        residuals,
        jacobian,
        evaluations: report.number_of_evaluations,
    })
}

/// The rank check and the 95 % half-widths (in the solver's coordinates) of a solved problem:
/// `Err(names)` lists the parameters in rank-deficient directions.
fn intervals(s: &Solved, names: &[String]) -> std::result::Result<(Vec<f64>, f64), Vec<String>> {
    let (m, n) = s.jacobian.shape();
    let svd = s.jacobian.clone().svd(false, true);
    let sv = &svd.singular_values;
    let smax = sv.max();
    let smin = sv.min();
    let cond = if smin > 0.0 {
        smax / smin
    } else {
        f64::INFINITY
    };
    let mut bad = Vec::new();
    if let Some(vt) = &svd.v_t {
        for (k, &sigma) in sv.iter().enumerate() {
            if sigma.is_nan() || sigma <= RANK_TOLERANCE * smax {
                let row = vt.row(k);
                let peak = row.amax();
                for (r, name) in row.iter().zip(names) {
                    if r.abs() >= 0.3 * peak && !bad.contains(name) {
                        bad.push(name.clone());
                    }
                }
            }
        }
    }
    if smax == 0.0 || !smax.is_finite() {
        return Err(names.to_vec());
    }
    if !bad.is_empty() {
        return Err(bad);
    }
    let rss: f64 = s.residuals.iter().map(|r| r * r).sum();
    let s2 = if m > n {
        rss / (m - n) as f64
    } else {
        f64::NAN
    };
    let jtj = s.jacobian.transpose() * &s.jacobian;
    let Some(inv) = jtj.try_inverse() else {
        return Err(names.to_vec());
    };
    Ok((
        (0..n).map(|i| 1.96 * (s2 * inv[(i, i)]).sqrt()).collect(),
        cond,
    ))
}

// ---------------------------------------------------------------------------------------------
// Statics.

/// Names of the static parameters, in the order of the solver's vector.
pub const STATIC_KEYS: [&str; 6] = [
    "arm.elastic_modulus_pa",
    "arm.solid_area_m2",
    "arm.chamber_area_m2",
    "arm.chamber_angles_deg[0]",
    "arm.chamber_angles_deg[1]",
    "arm.chamber_angles_deg[2]",
];

/// Names of the chambers' static pressure offsets `delta_j`, in the order of the statics
/// solver's vector after [`STATIC_KEYS`].
pub const OFFSET_KEYS: [&str; 6] = [
    "arm.controller_model.pressure_offsets_pa[0]",
    "arm.controller_model.pressure_offsets_pa[1]",
    "arm.controller_model.pressure_offsets_pa[2]",
    "arm.controller_model.pressure_offsets_pa[3]",
    "arm.controller_model.pressure_offsets_pa[4]",
    "arm.controller_model.pressure_offsets_pa[5]",
];

/// The statics solver's coordinates of the offsets (after [`STATIC_KEYS`]), each a pattern
/// over the six chambers ([`offset_basis`]): the arm's common mode, its split between the two
/// sections, and per section two differences between its chambers. The common modes are the
/// weakly determined ones (a section's common offset acts as a change of its length, and only
/// bent holds tell the two sections' lengths apart), so that they can be kept and reported
/// alone while the differences are fitted.
pub const OFFSET_COORDS: [&str; 6] = [
    "arm.controller_model.pressure_offsets_pa: common mode (mean of the six chambers)",
    "arm.controller_model.pressure_offsets_pa: split of the common mode (half the difference of the sections' means)",
    "arm.controller_model.pressure_offsets_pa: section 0 difference (chamber 0 - chamber 1) / sqrt 2",
    "arm.controller_model.pressure_offsets_pa: section 0 difference (chamber 0 + chamber 1 - 2 chamber 2) / sqrt 6",
    "arm.controller_model.pressure_offsets_pa: section 1 difference (chamber 3 - chamber 4) / sqrt 2",
    "arm.controller_model.pressure_offsets_pa: section 1 difference (chamber 3 + chamber 4 - 2 chamber 5) / sqrt 6",
];

/// The chamber pattern of each offset coordinate of [`OFFSET_COORDS`]: `delta = sum_c y_c
/// basis[c]`.
pub fn offset_basis() -> [[f64; 6]; 6] {
    let (a, b) = (1.0 / 2f64.sqrt(), 1.0 / 6f64.sqrt());
    [
        [1.0; 6],
        [1.0, 1.0, 1.0, -1.0, -1.0, -1.0],
        [a, -a, 0.0, 0.0, 0.0, 0.0],
        [b, b, -2.0 * b, 0.0, 0.0, 0.0],
        [0.0, 0.0, 0.0, a, -a, 0.0],
        [0.0, 0.0, 0.0, b, b, -2.0 * b],
    ]
}

/// Unit of the offsets in the statics solver's vector, Pa.
const OFFSET_UNIT_PA: f64 = 1.0e4;

/// The offsets `delta_j` of an arm's `[arm.controller_model] pressure_offsets_pa`, Pa (0
/// without them).
pub fn offsets_of(arm: &ArmParams) -> [f64; 6] {
    let mut out = [0.0; 6];
    if let Some(o) = arm
        .controller_model
        .as_ref()
        .and_then(|c| c.pressure_offsets_pa.as_ref())
    {
        for (d, v) in out.iter_mut().zip(o) {
            *d = *v;
        }
    }
    out
}

/// The static model of a given configuration: `x` = (ln E/E0, ln A_s/A_s0, ln A_d/A_d0,
/// beta_j - beta_j0 in rad, and optionally the six offset coordinates of [`OFFSET_COORDS`] in
/// units of 10 kPa: `delta = delta_0 + sum_c x_(6+c) basis[c]`).
pub struct StaticModel {
    base: Params,
    structure: ModelStructure,
    warm: RefCell<Vec<Option<DVector<f64>>>>,
}

impl StaticModel {
    /// The model of `base` (its mass already the given one) on `structure`.
    pub fn new(base: &Params, structure: ModelStructure) -> Self {
        Self {
            base: base.clone(),
            structure,
            warm: RefCell::new(Vec::new()),
        }
    }

    /// The arm of parameter vector `x`.
    pub fn arm_of(&self, x: &[f64]) -> ArmParams {
        let mut arm = self.base.arm.clone();
        arm.elastic_modulus_pa *= x[0].exp();
        arm.solid_area_m2 *= x[1].exp();
        arm.chamber_area_m2 *= x[2].exp();
        for (b, dx) in arm.chamber_angles_deg.iter_mut().zip(&x[3..6]) {
            *b += dx.to_degrees();
        }
        if x.len() >= 12 {
            let mut offsets = offsets_of(&arm);
            for (pattern, y) in offset_basis().iter().zip(&x[6..12]) {
                for (d, b) in offsets.iter_mut().zip(pattern) {
                    *d += y * b * OFFSET_UNIT_PA;
                }
            }
            let mut own = arm.controller_model.clone().unwrap_or_default();
            own.pressure_offsets_pa = Some(offsets.to_vec());
            arm.controller_model = Some(own);
        }
        arm
    }

    /// The predicted settled tips of `holds` on `arm` (None: a degenerate arm or a solve that
    /// did not converge): the equilibria under the hold pressures less the chambers' offsets
    /// ([`offsets_of`]), `A (p - delta) = N(q)`.
    pub fn predict(&self, arm: &ArmParams, holds: &[Hold]) -> Option<Vec<Vector3<f64>>> {
        let b = chamber_matrix(arm.chamber_radius_m, arm.beta_rad());
        let finite = [
            arm.elastic_modulus_pa,
            arm.solid_area_m2,
            arm.chamber_area_m2,
        ]
        .iter()
        .all(|v| v.is_finite() && *v > 0.0);
        if !finite || b.determinant().abs() / arm.chamber_radius_m.powi(2) <= 1e-3 {
            return None;
        }
        let model = match self.structure {
            ModelStructure::Controller => ArmModel::controller(arm),
            ModelStructure::Plant => ArmModel::plant(arm, &self.base.plant),
        };
        let straight = model.straight(arm.work_length_m);
        let mut st = Statics::new(model);
        let mut warm = self.warm.borrow_mut();
        warm.resize(holds.len(), None);
        let offsets = offsets_of(arm);
        let mut out = Vec::with_capacity(holds.len());
        for (h, w) in holds.iter().zip(warm.iter_mut()) {
            let q0 = w.clone().unwrap_or_else(|| straight.clone());
            let mut acting = h.pressures_pa;
            for (p, d) in acting.iter_mut().zip(&offsets) {
                *p -= d;
            }
            let mut eq = solve_equilibrium(&mut st, &acting, &q0, 1e-9, 200);
            if !eq.converged {
                eq = solve_equilibrium(&mut st, &acting, &straight, 1e-9, 400);
                if !eq.converged {
                    return None;
                }
            }
            st.update(&eq.q);
            out.push(st.tip());
            *w = Some(eq.q);
        }
        Some(out)
    }
}

struct StaticResiduals<'a> {
    model: &'a StaticModel,
    holds: &'a [Hold],
    /// Which chamber offsets are free (the others at the start).
    free_offsets: [bool; 6],
}

impl StaticResiduals<'_> {
    /// The full 12-vector of the solver's free coordinates `x` (the six physical ones, then
    /// the free offsets).
    fn full(&self, x: &[f64]) -> Vec<f64> {
        let mut out = x[..6].to_vec();
        let mut it = x[6..].iter();
        for f in self.free_offsets {
            out.push(if f {
                it.next().copied().unwrap_or(0.0)
            } else {
                0.0
            });
        }
        out
    }
}

impl Residuals for StaticResiduals<'_> {
    /// Tip errors in mm.
    fn residuals(&self, x: &[f64]) -> Option<Vec<f64>> {
        let tips = self
            .model
            .predict(&self.model.arm_of(&self.full(x)), self.holds)?;
        Some(
            tips.iter()
                .zip(self.holds)
                .flat_map(|(p, h)| (0..3).map(move |a| (p[a] - h.tip_m[a]) * 1e3))
                .collect(),
        )
    }

    fn step(&self, _i: usize) -> f64 {
        1e-5
    }
}

/// The prediction of one hold.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct HoldPrediction {
    /// The hold.
    pub hold: Hold,
    /// Whether it was fitted (false: held out).
    pub fitted: bool,
    /// The identified model's tip, m.
    pub predicted_m: [f64; 3],
    /// The given configuration's tip, m.
    pub nominal_m: [f64; 3],
}

/// The predictions of a fit at every hold (every `HOLDOUT_EVERY`-th held out), and the tip
/// errors (identified, given) of the fitted and of the held-out holds.
fn hold_predictions(
    holds: &[Hold],
    predicted: &[Vector3<f64>],
    nominal: &[Vector3<f64>],
) -> (
    Vec<HoldPrediction>,
    (TipErrors, TipErrors),
    (TipErrors, TipErrors),
) {
    let preds: Vec<HoldPrediction> = holds
        .iter()
        .zip(predicted.iter().zip(nominal))
        .enumerate()
        .map(|(i, (h, (p, n)))| HoldPrediction {
            hold: h.clone(),
            fitted: (i + 1) % HOLDOUT_EVERY != 0,
            predicted_m: (*p).into(),
            nominal_m: (*n).into(),
        })
        .collect();
    let errs = |fitted: bool| {
        let sel = || preds.iter().filter(move |p| p.fitted == fitted);
        (
            TipErrors::of(sel().map(HoldPrediction::error_m)),
            TipErrors::of(sel().map(HoldPrediction::nominal_error_m)),
        )
    };
    let (fitted, held_out) = (errs(true), errs(false));
    (preds, fitted, held_out)
}

impl HoldPrediction {
    /// |predicted - measured|, m.
    pub fn error_m(&self) -> f64 {
        (Vector3::from(self.predicted_m) - Vector3::from(self.hold.tip_m)).norm()
    }

    /// |nominal - measured|, m.
    pub fn nominal_error_m(&self) -> f64 {
        (Vector3::from(self.nominal_m) - Vector3::from(self.hold.tip_m)).norm()
    }
}

/// RMS and max of tip errors, m.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct TipErrors {
    /// Root mean square of |error|, m.
    pub rms_m: f64,
    /// Largest |error|, m.
    pub max_m: f64,
}

impl TipErrors {
    fn of(e: impl Iterator<Item = f64>) -> Self {
        let v: Vec<f64> = e.collect();
        let n = v.len().max(1) as f64;
        Self {
            rms_m: (v.iter().map(|x| x * x).sum::<f64>() / n).sqrt(),
            max_m: v.iter().copied().fold(0.0, f64::max),
        }
    }
}

/// The static fit.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StaticFit {
    /// The parameters ([`STATIC_KEYS`]).
    pub params: Vec<Estimate>,
    /// Every hold, fitted or held out, with its predictions.
    pub holds: Vec<HoldPrediction>,
    /// Tip errors of the fitted holds: identified model, given configuration.
    pub fitted: (TipErrors, TipErrors),
    /// Tip errors of the held-out holds: identified model, given configuration.
    pub held_out: (TipErrors, TipErrors),
    /// Condition number of the Jacobian at the optimum.
    pub condition: f64,
    /// Parameters determined only poorly (95 % interval beyond 10 %, 1 deg for an angle,
    /// 0.5 kPa for an offset coordinate).
    pub poorly_determined: Vec<String>,
    /// The offsets the holds do not determine (kept at the given configuration's), and why.
    pub not_identifiable: Vec<String>,
    /// Per section the mean of its three chambers' offsets (its common mode, which acts as a
    /// change of the section's natural length), with its 95 % interval; not identified when
    /// the split of the common mode between the sections was kept.
    pub common_offsets: Vec<Estimate>,
    /// Residual evaluations of the solver.
    pub evaluations: usize,
}

/// Fits the statics of `holds` (every [`HOLDOUT_EVERY`]-th held out) on `base`'s arm: the six
/// physical parameters of [`STATIC_KEYS`] and the chambers' static offsets of [`OFFSET_KEYS`].
/// An offset the holds do not determine (in a rank-deficient direction, or a 95 % interval
/// beyond [`OFFSET_UNDETERMINED_PA`]) is kept at `base`'s value and named in
/// [`StaticFit::not_identifiable`]; the physical parameters must all be determined.
pub fn fit_statics(base: &Params, structure: ModelStructure, holds: &[Hold]) -> Result<StaticFit> {
    let fitted: Vec<Hold> = holds
        .iter()
        .enumerate()
        .filter(|(i, _)| (i + 1) % HOLDOUT_EVERY != 0)
        .map(|(_, h)| h.clone())
        .collect();
    if fitted.len() < MIN_FITTED_HOLDS {
        return Err(IdentifyError::NotIdentifiable {
            params: STATIC_KEYS.iter().map(|s| s.to_string()).collect(),
            why: format!(
                "{} settled holds ({} fitted, every {HOLDOUT_EVERY}th held out); at least {} are needed",
                holds.len(),
                fitted.len(),
                MIN_FITTED_HOLDS + MIN_FITTED_HOLDS / (HOLDOUT_EVERY - 1) + 1
            ),
        });
    }
    let model = StaticModel::new(base, structure);
    let mut free_offsets = [true; 6];
    let mut not_identifiable = Vec::new();
    // Limits of the 95 % half-widths in the solver's coordinates: a factor e either way (1 in
    // ln), 30 deg for an angle, OFFSET_UNDETERMINED_PA for an offset; a tenth of each (0.5 kPa
    // for an offset, 1 deg for an angle, 10 %): determined, but poorly.
    let limit = |key: &str, f: f64| {
        if key.contains("pressure_offsets_pa") {
            f * OFFSET_UNDETERMINED_PA / OFFSET_UNIT_PA
        } else if key.contains("chamber_angles") {
            (30.0 * f).to_radians()
        } else {
            f
        }
    };
    let (solved, ci, condition, res) = loop {
        let res = StaticResiduals {
            model: &model,
            holds: &fitted,
            free_offsets,
        };
        let names: Vec<String> = STATIC_KEYS
            .iter()
            .chain(
                OFFSET_COORDS
                    .iter()
                    .zip(free_offsets)
                    .filter(|(_, f)| *f)
                    .map(|(k, _)| k),
            )
            .map(|s| s.to_string())
            .collect();
        let solved = solve("statics", &res, &vec![0.0; names.len()])?;
        let checked = intervals(&solved, &names)
            .map_err(|bad| (bad, "the settled tips do not change in these directions of the parameters (rank-deficient Jacobian)".to_string()))
            .and_then(|(ci, cond)| {
                // Intervals wider than the parameter itself: not determined either.
                let vague: Vec<String> = names
                    .iter()
                    .zip(&ci)
                    .filter(|(k, c)| c.is_nan() || **c >= limit(k, 1.0))
                    .map(|(k, _)| k.clone())
                    .collect();
                if vague.is_empty() {
                    Ok((ci, cond))
                } else {
                    Err((vague, format!(
                        "their 95 % intervals are wider than the parameters (a factor e either way; 30 deg for an angle; {} kPa for an offset): at {:?} (ln E/E0, ln A_s/A_s0, ln A_d/A_d0, angle offsets in rad, pressure offsets in 10 kPa) +- {:?}",
                        OFFSET_UNDETERMINED_PA * 1e-3,
                        solved.x, ci
                    )))
                }
            });
        match checked {
            Ok((ci, cond)) => break (solved, ci, cond, res),
            Err((bad, why)) => {
                let physical: Vec<String> = bad
                    .iter()
                    .filter(|k| !k.contains("pressure_offsets_pa"))
                    .cloned()
                    .collect();
                let offsets: Vec<usize> = (0..6)
                    .filter(|&j| free_offsets[j] && bad.iter().any(|k| k == OFFSET_COORDS[j]))
                    .collect();
                if offsets.is_empty() {
                    return Err(IdentifyError::NotIdentifiable {
                        params: physical,
                        why,
                    });
                }
                // Keep the undetermined offsets at the start and fit again.
                for &j in &offsets {
                    free_offsets[j] = false;
                }
                not_identifiable.push(format!(
                    "{}: the settled holds do not determine it (kept at the given configuration's offsets; the other offset coordinates are fitted); {why}",
                    offsets
                        .iter()
                        .map(|&j| OFFSET_COORDS[j])
                        .collect::<Vec<_>>()
                        .join("; ")
                ));
            }
        }
    };
    let full = res.full(&solved.x);
    let keys: Vec<&str> = STATIC_KEYS.iter().chain(&OFFSET_COORDS).copied().collect();
    let poorly: Vec<String> = keys
        .iter()
        .zip(
            ci[..6]
                .iter()
                .copied()
                .chain(free_offsets.iter().scan(6, |k, f| {
                    Some(if *f {
                        *k += 1;
                        ci.get(*k - 1).copied().unwrap_or(f64::NAN)
                    } else {
                        f64::NAN
                    })
                })),
        )
        .filter(|(k, c)| !c.is_nan() && *c >= limit(k, 0.1))
        .map(|(k, _)| k.to_string())
        .collect();
    let arm = model.arm_of(&full);
    let nominal = &base.arm;
    let mut params = vec![
        estimate(
            STATIC_KEYS[0],
            nominal.elastic_modulus_pa,
            arm.elastic_modulus_pa,
            ci[0] * arm.elastic_modulus_pa,
        ),
        estimate(
            STATIC_KEYS[1],
            nominal.solid_area_m2,
            arm.solid_area_m2,
            ci[1] * arm.solid_area_m2,
        ),
        estimate(
            STATIC_KEYS[2],
            nominal.chamber_area_m2,
            arm.chamber_area_m2,
            ci[2] * arm.chamber_area_m2,
        ),
    ];
    for j in 0..3 {
        params.push(estimate(
            STATIC_KEYS[3 + j],
            nominal.chamber_angles_deg[j],
            arm.chamber_angles_deg[j],
            ci[3 + j].to_degrees(),
        ));
    }
    // The offsets' covariance: that of the free coordinates (zero for kept ones), through the
    // basis to the chambers, `cov_delta = T C T^T`.
    let cov_y = offset_covariance(&solved, &free_offsets);
    let basis = offset_basis();
    let var_of = |w: &[f64; 6]| -> f64 {
        // Variance of sum_j w_j delta_j: u = T^T w, u^T C u.
        let u: Vec<f64> = basis
            .iter()
            .map(|pattern| pattern.iter().zip(w).map(|(b, w)| b * w).sum())
            .collect();
        cov_y.as_ref().map_or(f64::NAN, |c| {
            (0..6)
                .flat_map(|i| (0..6).map(move |k| (i, k)))
                .map(|(i, k)| u[i] * c[(i, k)] * u[k])
                .sum()
        })
    };
    let (given, offsets) = (offsets_of(nominal), offsets_of(&arm));
    // A chamber's offset is identified when the arm's common mode and its section's
    // differences are; the split of the common mode between the sections, if kept, is
    // reported on its own (`common_offsets`, `not_identifiable`).
    let section_free = |sec: usize| free_offsets[2 + 2 * sec] && free_offsets[3 + 2 * sec];
    let commons_free = free_offsets[0] && free_offsets[1];
    for j in 0..6 {
        let mut w = [0.0; 6];
        w[j] = 1.0;
        params.push(Estimate {
            key: OFFSET_KEYS[j].to_string(),
            nominal: given[j],
            value: offsets[j],
            ci95: 1.96 * var_of(&w).sqrt() * OFFSET_UNIT_PA,
            identified: free_offsets[0] && section_free(j / 3),
        });
    }
    let common_offsets: Vec<Estimate> = (0..2)
        .map(|sec| {
            let mut w = [0.0; 6];
            for v in &mut w[3 * sec..3 * sec + 3] {
                *v = 1.0 / 3.0;
            }
            let mean = |o: &[f64; 6]| o[3 * sec..3 * sec + 3].iter().sum::<f64>() / 3.0;
            Estimate {
                key: format!("section {sec} common offset (mean of its three chambers)"),
                nominal: mean(&given),
                value: mean(&offsets),
                ci95: 1.96 * var_of(&w).sqrt() * OFFSET_UNIT_PA,
                identified: commons_free,
            }
        })
        .collect();
    let fresh = StaticModel::new(base, structure);
    let predicted = fresh.predict(&arm, holds).ok_or_else(|| {
        IdentifyError::Input("the identified model has no equilibrium at some hold".into())
    })?;
    let nominal_model = StaticModel::new(base, structure);
    let nominal_tips = nominal_model.predict(&base.arm, holds).ok_or_else(|| {
        IdentifyError::Input("the given configuration has no equilibrium at some hold".into())
    })?;
    let (preds, fitted, held_out) = hold_predictions(holds, &predicted, &nominal_tips);
    Ok(StaticFit {
        params,
        fitted,
        held_out,
        holds: preds,
        condition,
        poorly_determined: poorly,
        not_identifiable,
        common_offsets,
        evaluations: solved.evaluations,
    })
}

/// The covariance `s^2 (J^T J)^-1` of the six offset coordinates of a solved statics fit
/// (zero rows and columns for the kept ones), in the solver's units; None if singular.
fn offset_covariance(solved: &Solved, free_offsets: &[bool; 6]) -> Option<DMatrix64> {
    let (m, n) = solved.jacobian.shape();
    let rss: f64 = solved.residuals.iter().map(|r| r * r).sum();
    let s2 = rss / (m.saturating_sub(n)).max(1) as f64;
    let inv = (solved.jacobian.transpose() * &solved.jacobian).try_inverse()?;
    // The solver's column of each offset coordinate (the physical six first).
    let mut col = [None; 6];
    let mut next = 6;
    for (c, f) in col.iter_mut().zip(free_offsets) {
        if *f {
            *c = Some(next);
            next += 1;
        }
    }
    let mut out = DMatrix64::zeros(6, 6);
    for (i, ci) in col.iter().enumerate() {
        for (k, ck) in col.iter().enumerate() {
            if let (Some(a), Some(b)) = (ci, ck) {
                out[(i, k)] = inv[(*a, *b)] * s2;
            }
        }
    }
    Some(out)
}

fn estimate(key: &str, nominal: f64, value: f64, ci95: f64) -> Estimate {
    Estimate {
        key: key.to_string(),
        nominal,
        value,
        ci95,
        identified: true,
    }
}

// ---------------------------------------------------------------------------------------------
// The controller's model.

/// The keys of the controller model's effective parameters of `sections` sections, in the
/// order of [`ControllerModelFit::params`]: per section the modulus, the solid area and the
/// mass fraction.
pub fn controller_model_keys(sections: usize) -> Vec<String> {
    let mut keys = Vec::new();
    for name in ["elastic_modulus_pa", "solid_area_m2", "mass_fractions"] {
        for s in 0..sections {
            keys.push(format!("arm.controller_model.{name}[{s}]"));
        }
    }
    keys
}

/// The controller model's effective parameters of a base arm (its `[arm.controller_model]`
/// where given, else the values the `[arm]` keys give): per section modulus, solid area, mass
/// fraction.
fn controller_start(arm: &ArmParams) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
    let n = arm.sections;
    let own = arm.controller_model.as_ref();
    let pick = |v: Option<&Vec<f64>>, default: f64| {
        v.filter(|v| v.len() == n)
            .cloned()
            .unwrap_or_else(|| vec![default; n])
    };
    (
        pick(
            own.and_then(|c| c.elastic_modulus_pa.as_ref()),
            arm.elastic_modulus_pa,
        ),
        pick(
            own.and_then(|c| c.solid_area_m2.as_ref()),
            arm.solid_area_m2,
        ),
        pick(own.and_then(|c| c.mass_fractions.as_ref()), 1.0 / n as f64),
    )
}

/// The controller's model with a parameter vector: `x` = (ln E_i/E_i0 per section, ln
/// A_s,i/A_s,i0 per section, f_i - f_i0 for the first `sections - 1` mass fractions; the last
/// fraction is 1 minus the others), of the free entries of [`controller_model_keys`] (the
/// others at the start).
struct ControllerResiduals<'a> {
    model: &'a StaticModel,
    holds: &'a [Hold],
    start: (Vec<f64>, Vec<f64>, Vec<f64>),
    /// Which of the `3 sections - 1` coordinates are free.
    free: Vec<bool>,
}

impl ControllerResiduals<'_> {
    fn sections(&self) -> usize {
        self.start.0.len()
    }

    /// The full coordinate vector of the free ones.
    fn full(&self, x: &[f64]) -> Vec<f64> {
        let mut it = x.iter();
        self.free
            .iter()
            .map(|&f| {
                if f {
                    it.next().copied().unwrap_or(0.0)
                } else {
                    0.0
                }
            })
            .collect()
    }

    /// Per section modulus, solid area and mass fraction of the free coordinates `x`.
    fn values(&self, x: &[f64]) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
        let n = self.sections();
        let f = self.full(x);
        let e: Vec<f64> = (0..n).map(|s| self.start.0[s] * f[s].exp()).collect();
        let a: Vec<f64> = (0..n).map(|s| self.start.1[s] * f[n + s].exp()).collect();
        let mut m: Vec<f64> = (0..n - 1).map(|s| self.start.2[s] + f[2 * n + s]).collect();
        m.push(1.0 - m.iter().sum::<f64>());
        (e, a, m)
    }

    fn arm_of(&self, x: &[f64]) -> ArmParams {
        let (e, a, m) = self.values(x);
        let mut arm = self.model.base.arm.clone();
        arm.controller_model = Some(crate::config::ControllerModelParams {
            elastic_modulus_pa: Some(e),
            solid_area_m2: Some(a),
            mass_fractions: Some(m),
            pressure_offsets_pa: arm
                .controller_model
                .as_ref()
                .and_then(|c| c.pressure_offsets_pa.clone()),
        });
        arm
    }
}

impl Residuals for ControllerResiduals<'_> {
    /// Tip errors in mm.
    fn residuals(&self, x: &[f64]) -> Option<Vec<f64>> {
        let (_, _, m) = self.values(x);
        if m.iter().any(|f| f.is_nan() || *f <= 0.0) {
            return None;
        }
        let tips = self.model.predict(&self.arm_of(x), self.holds)?;
        Some(
            tips.iter()
                .zip(self.holds)
                .flat_map(|(p, h)| (0..3).map(move |a| (p[a] - h.tip_m[a]) * 1e3))
                .collect(),
        )
    }

    fn step(&self, _i: usize) -> f64 {
        1e-5
    }
}

/// The fit of the controller model's effective parameters.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ControllerModelFit {
    /// The parameters ([`controller_model_keys`]); one the holds cannot determine is kept at
    /// its start and marked not identified.
    pub params: Vec<Estimate>,
    /// Every hold, fitted or held out, with the controller model's predictions (identified;
    /// `nominal_m`: the controller's model of the physical fit alone, before this one).
    pub holds: Vec<HoldPrediction>,
    /// Tip errors of the fitted holds: identified, the physical values alone.
    pub fitted: (TipErrors, TipErrors),
    /// Tip errors of the held-out holds: identified, the physical values alone.
    pub held_out: (TipErrors, TipErrors),
    /// Why the parameters not identified were not (empty if all were).
    pub not_identifiable: Vec<String>,
}

/// Fits the controller model's effective parameters (per section modulus and solid area, the
/// split of the given total mass between the section tips) to the tips of `holds` (every
/// [`HOLDOUT_EVERY`]-th held out), on `base`'s arm otherwise (its chamber area and angles:
/// the physical fit's). A coordinate the holds do not determine (rank-deficient, or a 95 %
/// interval wider than a factor e, or than 0.5 of a mass fraction) is kept at its start and
/// reported, and the rest fitted again.
pub fn fit_controller_model(base: &Params, holds: &[Hold]) -> Result<ControllerModelFit> {
    let fitted: Vec<Hold> = holds
        .iter()
        .enumerate()
        .filter(|(i, _)| (i + 1) % HOLDOUT_EVERY != 0)
        .map(|(_, h)| h.clone())
        .collect();
    let n = base.arm.sections;
    let keys = controller_model_keys(n);
    // The solver's coordinates: the last mass fraction is not one.
    let coords: Vec<String> = keys[..3 * n - 1].to_vec();
    let model = StaticModel::new(base, ModelStructure::Controller);
    let start = controller_start(&base.arm);
    let mut free = vec![true; coords.len()];
    let mut why = Vec::new();
    let (solved, ci) = loop {
        let res = ControllerResiduals {
            model: &model,
            holds: &fitted,
            start: start.clone(),
            free: free.clone(),
        };
        let names: Vec<String> = coords
            .iter()
            .zip(&free)
            .filter(|(_, f)| **f)
            .map(|(k, _)| k.clone())
            .collect();
        if names.is_empty() || fitted.len() < MIN_FITTED_HOLDS {
            break (None, Vec::new());
        }
        let solved = solve("controller model", &res, &vec![0.0; names.len()])?;
        let checked = intervals(&solved, &names).and_then(|(ci, _)| {
            let vague: Vec<String> = names
                .iter()
                .zip(&ci)
                .filter(|(k, c)| {
                    c.is_nan()
                        || **c
                            >= if k.contains("mass_fractions") {
                                0.5
                            } else {
                                1.0
                            }
                })
                .map(|(k, _)| k.clone())
                .collect();
            if vague.is_empty() { Ok(ci) } else { Err(vague) }
        });
        match checked {
            Ok(ci) => break (Some((res.full(&solved.x), solved)), ci),
            Err(mut bad) => {
                for (k, f) in coords.iter().zip(free.iter_mut()) {
                    if bad.contains(k) {
                        *f = false;
                    }
                }
                // The last fraction is 1 minus the others: kept with them.
                if bad.iter().any(|k| k.contains("mass_fractions"))
                    && !free[2 * n..].contains(&true)
                {
                    bad.push(keys[3 * n - 1].clone());
                }
                why.push(format!(
                    "{}: the settled tips do not determine them (kept at the start)",
                    bad.join(", ")
                ));
            }
        }
    };
    if fitted.len() < MIN_FITTED_HOLDS {
        why.push(format!(
            "every controller-model parameter: {} fitted holds, at least {MIN_FITTED_HOLDS} needed",
            fitted.len()
        ));
    }
    let full = solved
        .as_ref()
        .map_or(vec![0.0; coords.len()], |(f, _)| f.clone());
    let all = ControllerResiduals {
        model: &model,
        holds: &fitted,
        start: start.clone(),
        free: vec![true; coords.len()],
    };
    let arm = all.arm_of(&full);
    let (e, a, m) = all.values(&full);
    // 95 % half-widths of the free coordinates, in the parameters' units; the last mass
    // fraction's from the covariance of the others (it is 1 minus their sum).
    let mut half = vec![f64::NAN; coords.len()];
    let mut it = ci.iter();
    for (h, f) in half.iter_mut().zip(&free) {
        if *f && let Some(c) = it.next() {
            *h = *c;
        }
    }
    let last_fraction_ci = solved.as_ref().and_then(|(_, s)| {
        let mass_cols: Vec<usize> = coords
            .iter()
            .zip(&free)
            .filter(|(_, f)| **f)
            .enumerate()
            .filter(|(_, (k, _))| k.contains("mass_fractions"))
            .map(|(i, _)| i)
            .collect();
        if mass_cols.is_empty() {
            return None;
        }
        let (rows, cols) = s.jacobian.shape();
        let rss: f64 = s.residuals.iter().map(|r| r * r).sum();
        let s2 = rss / (rows.saturating_sub(cols)).max(1) as f64;
        let inv = (s.jacobian.transpose() * &s.jacobian).try_inverse()?;
        let inv = &inv;
        let var: f64 = mass_cols
            .iter()
            .flat_map(|&i| mass_cols.iter().map(move |&j| inv[(i, j)]))
            .sum::<f64>()
            * s2;
        Some(1.96 * var.sqrt())
    });
    let mut params = Vec::with_capacity(keys.len());
    for s in 0..n {
        params.push(Estimate {
            key: keys[s].clone(),
            nominal: start.0[s],
            value: e[s],
            ci95: half[s] * e[s],
            identified: free[s] && solved.is_some(),
        });
    }
    for s in 0..n {
        params.push(Estimate {
            key: keys[n + s].clone(),
            nominal: start.1[s],
            value: a[s],
            ci95: half[n + s] * a[s],
            identified: free[n + s] && solved.is_some(),
        });
    }
    for s in 0..n {
        let last = s == n - 1;
        let identified = solved.is_some()
            && if last {
                free[2 * n..].iter().any(|f| *f)
            } else {
                free[2 * n + s]
            };
        params.push(Estimate {
            key: keys[2 * n + s].clone(),
            nominal: start.2[s],
            value: m[s],
            ci95: if last {
                last_fraction_ci.unwrap_or(f64::NAN)
            } else {
                half[2 * n + s]
            },
            identified,
        });
    }
    let fresh = StaticModel::new(base, ModelStructure::Controller);
    let predicted = fresh.predict(&arm, holds).ok_or_else(|| {
        IdentifyError::Input(
            "the identified controller model has no equilibrium at some hold".into(),
        )
    })?;
    let before = StaticModel::new(base, ModelStructure::Controller)
        .predict(&base.arm, holds)
        .ok_or_else(|| {
            IdentifyError::Input(
                "the controller's model of the physical fit has no equilibrium at some hold".into(),
            )
        })?;
    let (preds, fitted, held_out) = hold_predictions(holds, &predicted, &before);
    Ok(ControllerModelFit {
        params,
        fitted,
        held_out,
        holds: preds,
        not_identifiable: why,
    })
}

// ---------------------------------------------------------------------------------------------
// The actuator.

/// The command and chamber pressures of one run's ticks, for the actuator's fit.
#[derive(Debug, Clone, PartialEq)]
pub struct PressureTrace {
    /// Tick period, s.
    pub dt_s: f64,
    /// The commands, Pa.
    pub command_pa: Vec<[f64; 6]>,
    /// The measured chamber pressures, Pa.
    pub chamber_pa: Vec<[f64; 6]>,
}

impl PressureTrace {
    /// The trace of `ticks` (a constant tick period is required).
    pub fn of(ticks: &[TickRecord]) -> Result<Self> {
        if ticks.len() < 3 {
            return Err(IdentifyError::Input(format!(
                "{} ticks: too short a run",
                ticks.len()
            )));
        }
        let dt = ticks[1].t_s - ticks[0].t_s;
        let even = ticks
            .windows(2)
            .all(|w| ((w[1].t_s - w[0].t_s) - dt).abs() <= 1e-6 * dt.abs().max(1e-9));
        if !(dt > 0.0 && even) {
            return Err(IdentifyError::Input(
                "the ticks are not evenly spaced in time (a gap: a log cut or damaged inside)"
                    .into(),
            ));
        }
        Ok(Self {
            dt_s: dt,
            command_pa: ticks.iter().map(|t| t.command_pa).collect(),
            chamber_pa: ticks.iter().map(|t| t.chamber_pa).collect(),
        })
    }
}

/// Names of the actuator parameters.
pub const ACTUATOR_KEYS: [&str; 3] = [
    "actuator.lag_s",
    "actuator.rate_limit_pa_per_s",
    "actuator.hysteresis_pa",
];

/// Every this-many-th tick is a residual of the actuator's fit.
const ACTUATOR_RESIDUAL_EVERY: usize = 2;

/// The rate limit counts as reached when the fitted chambers move at it for at least this
/// long (summed over the chambers and the runs), s: 10 ticks of 1 ms.
pub const RATE_LIMIT_REACHED_S: f64 = 0.01;

/// A tick counts as at the rate limit when its chamber moves by at least this fraction of
/// `r dt`.
const AT_RATE_LIMIT: f64 = 0.999;

struct ActuatorResiduals<'a> {
    /// The start (and, for the parameters not free, the fixed) values.
    start: crate::config::ActuatorParams,
    /// The pressure limits `[p_min, p_max]`, Pa.
    limits: (f64, f64),
    traces: &'a [PressureTrace],
    /// Which of the three parameters are free (the others at the start value).
    free: [bool; 3],
}

impl ActuatorResiduals<'_> {
    /// The full parameter vector (ln lag/lag0, ln rate/rate0, hysteresis / 10 kPa) of the free
    /// ones.
    fn full(&self, x: &[f64]) -> [f64; 3] {
        let mut out = [0.0, 0.0, self.start.hysteresis_pa / 1e4];
        let mut it = x.iter();
        for (o, f) in out.iter_mut().zip(self.free) {
            if f && let Some(v) = it.next() {
                *o = *v;
            }
        }
        out
    }

    fn params_of(&self, x: &[f64]) -> crate::config::ActuatorParams {
        let f = self.full(x);
        crate::config::ActuatorParams {
            lag_s: self.start.lag_s.max(1e-4) * f[0].exp(),
            rate_limit_pa_per_s: self.start.rate_limit_pa_per_s * f[1].exp(),
            hysteresis_pa: (f[2] * 1e4).max(0.0),
        }
    }
}

/// Replays `traces` through the actuator `p` (the recorded commands from each run's first
/// measured pressures) and hands every tick's simulated and measured pressures to `each`
/// (tick index, simulated before, simulated after, measured after). False if `p` cannot be
/// simulated.
fn replay_actuator(
    p: &crate::config::ActuatorParams,
    limits: (f64, f64),
    traces: &[PressureTrace],
    mut each: impl FnMut(&PressureTrace, usize, &[f64; 6], &[f64; 6], &[f64; 6]),
) -> bool {
    if !(p.lag_s.is_finite()
        && p.lag_s >= 0.0
        && p.rate_limit_pa_per_s.is_finite()
        && p.rate_limit_pa_per_s > 0.0
        && p.hysteresis_pa.is_finite())
    {
        return false;
    }
    for tr in traces {
        let mut act = Actuator::new(p, limits.0, limits.1, tr.chamber_pa[0]);
        let mut before = act.pressures();
        for k in 1..tr.chamber_pa.len() {
            let sim = act.step(tr.command_pa[k - 1], tr.dt_s);
            each(tr, k, &before, &sim, &tr.chamber_pa[k]);
            before = sim;
        }
    }
    true
}

/// How the chambers of actuator `p` move under the recorded commands: the time they spend at
/// `p`'s rate limit (summed over the chambers and the runs), s, and their fastest slope, Pa/s.
fn chamber_motion(
    p: &crate::config::ActuatorParams,
    limits: (f64, f64),
    traces: &[PressureTrace],
) -> (f64, f64) {
    let (mut limited_s, mut fastest) = (0.0, 0.0_f64);
    replay_actuator(p, limits, traces, |tr, _, before, after, _| {
        for (a, b) in after.iter().zip(before) {
            let slope = (a - b).abs() / tr.dt_s;
            fastest = fastest.max(slope);
            if slope >= AT_RATE_LIMIT * p.rate_limit_pa_per_s {
                limited_s += tr.dt_s;
            }
        }
    });
    (limited_s, fastest)
}

impl Residuals for ActuatorResiduals<'_> {
    /// Chamber pressure errors in kPa.
    fn residuals(&self, x: &[f64]) -> Option<Vec<f64>> {
        let mut out = Vec::new();
        let ok = replay_actuator(
            &self.params_of(x),
            self.limits,
            self.traces,
            |_, k, _, sim, measured| {
                if k % ACTUATOR_RESIDUAL_EVERY == 0 {
                    out.extend((0..6).map(|j| (sim[j] - measured[j]) * 1e-3));
                }
            },
        );
        ok.then_some(out)
    }

    fn step(&self, i: usize) -> f64 {
        let free_index: Vec<usize> = (0..3).filter(|&k| self.free[k]).collect();
        match free_index.get(i) {
            Some(2) => 1e-3,
            _ => 1e-4,
        }
    }
}

/// The actuator fit.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ActuatorFit {
    /// The parameters ([`ACTUATOR_KEYS`]). A rate limit the runs do not reach is not
    /// identified: kept at the given configuration's value, or raised to the fastest slope of
    /// the chambers if that is faster (a lower bound), and named in `not_identifiable`.
    pub params: Vec<Estimate>,
    /// RMS of the chamber pressure residuals: identified, given configuration, Pa.
    pub rms_pa: (f64, f64),
    /// Time the identified actuator's chambers spend at its rate limit under the recorded
    /// commands, summed over the chambers and the runs, s (the rate limit is identified from
    /// these stretches; at least [`RATE_LIMIT_REACHED_S`]).
    pub rate_limited_s: f64,
    /// The fastest chamber slope the identified lag alone asks for under the recorded
    /// commands (the rate limit lifted), Pa/s: a step of `dp` asks for about `dp / tau`, so
    /// the rate limit shows only where this exceeds it.
    pub lag_slope_max_pa_per_s: f64,
    /// Correlation of the lag's and the rate limit's estimates (from `(J^T J)^-1`; NaN unless
    /// both are identified): near 0 when the runs tell them apart (the rate limit clips the
    /// slopes of the large steps, the lag shapes the small steps and every step's end).
    pub lag_rate_correlation: f64,
    /// Why the parameters not identified were not (empty if all three were).
    pub not_identifiable: Vec<String>,
}

/// Fits the actuator's lag, rate limit and hysteresis to `traces`: the chambers replayed
/// through [`Actuator`] under the recorded commands, the residuals the measured chamber
/// pressures. The lag is required ([`IdentifyError::NotIdentifiable`] without it); the
/// hysteresis is kept at `base`'s when the traces do not determine it. The rate limit is
/// identified only where the fitted chambers move at it for at least
/// [`RATE_LIMIT_REACHED_S`] (steps larger than `r tau`); otherwise the traces show only that
/// it is at least the chambers' fastest slope: it is kept at `base`'s value if that is at
/// least as fast, raised to that lower bound if not, and the lag is fitted again with it.
pub fn fit_actuator(base: &Params, traces: &[PressureTrace]) -> Result<ActuatorFit> {
    let limits = (base.arm.p_min_pa, base.arm.p_max_pa);
    let nominal = &base.actuator;
    let mut start = nominal.clone();
    let mut free = [true; 3];
    let mut why = Vec::new();
    loop {
        let res = ActuatorResiduals {
            start: start.clone(),
            limits,
            traces,
            free,
        };
        let names: Vec<String> = (0..3)
            .filter(|&k| free[k])
            .map(|k| ACTUATOR_KEYS[k].to_string())
            .collect();
        let x0: Vec<f64> = (0..3)
            .filter(|&k| free[k])
            .map(|k| res.full(&[])[k])
            .collect();
        let solved = solve("actuator", &res, &x0)?;
        let fitted = res.params_of(&solved.x);
        let checked = intervals(&solved, &names).and_then(|(ci, _)| {
            // Half-widths beyond 50 % (ln scale) or 5 kPa: not determined.
            let mut vague: Vec<String> = names
                .iter()
                .zip(&ci)
                .filter(|(_, c)| c.is_nan() || **c >= 0.5)
                .map(|(n, _)| n.clone())
                .collect();
            // A rate limit the fitted chambers (almost) never move at is not seen, however
            // narrow its interval.
            if free[1] && chamber_motion(&fitted, limits, traces).0 < RATE_LIMIT_REACHED_S {
                vague.push(ACTUATOR_KEYS[1].to_string());
            }
            if vague.is_empty() { Ok(ci) } else { Err(vague) }
        });
        match checked {
            Ok(ci) => {
                let mut it = ci.iter();
                let mut ci_of = |k: usize| if free[k] { it.next().copied() } else { None };
                let c = [ci_of(0), ci_of(1), ci_of(2)];
                let values = [
                    fitted.lag_s,
                    fitted.rate_limit_pa_per_s,
                    fitted.hysteresis_pa,
                ];
                let nominals = [
                    nominal.lag_s,
                    nominal.rate_limit_pa_per_s,
                    nominal.hysteresis_pa,
                ];
                let scale = [fitted.lag_s, fitted.rate_limit_pa_per_s, 1e4];
                let params = (0..3)
                    .map(|k| Estimate {
                        key: ACTUATOR_KEYS[k].to_string(),
                        nominal: nominals[k],
                        // A parameter not free holds its start value: the nominal one, or
                        // the rate limit's lower bound.
                        value: values[k],
                        ci95: c[k].map_or(f64::NAN, |c| c * scale[k]),
                        identified: free[k],
                    })
                    .collect();
                let rms = |r: Option<Vec<f64>>| {
                    r.map_or(f64::NAN, |r| {
                        (r.iter().map(|v| v * v).sum::<f64>() / r.len().max(1) as f64).sqrt() * 1e3
                    })
                };
                let nominal_res = ActuatorResiduals {
                    start: nominal.clone(),
                    limits,
                    traces,
                    free: [false; 3],
                };
                let unlimited = crate::config::ActuatorParams {
                    rate_limit_pa_per_s: 1e15,
                    ..fitted.clone()
                };
                // ln lag and ln rate are the first two coordinates when both are free.
                let lag_rate_correlation = if free[0] && free[1] {
                    (solved.jacobian.transpose() * &solved.jacobian)
                        .try_inverse()
                        .map_or(f64::NAN, |inv| {
                            inv[(0, 1)] / (inv[(0, 0)] * inv[(1, 1)]).sqrt()
                        })
                } else {
                    f64::NAN
                };
                return Ok(ActuatorFit {
                    params,
                    rms_pa: (
                        rms(Some(solved.residuals.clone())),
                        rms(nominal_res.residuals(&[])),
                    ),
                    rate_limited_s: chamber_motion(&fitted, limits, traces).0,
                    lag_slope_max_pa_per_s: chamber_motion(&unlimited, limits, traces).1,
                    lag_rate_correlation,
                    not_identifiable: why,
                });
            }
            Err(bad) => {
                if bad.iter().any(|n| n == ACTUATOR_KEYS[0]) {
                    return Err(IdentifyError::NotIdentifiable {
                        params: vec![ACTUATOR_KEYS[0].to_string()],
                        why: "the chamber pressures never follow a change of the command (no steps or chirps)".into(),
                    });
                }
                if free[1] && bad.iter().any(|n| n == ACTUATOR_KEYS[1]) {
                    free[1] = false;
                    // The chambers' fastest slope at the lag fitted so far with the limit
                    // lifted: the runs show that the limit is at least that fast.
                    let unlimited = crate::config::ActuatorParams {
                        rate_limit_pa_per_s: 1e15,
                        ..fitted.clone()
                    };
                    let fastest = chamber_motion(&unlimited, limits, traces).1;
                    let given = nominal.rate_limit_pa_per_s;
                    let mpa = |v: f64| v * 1e-6;
                    if fastest <= given {
                        why.push(format!(
                            "{}: not reached by these runs (the chambers' fastest slope, {:.2} MPa/s, stays below it; a step larger than rate limit x lag shows it, e.g. the common-mode steps of launch/scenarios/identify.toml); kept at the given {:.2} MPa/s",
                            ACTUATOR_KEYS[1],
                            mpa(fastest),
                            mpa(given)
                        ));
                    } else {
                        start.rate_limit_pa_per_s = fastest;
                        why.push(format!(
                            "{}: not reached by these runs, but the chambers move at up to {:.2} MPa/s, faster than the given {:.2} MPa/s: set to that lower bound (the limit is at least that; a step larger than rate limit x lag shows it)",
                            ACTUATOR_KEYS[1],
                            mpa(fastest),
                            mpa(given)
                        ));
                    }
                }
                if free[2] && bad.iter().any(|n| n == ACTUATOR_KEYS[2]) {
                    free[2] = false;
                    why.push(format!(
                        "{}: the runs do not determine it (no reversal of a command within a few kPa); kept at the given {:.1} kPa",
                        ACTUATOR_KEYS[2],
                        nominal.hysteresis_pa * 1e-3
                    ));
                }
            }
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Damping.

/// Names of the damping parameters: the PCC plant's joint damping
/// `D = alpha diag(M(q_ref)) + beta diag(K_e)` (`[plant]`, shared/docs/model.md).
pub const DAMPING_KEYS: [&str; 2] = [
    "plant.damping_mass_rate_per_s",
    "plant.damping_stiffness_time_s",
];

/// A command changing faster than this (any chamber, one tick) makes a dynamic segment: the
/// steps and chirps of the excitation, not the holds' ramps (<= 0.15 MPa/s), Pa/s.
pub const DYNAMIC_RATE_PA_PER_S: f64 = 0.5e6;
/// Longest dynamic segment simulated, s (each residual evaluation simulates every segment).
pub const DAMPING_WINDOW_MAX_S: f64 = 12.0;
/// The range the damping fit searches: alpha in 1/s, beta in s (the stiffest mode of the PCC
/// plant, ~340 rad/s, keeps the 1 ms Runge-Kutta step stable up to beta ~0.02 s).
pub const DAMPING_RANGE: [(f64, f64); 2] = [(1.0e-3, 100.0), (1.0e-6, 0.015)];
/// Every this-many-th tick of a dynamic segment is a residual of the damping fit.
const DAMPING_RESIDUAL_EVERY: usize = 4;
/// A damping parameter whose 95 % half-width reaches this (ln scale: a factor 1.65 either
/// way) is not determined by the segments.
const DAMPING_UNDETERMINED_LN: f64 = 0.5;

/// A dynamic segment of a run: from the end of a settled hold (the arm at rest) to the next
/// settled hold (or the run's end), at most [`DAMPING_WINDOW_MAX_S`] long, in which the
/// command changes faster than [`DYNAMIC_RATE_PA_PER_S`].
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DynamicWindow {
    /// Index of the log among the inputs.
    pub log: usize,
    /// Start and end, s of the run.
    pub window_s: (f64, f64),
    /// Tick period, s.
    #[serde(skip)]
    pub dt_s: f64,
    /// The settled chamber pressures at the start (the hold's), Pa.
    #[serde(skip)]
    pub start_pa: [f64; 6],
    /// The settled tip at the start (the hold's), m.
    #[serde(skip)]
    pub start_tip_m: [f64; 3],
    /// The commands of the ticks from the start, Pa (command k acts until tick k + 1).
    #[serde(skip)]
    pub command_pa: Vec<[f64; 6]>,
    /// The measured tips of the ticks after the start (tip k follows command k), m.
    #[serde(skip)]
    pub tip_m: Vec<[f64; 3]>,
}

/// The dynamic segments of `runs` that start at the end of one of `holds`.
pub fn dynamic_windows(runs: &[(String, Vec<TickRecord>)], holds: &[Hold]) -> Vec<DynamicWindow> {
    let mut out = Vec::new();
    for h in holds {
        let Some((_, ticks)) = runs.get(h.log) else {
            continue;
        };
        if ticks.len() < 3 {
            continue;
        }
        let dt = ticks[1].t_s - ticks[0].t_s;
        if !dt.is_finite() || dt <= 0.0 {
            continue;
        }
        let Some(k0) = ticks.iter().rposition(|t| t.t_s <= h.window_s.1 + 1e-9) else {
            continue;
        };
        let next = holds
            .iter()
            .filter(|g| g.log == h.log && g.window_s.0 > h.window_s.1)
            .map(|g| g.window_s.0)
            .fold(f64::INFINITY, f64::min);
        let t_end = next.min(ticks[k0].t_s + DAMPING_WINDOW_MAX_S);
        let k1 = ticks
            .iter()
            .rposition(|t| t.t_s <= t_end + 1e-9)
            .unwrap_or(k0);
        if k1 <= k0 + 1 {
            continue;
        }
        let fast = ticks[k0..=k1].windows(2).any(|w| {
            w[1].command_pa
                .iter()
                .zip(&w[0].command_pa)
                .any(|(a, b)| (a - b).abs() / dt >= DYNAMIC_RATE_PA_PER_S)
        });
        if !fast {
            continue;
        }
        out.push(DynamicWindow {
            log: h.log,
            window_s: (ticks[k0].t_s, ticks[k1].t_s),
            dt_s: dt,
            start_pa: h.pressures_pa,
            start_tip_m: h.tip_m,
            command_pa: ticks[k0..k1].iter().map(|t| t.command_pa).collect(),
            tip_m: ticks[k0 + 1..=k1].iter().map(|t| t.tip_m).collect(),
        });
    }
    out
}

struct DampingResiduals<'a> {
    /// The identified arm and actuator (the PCC plant of `[plant]` runs on them).
    params: &'a Params,
    windows: &'a [DynamicWindow],
    /// Which of alpha and beta are free (the others at the start).
    free: [bool; 2],
    /// The start values of alpha (1/s) and beta (s).
    start: [f64; 2],
}

impl DampingResiduals<'_> {
    /// (ln alpha/alpha0, ln beta/beta0) of the free coordinates `x`.
    fn full(&self, x: &[f64]) -> [f64; 2] {
        let mut out = [0.0; 2];
        let mut it = x.iter();
        for (o, f) in out.iter_mut().zip(self.free) {
            if f && let Some(v) = it.next() {
                *o = *v;
            }
        }
        out
    }

    /// alpha and beta of `x`, within [`DAMPING_RANGE`] (the plant's step stays stable: the
    /// residuals are flat beyond, and a bound reached is named as such, the parameter kept).
    fn values(&self, x: &[f64]) -> [f64; 2] {
        let f = self.full(x);
        let [(a0, a1), (b0, b1)] = DAMPING_RANGE;
        [
            (self.start[0] * f[0].exp()).clamp(a0, a1),
            (self.start[1] * f[1].exp()).clamp(b0, b1),
        ]
    }

    /// Whether alpha and beta of `x` lie at or beyond the bounds of [`DAMPING_RANGE`] (where
    /// [`Self::values`] clamps them and the residuals no longer depend on them).
    fn at_range_bound(&self, x: &[f64]) -> [bool; 2] {
        let f = self.full(x);
        std::array::from_fn(|k| {
            let (lo, hi) = DAMPING_RANGE[k];
            let v = self.start[k] * f[k].exp();
            !(v > lo && v < hi)
        })
    }

    fn plant_params(&self, x: &[f64]) -> Params {
        let [alpha, beta] = self.values(x);
        let mut p = self.params.clone();
        p.plant_config = None;
        p.plant.model = crate::config::PlantModel::Pcc;
        p.plant.damping_mass_rate_per_s = alpha;
        p.plant.damping_stiffness_time_s = beta;
        p
    }
}

/// The tip errors of the PCC plant of `p` replaying `windows` (the motion from each start:
/// `(tip_sim - tip_sim,0) - (tip - tip_0)`), mm; None if the plant cannot run them.
fn replay_errors(p: &Params, windows: &[DynamicWindow]) -> Option<Vec<f64>> {
    let mut out = Vec::new();
    for w in windows {
        let mut plant = crate::plant::start(p, &w.start_pa).ok()?;
        let tip0 = plant.state().tip_m;
        for (k, (cmd, tip)) in w.command_pa.iter().zip(&w.tip_m).enumerate() {
            let st = plant.step(cmd, w.dt_s).ok()?;
            if (k + 1) % DAMPING_RESIDUAL_EVERY == 0 {
                out.extend(
                    (0..3).map(|a| ((st.tip_m[a] - tip0[a]) - (tip[a] - w.start_tip_m[a])) * 1e3),
                );
            }
        }
    }
    out.iter().all(|v| v.is_finite()).then_some(out)
}

impl Residuals for DampingResiduals<'_> {
    /// Tip errors of the replayed dynamic segments, mm.
    fn residuals(&self, x: &[f64]) -> Option<Vec<f64>> {
        if !x.iter().all(|v| v.is_finite()) {
            return None;
        }
        replay_errors(&self.plant_params(x), self.windows)
    }

    fn step(&self, _i: usize) -> f64 {
        1e-3
    }
}

/// The damping fit.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DampingFit {
    /// The parameters ([`DAMPING_KEYS`]); one the segments do not determine is kept at the
    /// given configuration's value and marked not identified.
    pub params: Vec<Estimate>,
    /// The dynamic segments replayed.
    pub windows: Vec<DynamicWindow>,
    /// RMS of the tip motion errors over the segments: identified, given configuration, m.
    pub rms_m: (f64, f64),
    /// Why the parameters not identified were not (empty if both were).
    pub not_identifiable: Vec<String>,
}

/// Fits the PCC plant's damping alpha and beta (`[plant]`) to the dynamic segments of `runs`
/// ([`dynamic_windows`] after `holds`): each segment is replayed from rest at its hold on the
/// PCC plant of `params` (the identified statics, offsets and actuator: the recorded commands
/// pass through the identified lag and rate limit), and the tip's motion is compared with the
/// measured one. Alpha is fitted alone first (at the given beta), and both from there. A
/// parameter the segments do not determine (rank-deficient, a 95 % interval beyond a factor
/// 1.65 either way, or run to a bound of [`DAMPING_RANGE`]) is kept at `params`' value and
/// reported.
pub fn fit_damping(
    params: &Params,
    runs: &[(String, Vec<TickRecord>)],
    holds: &[Hold],
) -> Result<DampingFit> {
    let windows = dynamic_windows(runs, holds);
    let given = [
        params.plant.damping_mass_rate_per_s,
        params.plant.damping_stiffness_time_s,
    ];
    // A zero start cannot be scaled: start from a light damping instead.
    let given_start = [
        if given[0] > 0.0 { given[0] } else { 1.0 },
        if given[1] > 0.0 { given[1] } else { 1.0e-3 },
    ];
    let mut start = given_start;
    let mut free = [true; 2];
    let mut why = Vec::new();
    if windows.is_empty() {
        free = [false; 2];
        why.push(format!(
            "{}: no dynamic segment (a command changing faster than {} MPa/s after a settled hold) in these logs; run the steps and chirps of launch/scenarios/identify.toml",
            DAMPING_KEYS.join(", "),
            DYNAMIC_RATE_PA_PER_S * 1e-6
        ));
    } else {
        // The joint fit starts from alpha fitted alone at the given beta. Alpha's column of
        // the Jacobian is the strong one (the pendulum mode's decay: ~20 times beta's on the
        // full identify.toml), and the solver's first steps from a distant start follow the
        // column-scaled gradient, in which beta's weak column weighs as much as alpha's: from
        // the given pair that step carried beta past the range's ceiling (x 3.2 on the full
        // run's segment, steps only), where the clamped replay is flat in beta and beta read
        // as not determined. From alpha's own optimum the gradient in alpha is zero and the
        // first step is beta's Gauss-Newton step.
        let alone = DampingResiduals {
            params,
            windows: &windows,
            free: [true, false],
            start,
        };
        if let Ok(solved) = solve("damping", &alone, &[0.0])
            && !alone.at_range_bound(&solved.x)[0]
        {
            start[0] = alone.values(&solved.x)[0];
        }
    }
    let mut result: Option<(Vec<f64>, Vec<f64>)> = None;
    while free.contains(&true) {
        let res = DampingResiduals {
            params,
            windows: &windows,
            free,
            start,
        };
        let names: Vec<String> = (0..2)
            .filter(|&k| free[k])
            .map(|k| DAMPING_KEYS[k].to_string())
            .collect();
        let solved = solve("damping", &res, &vec![0.0; names.len()])?;
        let bound = res.at_range_bound(&solved.x);
        let checked = intervals(&solved, &names).and_then(|(ci, _)| {
            let vague: Vec<String> = names
                .iter()
                .zip(&ci)
                .filter(|(_, c)| c.is_nan() || **c >= DAMPING_UNDETERMINED_LN)
                .map(|(k, _)| k.clone())
                .collect();
            if vague.is_empty() { Ok(ci) } else { Err(vague) }
        });
        // A parameter at a bound of the range: the replay does not depend on it there, so
        // its interval says nothing; it is not determined either way.
        let checked = checked.and_then(|ci| {
            let out: Vec<String> = (0..2)
                .filter(|&k| free[k] && bound[k])
                .map(|k| DAMPING_KEYS[k].to_string())
                .collect();
            if out.is_empty() { Ok(ci) } else { Err(out) }
        });
        match checked {
            Ok(ci) => {
                result = Some((solved.x.clone(), ci));
                break;
            }
            Err(bad) => {
                let (at_bound, vague): (Vec<usize>, Vec<usize>) = (0..2)
                    .filter(|&k| free[k] && bad.iter().any(|b| b == DAMPING_KEYS[k]))
                    .partition(|&k| bound[k]);
                for &k in at_bound.iter().chain(&vague) {
                    free[k] = false;
                    // Kept at the given value: the others are fitted with it.
                    start[k] = given_start[k];
                }
                for &k in &at_bound {
                    let (lo, hi) = DAMPING_RANGE[k];
                    let upper = res.start[k] * res.full(&solved.x)[k].exp() >= hi;
                    let (unit, scale) = if k == 0 { ("1/s", 1.0) } else { ("ms", 1e3) };
                    why.push(format!(
                        "{}: the fit ran to the {} bound of its searched range ({}-{} {unit}; the PCC plant's step is not evaluated beyond): these segments ask for a value outside it (kept at the given value)",
                        DAMPING_KEYS[k],
                        if upper { "upper" } else { "lower" },
                        lo * scale,
                        hi * scale
                    ));
                }
                if !vague.is_empty() {
                    why.push(format!(
                        "{}: the dynamic segments do not determine it (kept at the given value)",
                        vague
                            .iter()
                            .map(|&k| DAMPING_KEYS[k])
                            .collect::<Vec<_>>()
                            .join(", ")
                    ));
                }
            }
        }
    }
    let res = DampingResiduals {
        params,
        windows: &windows,
        free,
        start,
    };
    let (x, ci) = result.unwrap_or_default();
    let v = res.values(&x);
    let mut it = ci.iter();
    let params_out: Vec<Estimate> = (0..2)
        .map(|k| {
            let c = if free[k] { it.next().copied() } else { None };
            Estimate {
                key: DAMPING_KEYS[k].to_string(),
                nominal: given[k],
                value: if free[k] { v[k] } else { given[k] },
                ci95: c.map_or(f64::NAN, |c| c * v[k]),
                identified: free[k],
            }
        })
        .collect();
    let rms = |e: Option<Vec<f64>>| {
        e.map_or(f64::NAN, |e| {
            (e.iter().map(|v| v * v).sum::<f64>() / e.len().max(1) as f64).sqrt() * 1e-3
        })
    };
    let mut identified = params.clone();
    identified.plant.damping_mass_rate_per_s = params_out[0].value;
    identified.plant.damping_stiffness_time_s = params_out[1].value;
    let fixed = DampingResiduals {
        params: &identified,
        windows: &windows,
        free: [false; 2],
        start: [params_out[0].value, params_out[1].value],
    };
    let nominal = DampingResiduals {
        params,
        windows: &windows,
        free: [false; 2],
        start: given,
    };
    let rms_m = if windows.is_empty() {
        (f64::NAN, f64::NAN)
    } else {
        (
            rms(fixed.residuals(&[])),
            rms(replay_errors(&nominal.plant_params(&[]), &windows)),
        )
    };
    Ok(DampingFit {
        params: params_out,
        windows,
        rms_m,
        not_identifiable: why,
    })
}

// ---------------------------------------------------------------------------------------------
// The whole identification.

/// The result of [`identify`].
#[derive(Debug, Clone, Serialize)]
pub struct Identification {
    /// The discretisation of the static fit.
    pub structure: ModelStructure,
    /// The given total mass, kg.
    pub mass_kg: f64,
    /// Holds that had not settled (skipped).
    pub unsettled_holds: usize,
    /// The static fit.
    pub statics: StaticFit,
    /// The actuator fit.
    pub actuator: ActuatorFit,
    /// The controller model's effective parameters (`[arm.controller_model]`), fitted after
    /// the statics on their chamber area and angles.
    pub controller_model: ControllerModelFit,
    /// The PCC plant's damping (`[plant]`), fitted on the dynamic segments after the statics
    /// and the actuator.
    pub damping: DampingFit,
    /// What this identification did not determine and kept from the given configuration.
    pub kept: Vec<String>,
    /// The identified parameters: the given configuration with the identified values.
    pub params: Params,
}

/// Identifies the arm from the ticks of its runs (`runs`: per log its name and ticks) on the
/// given configuration `base` with total mass `mass_kg`.
pub fn identify(
    base: &Params,
    mass_kg: f64,
    structure: ModelStructure,
    runs: &[(String, Vec<TickRecord>)],
) -> Result<Identification> {
    if !(mass_kg.is_finite() && mass_kg > 0.0) {
        return Err(IdentifyError::Input(format!(
            "--mass-kg {mass_kg}: give the arm's weighed mass, a finite number > 0 kg"
        )));
    }
    let mut base = base.clone();
    base.plant_config = None;
    base.arm.mass_kg = mass_kg;
    let mut holds = Vec::new();
    let mut unsettled = 0;
    let mut traces = Vec::new();
    for (i, (name, ticks)) in runs.iter().enumerate() {
        let (h, u) = find_holds(i, ticks);
        holds.extend(h);
        unsettled += u;
        traces.push(
            PressureTrace::of(ticks).map_err(|e| IdentifyError::Input(format!("{name}: {e}")))?,
        );
    }
    let names: Vec<String> = runs.iter().map(|(n, _)| n.clone()).collect();
    check_one_arm(&holds, &names)?;
    let statics = fit_statics(&base, structure, &holds)?;
    let actuator = fit_actuator(&base, &traces)?;
    let mut params = base.clone();
    let v = |fit: &[Estimate], k: usize| fit[k].value;
    params.arm.elastic_modulus_pa = v(&statics.params, 0);
    params.arm.solid_area_m2 = v(&statics.params, 1);
    params.arm.chamber_area_m2 = v(&statics.params, 2);
    for (j, b) in params.arm.chamber_angles_deg.iter_mut().enumerate() {
        *b = v(&statics.params, 3 + j);
    }
    params.actuator.lag_s = v(&actuator.params, 0);
    params.actuator.rate_limit_pa_per_s = v(&actuator.params, 1);
    params.actuator.hysteresis_pa = v(&actuator.params, 2);
    // The chambers' offsets: the controller adds them to its feedforward, and the simulated
    // arm of this file has them too.
    let offsets: Vec<f64> = statics.params[6..12].iter().map(|e| e.value).collect();
    let mut own = params.arm.controller_model.clone().unwrap_or_default();
    own.pressure_offsets_pa = Some(offsets.clone());
    params.arm.controller_model = Some(own);
    params.plant.pressure_offsets_pa = Some(offsets);
    // The controller reads no damping: a damping fit that fails keeps the given values and
    // says why, rather than refusing the whole identification.
    let damping = fit_damping(&params, runs, &holds).unwrap_or_else(|e| DampingFit {
        params: (0..2)
            .map(|k| {
                let v = [
                    params.plant.damping_mass_rate_per_s,
                    params.plant.damping_stiffness_time_s,
                ][k];
                Estimate {
                    key: DAMPING_KEYS[k].to_string(),
                    nominal: v,
                    value: v,
                    ci95: f64::NAN,
                    identified: false,
                }
            })
            .collect(),
        windows: Vec::new(),
        rms_m: (f64::NAN, f64::NAN),
        not_identifiable: vec![format!(
            "{}: the fit failed ({e}); kept at the given values",
            DAMPING_KEYS.join(", ")
        )],
    });
    params.plant.damping_mass_rate_per_s = damping.params[0].value;
    params.plant.damping_stiffness_time_s = damping.params[1].value;
    let controller_model = fit_controller_model(&params, &holds)?;
    let values = |from: usize| -> Vec<f64> {
        controller_model.params[from..from + params.arm.sections]
            .iter()
            .map(|e| e.value)
            .collect()
    };
    let sections = params.arm.sections;
    params.arm.controller_model = Some(crate::config::ControllerModelParams {
        elastic_modulus_pa: Some(values(0)),
        solid_area_m2: Some(values(sections)),
        mass_fractions: Some(values(2 * sections)),
        pressure_offsets_pa: params
            .arm
            .controller_model
            .as_ref()
            .and_then(|c| c.pressure_offsets_pa.clone()),
    });
    let mut kept: Vec<String> = actuator.not_identifiable.clone();
    kept.extend(
        controller_model
            .not_identifiable
            .iter()
            .map(|w| format!("{w} (the controller's model)")),
    );
    kept.extend(statics.not_identifiable.iter().cloned());
    kept.extend(damping.not_identifiable.iter().cloned());
    kept.extend(
        [
            "the plant's mass distribution (as [plant] lays it out; the total is --mass-kg; the controller's lumped split is fitted)",
            "plant.cosserat.damping_* (the rod's own damping: the fit is of the PCC plant's alpha and beta)",
            "arm.section_natural_length_m, arm.bending_inertia_m4, arm.chamber_radius_m (taken as given: the statics see E I and E A_s, so an error of I shows in the fitted E and A_s; one of the length as common offsets; one of r_d in A_d and the residuals)",
        ]
        .map(String::from),
    );
    Ok(Identification {
        structure,
        mass_kg,
        unsettled_holds: unsettled,
        statics,
        actuator,
        controller_model,
        damping,
        kept,
        params,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng as _;
    use rand_distr::{Distribution as _, Normal};

    /// A grid of pressure patterns about 150 kPa: common mode, one chamber up per section,
    /// two chambers up, both sections.
    fn patterns() -> Vec<[f64; 6]> {
        let mut out = vec![[50e3; 6], [300e3; 6]];
        for s in 0..2 {
            for j in 0..3 {
                let mut p = [150e3; 6];
                p[3 * s + j] = 350e3;
                out.push(p);
                let mut p = [150e3; 6];
                p[3 * s + j] = 300e3;
                p[3 * s + (j + 1) % 3] = 300e3;
                out.push(p);
            }
        }
        for j in 0..3 {
            let mut p = [150e3; 6];
            p[j] = 300e3;
            p[3 + j] = 300e3;
            out.push(p);
        }
        out
    }

    /// Holds of `arm` on `structure` at the patterns, with Gaussian tip noise `sigma_m`.
    fn synthetic(
        base: &Params,
        arm: &ArmParams,
        structure: ModelStructure,
        sigma_m: f64,
    ) -> Vec<Hold> {
        let pats = patterns();
        let proto: Vec<Hold> = pats
            .iter()
            .map(|p| Hold {
                log: 0,
                window_s: (0.0, 1.0),
                command_pa: *p,
                pressures_pa: *p,
                tip_m: [0.0; 3],
                tip_std_m: 0.0,
            })
            .collect();
        let tips = StaticModel::new(base, structure)
            .predict(arm, &proto)
            .expect("the true arm has equilibria");
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(17);
        let noise = Normal::new(0.0, sigma_m.max(1e-300)).expect("sigma");
        proto
            .into_iter()
            .zip(tips)
            .map(|(mut h, t)| {
                for (ha, ta) in h.tip_m.iter_mut().zip(t.iter()) {
                    *ha = ta
                        + if sigma_m > 0.0 {
                            noise.sample(&mut rng)
                        } else {
                            0.0
                        };
                }
                h
            })
            .collect()
    }

    fn true_arm(base: &Params) -> ArmParams {
        let mut arm = base.arm.clone();
        arm.elastic_modulus_pa *= 1.15;
        arm.solid_area_m2 *= 0.9;
        arm.chamber_area_m2 *= 0.92;
        arm.chamber_angles_deg = [93.0, 208.0, 334.0];
        arm
    }

    #[test]
    fn noiseless_statics_are_recovered_exactly() {
        let base = Params::default_arm();
        let arm = true_arm(&base);
        let holds = synthetic(&base, &arm, ModelStructure::Plant, 0.0);
        let fit = fit_statics(&base, ModelStructure::Plant, &holds).expect("fit");
        let truth = [
            arm.elastic_modulus_pa,
            arm.solid_area_m2,
            arm.chamber_area_m2,
            arm.chamber_angles_deg[0],
            arm.chamber_angles_deg[1],
            arm.chamber_angles_deg[2],
        ];
        for (e, t) in fit.params.iter().zip(truth) {
            assert!(
                ((e.value - t) / t).abs() < 1e-6,
                "{}: {} against the truth {t}",
                e.key,
                e.value
            );
        }
        assert!(fit.held_out.0.max_m < 1e-7, "{:?}", fit.held_out);
        // The nominal model misses by centimetres; the held-out holds are predicted.
        assert!(fit.held_out.1.max_m > 0.01, "{:?}", fit.held_out);
    }

    #[test]
    fn intervals_cover_the_truth_with_noise() {
        let base = Params::default_arm();
        let arm = true_arm(&base);
        let sigma = 0.5e-3;
        let holds = synthetic(&base, &arm, ModelStructure::Plant, sigma);
        let fit = fit_statics(&base, ModelStructure::Plant, &holds).expect("fit");
        let truth = [
            arm.elastic_modulus_pa,
            arm.solid_area_m2,
            arm.chamber_area_m2,
            arm.chamber_angles_deg[0],
            arm.chamber_angles_deg[1],
            arm.chamber_angles_deg[2],
        ];
        for (e, t) in fit.params.iter().zip(truth) {
            // 95 % intervals of six parameters: all six cover with probability ~0.74; the
            // seed is fixed, and a 1.5x widened interval must cover (it fails with a wrong
            // covariance scale, e.g. a missing s^2).
            assert!(
                (e.value - t).abs() <= 1.5 * e.ci95,
                "{}: {} +- {} does not cover the truth {t}",
                e.key,
                e.value,
                e.ci95
            );
            assert!(
                e.ci95 > 0.0 && e.ci95 < 0.1 * t.abs(),
                "{}: {}",
                e.key,
                e.ci95
            );
        }
        // The residuals are the noise: RMS |error| of 3 axes ~ sqrt(3) sigma.
        let rms = fit.fitted.0.rms_m;
        assert!(rms > 0.5 * sigma && rms < 3.0 * sigma, "fit rms {rms}");
    }

    /// The chambers' static offsets (the arm needs `delta_j` more pressure than the model in
    /// chamber j) of a known arm.
    const TRUE_OFFSETS: [f64; 6] = [8.0e3, -5.0e3, 3.0e3, -6.0e3, 4.0e3, 10.0e3];

    fn offset_arm(base: &Params) -> ArmParams {
        let mut arm = true_arm(base);
        arm.controller_model = Some(crate::config::ControllerModelParams {
            pressure_offsets_pa: Some(TRUE_OFFSETS.to_vec()),
            ..Default::default()
        });
        arm
    }

    /// Holds whose tips are those of an arm with offsets (the measured pressures are the
    /// commands; the arm bends as under `p - delta`): the statics fit recovers the offsets
    /// beside the physical parameters, exactly without noise; with 0.5 mm of tip noise the
    /// 95 % intervals cover the truth (1.5x widened, as above) and stay within 5 kPa, while the
    /// split of the common offset between the two sections (the least determined direction:
    /// only bent holds tell the sections' lengths apart) is no longer determined: it is kept
    /// at the given value and named, never a silent guess.
    #[test]
    fn chamber_offsets_are_recovered_with_the_statics() {
        let base = Params::default_arm();
        let arm = offset_arm(&base);
        let holds = synthetic(&base, &arm, ModelStructure::Plant, 0.0);
        let fit = fit_statics(&base, ModelStructure::Plant, &holds).expect("fit");
        assert_eq!(fit.params.len(), 12);
        for (e, t) in fit.params[6..].iter().zip(TRUE_OFFSETS) {
            assert!(e.identified, "{}", e.key);
            assert!(
                (e.value - t).abs() < 1.0,
                "{}: {} against {t}",
                e.key,
                e.value
            );
        }
        assert!(
            ((fit.params[0].value - arm.elastic_modulus_pa) / arm.elastic_modulus_pa).abs() < 1e-6
        );
        assert!(
            fit.not_identifiable.is_empty(),
            "{:?}",
            fit.not_identifiable
        );
        assert_eq!(fit.common_offsets.len(), 2);
        assert!(fit.common_offsets.iter().all(|c| c.identified));
        assert!((fit.common_offsets[0].value - 2.0e3).abs() < 1.0);
        assert!((fit.common_offsets[1].value - 8.0e3 / 3.0).abs() < 1.0);

        let noisy = synthetic(&base, &arm, ModelStructure::Plant, 0.5e-3);
        let fit = fit_statics(&base, ModelStructure::Plant, &noisy).expect("fit");
        for (e, t) in fit.params[6..].iter().zip(TRUE_OFFSETS) {
            assert!(
                (e.value - t).abs() <= 1.5 * e.ci95,
                "{}: {} +- {} does not cover {t}",
                e.key,
                e.value,
                e.ci95
            );
            // 0.5 mm of noise on each hold's mean tip (a camera's single frame; a hold
            // averages ~100 of them) leaves the offsets within a few kPa.
            assert!(e.ci95 > 0.0 && e.ci95 < 5.0e3, "{}: +- {}", e.key, e.ci95);
            eprintln!("{}: {:.0} +- {:.0} Pa", e.key, e.value, e.ci95);
        }
        assert!(
            fit.params[6..].iter().all(|e| e.identified),
            "{:?}",
            fit.params
        );
        let why = fit.not_identifiable.join("; ");
        assert!(
            why.contains(OFFSET_COORDS[1]) && !why.contains(OFFSET_COORDS[0]),
            "{why}"
        );
        for c in &fit.common_offsets {
            eprintln!("{}: {:.0} +- {:.0} Pa", c.key, c.value, c.ci95);
            assert!(!c.identified && c.ci95.is_finite(), "{c:?}");
        }
    }

    /// Ticks of a constant command held for `seconds` with the tip at rest.
    fn resting_ticks(seconds: f64, dt: f64) -> Vec<TickRecord> {
        (0..(seconds / dt) as usize)
            .map(|k| TickRecord {
                t_s: k as f64 * dt,
                desired_m: [0.0, 0.0, 0.56],
                tip_m: [0.0, 0.0, 0.56],
                estimate_m: [0.0, 0.0, 0.56],
                command_pa: [1.5e5; 6],
                feedforward_pa: [1.5e5; 6],
                chamber_pa: [1.5e5; 6],
                q_plant: vec![0.0; 12],
                saturated: false,
                contact: false,
                contact_force_n: [0.0; 3],
            })
            .collect()
    }

    /// Runs without a dynamic segment (holds only) cannot show the damping: alpha and beta are
    /// kept at the given values, marked not identified, and the reason names them.
    #[test]
    fn holds_alone_keep_the_damping_and_say_so() {
        let base = Params::default_arm();
        let ticks = resting_ticks(4.0, 0.01);
        let (holds, _) = find_holds(0, &ticks);
        assert_eq!(holds.len(), 1);
        let runs = vec![("rest.log".to_string(), ticks)];
        let fit = fit_damping(&base, &runs, &holds).expect("fit");
        assert!(fit.windows.is_empty());
        for (e, given) in fit.params.iter().zip([
            base.plant.damping_mass_rate_per_s,
            base.plant.damping_stiffness_time_s,
        ]) {
            assert!(!e.identified, "{}", e.key);
            assert_eq!(e.value, given, "{} kept", e.key);
        }
        let why = fit.not_identifiable.join("; ");
        assert!(
            why.contains("no dynamic segment") && DAMPING_KEYS.iter().all(|k| why.contains(k)),
            "{why}"
        );
    }

    /// The ticks of the PCC plant of `truth` (1 ms): 3 s at rest under 150 kPa (a settled
    /// hold), then a step of 0.1 MPa of each of the first `chambers` chambers, 1 s up and 1 s
    /// back (steps only: no chirp). Tick k records command k and the state it follows from.
    fn step_run(truth: &Params, chambers: usize) -> Vec<TickRecord> {
        let dt = 1e-3;
        let mut commands: Vec<[f64; 6]> = std::iter::repeat_n([1.5e5; 6], 3000).collect();
        for j in 0..chambers {
            let mut p = [1.5e5; 6];
            p[j] += 1e5;
            commands.extend(std::iter::repeat_n(p, 1000));
            commands.extend(std::iter::repeat_n([1.5e5; 6], 1000));
        }
        let mut plant = crate::plant::start(truth, &[1.5e5; 6]).expect("the plant starts");
        let tick = |k: usize, st: &crate::plant::PlantState| TickRecord {
            t_s: k as f64 * dt,
            desired_m: [0.0, 0.0, 0.56],
            tip_m: st.tip_m.into(),
            estimate_m: st.tip_m.into(),
            command_pa: commands[k],
            feedforward_pa: commands[k],
            chamber_pa: std::array::from_fn(|j| st.chamber_pa[j]),
            q_plant: st.q.iter().copied().collect(),
            saturated: false,
            contact: false,
            contact_force_n: [0.0; 3],
        };
        let mut ticks = vec![tick(0, &plant.state())];
        for k in 1..commands.len() {
            let st = plant.step(&commands[k - 1], dt).expect("the plant steps");
            ticks.push(tick(k, &st));
        }
        ticks
    }

    /// A dynamic segment of steps alone (as the full identify.toml's: no chirp in its 12 s)
    /// through 45 ms valves determines both alpha and beta: from the given 5 1/s and 6 ms, the
    /// true 7.5 1/s and 4.5 ms are recovered (noiseless: within 0.1 %). Started from the given
    /// pair, the solver's first joint step carried beta past [`DAMPING_RANGE`]'s ceiling, where
    /// the clamped replay no longer depends on it, and beta was kept as not determined.
    #[test]
    fn steps_alone_determine_alpha_and_beta() {
        let mut given = Params::default_arm();
        given.actuator.lag_s = 0.045;
        let mut truth = given.clone();
        truth.plant.damping_mass_rate_per_s = 7.5;
        truth.plant.damping_stiffness_time_s = 0.0045;
        let ticks = step_run(&truth, 3);
        let (holds, _) = find_holds(0, &ticks);
        assert_eq!(holds.len(), 1, "{holds:?}");
        let runs = vec![("steps.log".to_string(), ticks)];
        let fit = fit_damping(&given, &runs, &holds).expect("fit");
        assert_eq!(fit.windows.len(), 1);
        assert!(
            fit.not_identifiable.is_empty(),
            "{:?}",
            fit.not_identifiable
        );
        for (e, t) in fit.params.iter().zip([7.5, 0.0045]) {
            assert!(e.identified, "{e:?}");
            assert!((e.value - t).abs() < 1e-3 * t, "{e:?} against {t}");
        }
        assert!(fit.rms_m.0 < 1e-6 && fit.rms_m.1 > 1e-3, "{:?}", fit.rms_m);
    }

    #[test]
    fn equal_pressures_alone_leave_the_chamber_angles_unidentifiable() {
        let base = Params::default_arm();
        let mut holds = Vec::new();
        for (i, p) in [50e3, 100e3, 150e3, 200e3, 250e3, 300e3, 350e3]
            .iter()
            .enumerate()
        {
            let mut h = synthetic(&base, &base.arm, ModelStructure::Plant, 0.0)[0].clone();
            h.command_pa = [*p; 6];
            h.pressures_pa = [*p; 6];
            h.window_s = (i as f64, i as f64 + 1.0);
            holds.push(h);
        }
        let tips = StaticModel::new(&base, ModelStructure::Plant)
            .predict(&base.arm, &holds)
            .expect("tips");
        for (h, t) in holds.iter_mut().zip(tips) {
            h.tip_m = t.into();
        }
        match fit_statics(&base, ModelStructure::Plant, &holds) {
            Err(IdentifyError::NotIdentifiable { params, .. }) => {
                assert!(
                    params.iter().any(|p| p.contains("chamber_angles")),
                    "{params:?}"
                );
            }
            other => panic!("expected not identifiable, got {other:?}"),
        }
    }

    fn controller_truth(base: &Params) -> ArmParams {
        let mut arm = base.arm.clone();
        arm.controller_model = Some(crate::config::ControllerModelParams {
            elastic_modulus_pa: Some(vec![0.55e6, 0.68e6]),
            solid_area_m2: Some(vec![4.3e-4, 3.7e-4]),
            mass_fractions: Some(vec![0.8, 0.2]),
            pressure_offsets_pa: None,
        });
        arm
    }

    /// The controller model's effective parameters (per-section moduli and solid areas, the
    /// mass split) of a known controller model are recovered from its settled tips, with the
    /// total mass given, and its held-out tips are then predicted; the model of the physical
    /// values alone misses them by centimetres.
    #[test]
    fn controller_model_parameters_are_recovered_from_a_known_model() {
        let base = Params::default_arm();
        let truth_arm = controller_truth(&base);
        let holds = synthetic(&base, &truth_arm, ModelStructure::Controller, 0.0);
        let fit = fit_controller_model(&base, &holds).expect("fit");
        let truth = [0.55e6, 0.68e6, 4.3e-4, 3.7e-4, 0.8, 0.2];
        assert_eq!(fit.params.len(), truth.len());
        for (e, t) in fit.params.iter().zip(truth) {
            assert!(e.identified, "{}", e.key);
            assert!(
                ((e.value - t) / t).abs() < 1e-6,
                "{}: {} against the truth {t}",
                e.key,
                e.value
            );
            assert!(e.ci95.is_finite(), "{}: {}", e.key, e.ci95);
        }
        assert!(
            fit.not_identifiable.is_empty(),
            "{:?}",
            fit.not_identifiable
        );
        assert!(fit.held_out.0.max_m < 1e-7, "{:?}", fit.held_out);
        assert!(fit.held_out.1.max_m > 0.01, "{:?}", fit.held_out);
    }

    /// With noise on the tips, the 95 % intervals of the new parameters cover the truth (a
    /// 1.5x widened interval, as for the physical fit) and are not vacuous.
    #[test]
    fn controller_model_intervals_cover_the_truth_with_noise() {
        let base = Params::default_arm();
        let truth_arm = controller_truth(&base);
        let holds = synthetic(&base, &truth_arm, ModelStructure::Controller, 0.5e-3);
        let fit = fit_controller_model(&base, &holds).expect("fit");
        let truth = [0.55e6, 0.68e6, 4.3e-4, 3.7e-4, 0.8, 0.2];
        for (e, t) in fit.params.iter().zip(truth) {
            assert!(
                (e.value - t).abs() <= 1.5 * e.ci95,
                "{}: {} +- {} does not cover the truth {t}",
                e.key,
                e.value,
                e.ci95
            );
            assert!(e.ci95 > 0.0 && e.ci95 < 0.2 * t, "{}: {}", e.key, e.ci95);
        }
    }

    /// Holds that never bend the arm (equal pressures) cannot separate the bending stiffness
    /// of a section from the mass split: the fit keeps what they do not determine at the start
    /// and says so, never a silent guess.
    #[test]
    fn equal_pressures_leave_controller_parameters_not_identified_and_named() {
        let base = Params::default_arm();
        let truth_arm = controller_truth(&base);
        let mut holds = Vec::new();
        for (i, p) in [50e3, 100e3, 150e3, 200e3, 250e3, 300e3, 350e3]
            .iter()
            .enumerate()
        {
            let mut h = synthetic(&base, &base.arm, ModelStructure::Controller, 0.0)[0].clone();
            h.command_pa = [*p; 6];
            h.pressures_pa = [*p; 6];
            h.window_s = (i as f64, i as f64 + 1.0);
            holds.push(h);
        }
        let tips = StaticModel::new(&base, ModelStructure::Controller)
            .predict(&truth_arm, &holds)
            .expect("tips");
        for (h, t) in holds.iter_mut().zip(tips) {
            h.tip_m = t.into();
        }
        let fit = fit_controller_model(&base, &holds).expect("fit");
        assert!(!fit.not_identifiable.is_empty(), "{fit:?}");
        let kept: Vec<&Estimate> = fit.params.iter().filter(|e| !e.identified).collect();
        assert!(
            kept.iter().any(|e| e.key.contains("elastic_modulus_pa")),
            "{:?}",
            fit.params
        );
        for e in kept {
            assert_eq!(e.value, e.nominal, "{} kept at its start", e.key);
            assert!(
                fit.not_identifiable.iter().any(|w| w.contains(&e.key)),
                "{} not named in {:?}",
                e.key,
                fit.not_identifiable
            );
        }
    }

    /// `[arm.controller_model]` at its neutral values (what the `[arm]` keys give) leaves the
    /// controller's commands of a closed-loop run bit for bit as without it; other values
    /// change them (the keys reach the controller), and the plants never read them.
    #[test]
    fn neutral_controller_model_table_changes_no_command() {
        use crate::config::DEFAULT_ARM_TOML;
        use crate::scenario::Scenario;
        use crate::sim::{Sensing, default_spec, run};
        let with = |table: &str| {
            Params::from_toml_str(
                &format!("{DEFAULT_ARM_TOML}\n[arm.controller_model]\n{table}\n"),
                std::path::Path::new("t.toml"),
            )
            .expect("the file loads")
        };
        let neutral = with(
            "elastic_modulus_pa = [0.6e6, 0.6e6]\nsolid_area_m2 = [3.93e-4, 3.93e-4]\nmass_fractions = [0.5, 0.5]",
        );
        let other = with("mass_fractions = [0.6, 0.4]");
        let zero_offsets = with("pressure_offsets_pa = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]");
        let offsets = with("pressure_offsets_pa = [5.0e3, 0.0, 0.0, 0.0, 0.0, -5.0e3]");
        let sc = Scenario::load_named("reach").expect("scenario");
        let ticks = |p: &Params| {
            let mut spec = default_spec(sc.clone(), Sensing::Ideal, "default");
            spec.params = p.clone();
            run(&spec).expect("run").ticks
        };
        let plain = ticks(&Params::default_arm());
        assert!(plain == ticks(&neutral), "a neutral table changed the run");
        assert!(
            plain != ticks(&other),
            "the mass split did not reach the controller"
        );
        assert!(
            plain == ticks(&zero_offsets),
            "zero offsets changed the run"
        );
        // Offsets reach the feedforward's pressures, chamber by chamber.
        let shifted = ticks(&offsets);
        let (a, b) = (&plain[plain.len() / 2], &shifted[plain.len() / 2]);
        assert!(
            (b.feedforward_pa[0] - a.feedforward_pa[0] - 5.0e3).abs() < 1e-6,
            "{a:?} {b:?}"
        );
        assert!(
            (b.feedforward_pa[5] - a.feedforward_pa[5] + 5.0e3).abs() < 1e-6,
            "{a:?} {b:?}"
        );
        let plant = |p: &Params| {
            let m = ArmModel::plant(&p.arm, &p.plant);
            (
                m.axial_stiffness_n_per_m,
                m.bending_stiffness_n_m_per_rad,
                m.mass_points
                    .iter()
                    .map(|(b, m)| (b.segment, b.fraction, *m))
                    .collect::<Vec<_>>(),
            )
        };
        assert_eq!(plant(&Params::default_arm()), plant(&other));
        // The plants read their own `[plant] pressure_offsets_pa`, never the controller's.
        let start = |p: &Params| {
            crate::plant::start(p, &[1.5e5; 6])
                .expect("plant")
                .state()
                .tip_m
        };
        assert_eq!(start(&Params::default_arm()), start(&offsets));
    }

    /// The commands of an actuator test at 1 ms ticks: from 150 kPa, steps of `small_pa` of
    /// each chamber up and back, then, if `large_pa > 0`, common-mode steps of `large_pa` of
    /// each section up and back; 0.4 s each.
    fn step_commands(small_pa: f64, large_pa: f64) -> Vec<[f64; 6]> {
        let hold = |p: [f64; 6]| std::iter::repeat_n(p, 400);
        let mut out: Vec<[f64; 6]> = hold([150e3; 6]).collect();
        for j in 0..6 {
            let mut p = [150e3; 6];
            p[j] += small_pa;
            out.extend(hold(p).chain(hold([150e3; 6])));
        }
        if large_pa > 0.0 {
            for section in 0..2 {
                let mut p = [150e3; 6];
                for pj in &mut p[3 * section..3 * section + 3] {
                    *pj += large_pa;
                }
                out.extend(hold(p).chain(hold([150e3; 6])));
            }
        }
        out
    }

    /// The chamber pressures of the actuator `truth` under `commands` (1 ms ticks), with
    /// Gaussian noise `sigma_pa`.
    fn actuator_trace(
        base: &Params,
        truth: &crate::config::ActuatorParams,
        commands: Vec<[f64; 6]>,
        sigma_pa: f64,
    ) -> PressureTrace {
        let dt = 1e-3;
        let mut act = Actuator::new(truth, base.arm.p_min_pa, base.arm.p_max_pa, commands[0]);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(17);
        let noise = Normal::new(0.0, sigma_pa.max(1e-300)).expect("sigma");
        let mut chamber = vec![act.pressures()];
        for c in &commands[..commands.len() - 1] {
            chamber.push(act.step(*c, dt));
        }
        for p in chamber.iter_mut().skip(1) {
            for pj in p.iter_mut() {
                *pj += if sigma_pa > 0.0 {
                    noise.sample(&mut rng)
                } else {
                    0.0
                };
            }
        }
        PressureTrace {
            dt_s: dt,
            command_pa: commands,
            chamber_pa: chamber,
        }
    }

    fn valves(
        lag_s: f64,
        rate_limit_pa_per_s: f64,
        hysteresis_pa: f64,
    ) -> crate::config::ActuatorParams {
        crate::config::ActuatorParams {
            lag_s,
            rate_limit_pa_per_s,
            hysteresis_pa,
        }
    }

    /// Small steps (0.1 MPa: the lag's slope 2.5 MPa/s) and common-mode steps of 0.5 MPa
    /// (12.5 MPa/s, beyond a 6 MPa/s limit) tell the lag and the rate limit apart: both
    /// recovered from the given 30 ms and 10 MPa/s, the hysteresis too, and the two estimates
    /// nearly uncorrelated.
    #[test]
    fn large_and_small_steps_separate_the_lag_and_the_rate_limit() {
        let base = Params::default_arm();
        let truth = valves(0.04, 6.0e6, 3.0e3);
        let trace = actuator_trace(&base, &truth, step_commands(1e5, 5e5), 0.0);
        let fit = fit_actuator(&base, &[trace]).expect("fit");
        for (e, t) in fit.params.iter().zip([0.04, 6.0e6, 3.0e3]) {
            assert!(e.identified, "{e:?}");
            assert!((e.value - t).abs() <= 1e-3 * t, "{e:?} against {t}");
        }
        assert!(
            fit.not_identifiable.is_empty(),
            "{:?}",
            fit.not_identifiable
        );
        // Each large step's chambers at the limit for (0.5 MPa - r tau) / r = 43 ms, both ways,
        // three chambers, two sections.
        let expected = 4.0 * 3.0 * (5e5 - 6.0e6 * 0.04) / 6.0e6;
        assert!(
            (fit.rate_limited_s - expected).abs() < 0.1 * expected,
            "{} s at the limit, expected {expected}",
            fit.rate_limited_s
        );
        assert!(fit.lag_rate_correlation.abs() < 0.9, "{fit:?}");
        assert!(fit.lag_slope_max_pa_per_s > 1.2e7, "{fit:?}");
    }

    /// With chamber noise of 1 kPa the 95 % intervals of the lag and the rate limit cover the
    /// truth and are narrow (a few percent).
    #[test]
    fn actuator_intervals_cover_the_truth_with_noise() {
        let base = Params::default_arm();
        let truth = valves(0.04, 6.0e6, 3.0e3);
        let trace = actuator_trace(&base, &truth, step_commands(1e5, 5e5), 1e3);
        let fit = fit_actuator(&base, &[trace]).expect("fit");
        for (e, t) in fit.params.iter().zip([0.04, 6.0e6]) {
            assert!(e.identified, "{e:?}");
            assert!(
                (e.value - t).abs() <= e.ci95 && e.ci95 < 0.05 * t,
                "{e:?} against {t}"
            );
        }
    }

    /// Steps of 0.1 MPa alone never reach a 6 MPa/s limit (the lag's slope: 2.5 MPa/s): the
    /// rate limit is kept at the given 10 MPa/s (consistent with the runs), marked not
    /// identified and named with the chambers' fastest slope; the lag is still recovered.
    #[test]
    fn a_rate_limit_the_steps_never_reach_is_kept_and_named() {
        let base = Params::default_arm();
        let truth = valves(0.04, 6.0e6, 3.0e3);
        let trace = actuator_trace(&base, &truth, step_commands(1e5, 0.0), 0.0);
        let fit = fit_actuator(&base, &[trace]).expect("fit");
        let [lag, rate, _] = &fit.params[..] else {
            panic!("three parameters: {fit:?}");
        };
        assert!(
            lag.identified && (lag.value - 0.04).abs() < 1e-3 * 0.04,
            "{lag:?}"
        );
        assert!(!rate.identified && rate.ci95.is_nan(), "{rate:?}");
        assert_eq!(rate.value, base.actuator.rate_limit_pa_per_s);
        let why = fit.not_identifiable.join("; ");
        assert!(
            why.contains(ACTUATOR_KEYS[1]) && why.contains("not reached") && why.contains("2.4"),
            "{why}"
        );
        assert!(fit.lag_rate_correlation.is_nan());
    }

    /// Valves faster than the given 10 MPa/s (40 MPa/s) under steps that ask for at most
    /// 0.5 MPa / 30 ms: the runs refute the given limit but do not reach the true one; the
    /// limit is raised to the chambers' fastest slope (a lower bound, named) and the lag,
    /// fitted again with it, is recovered (with the given 10 MPa/s kept, the clipped steps
    /// would bias it).
    #[test]
    fn a_rate_limit_faster_than_the_given_one_is_raised_to_its_lower_bound() {
        let base = Params::default_arm();
        let truth = valves(0.03, 4.0e7, 5.0e3);
        let traces = [actuator_trace(&base, &truth, step_commands(1e5, 5e5), 0.0)];
        let fit = fit_actuator(&base, &traces).expect("fit");
        let [lag, rate, _] = &fit.params[..] else {
            panic!("three parameters: {fit:?}");
        };
        assert!(
            lag.identified && (lag.value - 0.03).abs() < 1e-3 * 0.03,
            "{lag:?}"
        );
        // With the given 10 MPa/s kept instead, the lag absorbs the clipped slopes (26 ms).
        let kept = ActuatorResiduals {
            start: base.actuator.clone(),
            limits: (base.arm.p_min_pa, base.arm.p_max_pa),
            traces: &traces,
            free: [true, false, true],
        };
        let solved = solve("actuator", &kept, &[0.0, 0.5]).expect("fit");
        let biased = kept.params_of(&solved.x).lag_s;
        assert!((biased - 0.03).abs() > 0.02 * 0.03, "{biased}");
        // The first tick of a 0.5 MPa step from a chamber left by the play band's 5 kPa
        // above the base: 0.495 MPa (1 - exp(-1/30)) / 1 ms = 16.2 MPa/s.
        let bound = 4.95e5 * (1.0 - (-1.0_f64 / 30.0).exp()) / 1e-3;
        assert!(!rate.identified, "{rate:?}");
        assert!(
            (rate.value - bound).abs() < 0.01 * bound,
            "{rate:?} against {bound}"
        );
        let why = fit.not_identifiable.join("; ");
        assert!(why.contains("lower bound") && why.contains("16.2"), "{why}");
    }
}
