//! Scenario files: everything that defines one run (shared/docs/scenarios.md).
//!
//! A scenario is a TOML file (`launch/scenarios/<name>.toml`, format in `docs/scenarios.md`):
//! the desired tip trajectory, the obstacles, an optional disturbance force, the controller
//! mode, optional whole-table overrides of the camera and actuator parameters, the settled
//! window of the error metrics and the errors the paper reports for the run. It is read with
//! `deny_unknown_fields` and validated once; a bad value is a [`ConfigError`] that names the file,
//! the key and the allowed range. Defaults are resolved at load time, so a [`Scenario`] holds
//! concrete values only. SI units; positions in the base frame {0} (z down along gravity).

use std::path::{Path, PathBuf};

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use crate::config::{
    ActuatorParams, CameraParams, ConfigError, Params, RangeError, RangeResult, Validator,
    parse_toml,
};
use crate::goal::ExternalSpec;
use crate::model::arm::ArmModel;
use crate::model::obstacle::{Obstacle, ObstacleError};
use crate::model::statics::InverseStatics;
use crate::plant::{Disturbance as PlantDisturbance, Plant, PlantError};
use crate::trajectory::{Segment, Trajectory, TrajectoryError, TrajectorySpec};

/// Closed-loop hold at the start point before the trajectory starts, s: every run of a
/// scenario begins with it (re-exported as `sim::PREROLL_S`).
pub const PREROLL_S: f64 = 3.0;

/// Errors of loading a scenario.
#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    /// The file cannot be read or parsed, or a value is out of range.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// A waypoint of the trajectory is not a reachable equilibrium of the arm
    /// ([`Scenario::check_reachable`]).
    #[error("{path}: `{key}` = [{}, {}, {}] m is unreachable: {why}", target[0], target[1], target[2])]
    Unreachable {
        /// The scenario file.
        path: PathBuf,
        /// The waypoint's key, e.g. `trajectory.segments[1].to_m`.
        key: String,
        /// The waypoint, base frame, m.
        target: [f64; 3],
        /// Why, in words, with what the feedforward found nearest.
        why: String,
    },
    /// [`Scenario::load_named`] was given a name that is not compiled in.
    #[error("no scenario named `{name}`; the compiled-in scenarios are: {known}")]
    UnknownName {
        /// The name asked for.
        name: String,
        /// The known names, comma-separated.
        known: String,
    },
}

/// Result alias of this module.
pub type Result<T> = std::result::Result<T, ScenarioError>;

/// Directory of the scenario files, relative to the repository root (used in error messages of
/// the compiled-in files).
pub const SCENARIO_DIR: &str = "launch/scenarios";

/// The compiled-in scenarios (the paper's eight runs, `launch/scenarios/`, then the external
/// run that takes goals from clients), by name and text.
const COMPILED_IN: [(&str, &str); 9] = [
    (
        "reach-ff",
        include_str!("../../../launch/scenarios/reach-ff.toml"),
    ),
    (
        "reach",
        include_str!("../../../launch/scenarios/reach.toml"),
    ),
    (
        "reach-disturbed",
        include_str!("../../../launch/scenarios/reach-disturbed.toml"),
    ),
    (
        "circle",
        include_str!("../../../launch/scenarios/circle.toml"),
    ),
    (
        "track",
        include_str!("../../../launch/scenarios/track.toml"),
    ),
    (
        "swing",
        include_str!("../../../launch/scenarios/swing.toml"),
    ),
    (
        "collide",
        include_str!("../../../launch/scenarios/collide.toml"),
    ),
    (
        "collide-aware",
        include_str!("../../../launch/scenarios/collide-aware.toml"),
    ),
    (
        "external",
        include_str!("../../../launch/scenarios/external.toml"),
    ),
];

/// Names of the compiled-in scenarios, in the order of shared/docs/scenarios.md.
pub const SCENARIO_NAMES: [&str; 8] = [
    "reach-ff",
    "reach",
    "reach-disturbed",
    "circle",
    "track",
    "swing",
    "collide",
    "collide-aware",
];

/// Parses a `--duration` flag: a finite number of seconds > 0 (a run of no length has nothing
/// to control or score).
pub fn parse_duration_s(text: &str) -> std::result::Result<f64, String> {
    match text.trim().parse::<f64>() {
        Ok(d) if d.is_finite() && d > 0.0 => Ok(d),
        _ => Err(format!(
            "`{text}` is not a duration: give a finite number of seconds > 0 (e.g. 2.5)"
        )),
    }
}

/// Length of the default settled window when the run does not end in a hold, s.
pub const DEFAULT_SETTLED_WINDOW_S: f64 = 1.0;

/// An external force on the arm (paper Fig. 8; shared/docs/model.md, section 2.10), switched on at
/// `start_s` and off at `end_s`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Disturbance {
    /// The force, base frame, N (constant while active).
    pub force_n: Vector3<f64>,
    /// Time it switches on, s (in [0, duration_s)).
    pub start_s: f64,
    /// Time it switches off, s (> start_s); `None`: on until the end of the run.
    #[serde(default)]
    pub end_s: Option<f64>,
    /// Where it acts: the fraction of the backbone's total arc length from the base, in [0, 1]
    /// (default 0.5, the arc-length midpoint).
    #[serde(default = "Disturbance::default_arc_fraction")]
    pub arc_fraction: f64,
}

impl Disturbance {
    fn default_arc_fraction() -> f64 {
        0.5
    }

    /// Whether the force acts at time `t` (s): `start_s <= t < end_s`.
    pub fn is_active(&self, t: f64) -> bool {
        t >= self.start_s && self.end_s.is_none_or(|end| t < end)
    }

    /// The force at time `t` (s), N: `force_n` while active, zero otherwise.
    pub fn force_at(&self, t: f64) -> Vector3<f64> {
        if self.is_active(t) {
            self.force_n
        } else {
            Vector3::zeros()
        }
    }
}

/// Which controller runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ControllerMode {
    /// The feedforward pressures alone, no feedback (paper Fig. 6).
    FeedforwardOnly,
    /// The feedforward plus the sliding mode feedback (paper Fig. 5;
    /// shared/docs/model.md, section 2.8).
    Smc,
}

/// Which feedforward computes the holding pressures.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FeedforwardKind {
    /// The static feedforward p_ff = f_gp(f_xg(X_d)), blind to obstacles (shared/docs/model.md,
    /// section 2.4).
    #[default]
    Static,
    /// The contact-aware feedforward of shared/docs/model.md, section 2.5 (paper 2.2).
    ContactAware,
}

/// The `[controller]` table.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControllerSpec {
    /// Feedforward alone or with the sliding mode feedback.
    pub mode: ControllerMode,
    /// Which feedforward (default `static`).
    #[serde(default)]
    pub feedforward: FeedforwardKind,
}

/// Mean and peak absolute error of one tip coordinate over a run, m.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AxisError {
    /// Mean of |measured - desired|, m (> 0).
    pub mean_abs: f64,
    /// Peak of |measured - desired|, m (>= mean_abs).
    pub peak_abs: f64,
}

/// Where the paper's numbers come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PaperCondition {
    /// The paper's simulation (its own model as the plant, no camera).
    Sim,
    /// The paper's experiment on the rig (camera-tracked).
    Rig,
}

/// The errors the paper reports for this run (for its `paper_figure`), m.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PaperReference {
    /// Error of the x coordinate.
    pub x: AxisError,
    /// Error of the z coordinate.
    pub z: AxisError,
    /// Simulation or rig.
    pub condition: PaperCondition,
}

/// Number of chambers an open-loop pattern holds (3 per section, 2 sections).
pub const OPEN_LOOP_CHAMBERS: usize = 6;

/// One segment of an open-loop pressure schedule ([`OpenLoop`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum PressureSegment {
    /// A linear ramp from the previous pattern to `pressures_pa` over `ramp_s`, then a hold
    /// there to the end of `duration_s` (which includes the ramp). A settled hold of the
    /// statics, or with a short ramp a step of the dynamics.
    Hold {
        /// The six chamber pressures, Pa, in `[p_min_pa, p_max_pa]` of the arm.
        pressures_pa: [f64; OPEN_LOOP_CHAMBERS],
        /// Length of the ramp, s (>= 0, <= duration_s).
        ramp_s: f64,
        /// Length of the segment, ramp included, s (> 0).
        duration_s: f64,
    },
    /// A linear chirp about the previous pattern: chamber j gets
    /// `amplitude_pa[j] * w(t) * sin(2 pi (f0 t + (f1 - f0) t^2 / (2 T)))`, with `w` a taper
    /// that rises from 0 over the first and falls to 0 over the last `taper_s` (so the segment
    /// starts and ends at the previous pattern). Chamber groups that take no part have amplitude 0.
    Chirp {
        /// Amplitude per chamber, Pa (>= 0; the pattern +- amplitude within the arm's limits).
        amplitude_pa: [f64; OPEN_LOOP_CHAMBERS],
        /// Start frequency, Hz (> 0).
        f0_hz: f64,
        /// End frequency, Hz (> 0).
        f1_hz: f64,
        /// Length T of the segment, s (> 2 taper_s).
        duration_s: f64,
        /// Length of the taper at each end, s (>= 0).
        taper_s: f64,
    },
}

impl PressureSegment {
    fn duration_s(&self) -> f64 {
        match self {
            PressureSegment::Hold { duration_s, .. }
            | PressureSegment::Chirp { duration_s, .. } => *duration_s,
        }
    }
}

/// An open-loop pressure schedule (the `[open_loop]` table, shared/docs/scenarios.md): the
/// chamber pressures are commanded directly, no feedback and no static feedforward (an
/// excitation run for `softarm identify`). It starts from the start point's feedforward
/// pressures (where the plant rests at t = 0) and holds the last pattern after its end. Only with
/// `controller.mode = "feedforward_only"`: the feedforward node publishes these pressures as the
/// setpoint's `p_ff` and the controller passes them on (allocated within the limits), so the
/// simulator and the launcher run it alike.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OpenLoop {
    /// The segments, in order.
    pub segments: Vec<PressureSegment>,
}

impl OpenLoop {
    /// Total length of the schedule, s.
    pub fn duration_s(&self) -> f64 {
        self.segments.iter().map(PressureSegment::duration_s).sum()
    }

    /// The pressures at run time `t_s` (s) for a schedule that starts at `start_pa`, Pa.
    pub fn pressures_at(
        &self,
        t_s: f64,
        start_pa: &[f64; OPEN_LOOP_CHAMBERS],
    ) -> [f64; OPEN_LOOP_CHAMBERS] {
        let mut base = *start_pa;
        let mut t0 = 0.0;
        for seg in &self.segments {
            let d = seg.duration_s();
            let local = t_s - t0;
            match seg {
                PressureSegment::Hold {
                    pressures_pa,
                    ramp_s,
                    ..
                } => {
                    if local < d {
                        if local <= 0.0 {
                            return base;
                        }
                        let f = if *ramp_s > 0.0 {
                            (local / ramp_s).min(1.0)
                        } else {
                            1.0
                        };
                        let mut out = base;
                        for (o, p) in out.iter_mut().zip(pressures_pa) {
                            *o += (p - *o) * f;
                        }
                        return out;
                    }
                    base = *pressures_pa;
                }
                PressureSegment::Chirp {
                    amplitude_pa,
                    f0_hz,
                    f1_hz,
                    taper_s,
                    ..
                } => {
                    if local < d {
                        if local <= 0.0 {
                            return base;
                        }
                        let w = if *taper_s > 0.0 {
                            (local / taper_s).min((d - local) / taper_s).clamp(0.0, 1.0)
                        } else {
                            1.0
                        };
                        let phase = std::f64::consts::TAU
                            * (f0_hz * local + (f1_hz - f0_hz) * local * local / (2.0 * d));
                        let s = w * phase.sin();
                        let mut out = base;
                        for (o, a) in out.iter_mut().zip(amplitude_pa) {
                            *o += a * s;
                        }
                        return out;
                    }
                }
            }
            t0 += d;
        }
        base
    }

    /// Validates the schedule against the pressure limits `[p_min, p_max]` of the arm (`v`
    /// names the file and the `open_loop` table).
    fn validate(&self, v: &Validator, p_min: f64, p_max: f64) -> RangeResult<()> {
        v.require(
            "segments",
            !self.segments.is_empty(),
            "[]",
            "at least one segment",
        )?;
        let in_limits = |p: &f64| p.is_finite() && *p >= p_min && *p <= p_max;
        let mut base: Option<[f64; OPEN_LOOP_CHAMBERS]> = None;
        for (i, seg) in self.segments.iter().enumerate() {
            let key = |k: &str| format!("segments[{i}].{k}");
            match seg {
                PressureSegment::Hold {
                    pressures_pa,
                    ramp_s,
                    duration_s,
                } => {
                    v.require(
                        &key("pressures_pa"),
                        pressures_pa.iter().all(in_limits),
                        format!("{pressures_pa:?}"),
                        &format!("six pressures in [{p_min}, {p_max}] Pa"),
                    )?;
                    v.positive(&key("duration_s"), *duration_s)?;
                    v.within(&key("ramp_s"), *ramp_s, 0.0, *duration_s)?;
                    base = Some(*pressures_pa);
                }
                PressureSegment::Chirp {
                    amplitude_pa,
                    f0_hz,
                    f1_hz,
                    duration_s,
                    taper_s,
                } => {
                    let Some(b) = base else {
                        v.require(
                            &key("kind"),
                            false,
                            "\"chirp\"",
                            "a chirp after a hold (its base pattern)",
                        )?;
                        continue;
                    };
                    v.require(
                        &key("amplitude_pa"),
                        amplitude_pa
                            .iter()
                            .zip(&b)
                            .all(|(a, p)| *a >= 0.0 && in_limits(&(p - a)) && in_limits(&(p + a))),
                        format!("{amplitude_pa:?}"),
                        &format!(
                            "amplitudes >= 0 with the previous hold's pattern +- amplitude in [{p_min}, {p_max}] Pa"
                        ),
                    )?;
                    v.positive(&key("f0_hz"), *f0_hz)?;
                    v.positive(&key("f1_hz"), *f1_hz)?;
                    v.positive(&key("duration_s"), *duration_s)?;
                    v.within(&key("taper_s"), *taper_s, 0.0, 0.5 * duration_s)?;
                }
            }
        }
        Ok(())
    }
}

/// The file as written: optional keys not yet resolved.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct ScenarioFile {
    name: String,
    description: String,
    paper_figure: String,
    #[serde(default)]
    duration_s: Option<f64>,
    seed: u64,
    trajectory: TrajectorySpec,
    #[serde(default)]
    obstacles: Vec<Obstacle>,
    #[serde(default)]
    disturbance: Option<Disturbance>,
    controller: ControllerSpec,
    #[serde(default)]
    camera: Option<CameraParams>,
    #[serde(default)]
    actuator: Option<ActuatorParams>,
    #[serde(default)]
    settled_from_s: Option<f64>,
    #[serde(default)]
    open_loop: Option<OpenLoop>,
    #[serde(default)]
    external: Option<ExternalSpec>,
    paper: PaperReference,
}

/// One validated run, every default resolved.
#[derive(Debug, Clone, PartialEq)]
pub struct Scenario {
    /// Name, `[A-Za-z0-9_-]+`; for a compiled-in scenario, its file name without `.toml`.
    pub name: String,
    /// What the run shows, one or two sentences.
    pub description: String,
    /// The paper's figure this run reproduces (e.g. `Fig. 7`).
    pub paper_figure: String,
    /// Length of the run from t = 0, s (default: the trajectory's duration).
    pub duration_s: f64,
    /// Seed of every random draw of the run (camera noise, dropped frames).
    pub seed: u64,
    /// Known obstacles (empty if none).
    pub obstacles: Vec<Obstacle>,
    /// External force, if any.
    pub disturbance: Option<Disturbance>,
    /// Controller mode and feedforward.
    pub controller: ControllerSpec,
    /// Replaces the `[camera]` table of the parameter file for this run, if given.
    pub camera: Option<CameraParams>,
    /// Replaces the `[actuator]` table of the parameter file for this run, if given.
    pub actuator: Option<ActuatorParams>,
    /// Start of the settled window of the error metrics, s; the window runs to `duration_s`.
    /// Default: the end of the last move or circle (the start of the final hold), or the last
    /// [`DEFAULT_SETTLED_WINDOW_S`] of the run if the run does not end at rest.
    pub settled_from_s: f64,
    /// The paper's reported errors for this run.
    pub paper: PaperReference,
    /// An open-loop pressure schedule in place of the feedforward's pressures, if given
    /// (excitation runs for `softarm identify`; only with `controller.mode = "feedforward_only"`).
    pub open_loop: Option<OpenLoop>,
    /// External mode: the setpoints follow goals (`softarm/goal` and the table's script)
    /// from the trajectory's start point instead of the trajectory, within these limits.
    pub external: Option<ExternalSpec>,
    /// The file it was read from (for a compiled-in scenario, its path in the repository).
    pub source: PathBuf,
    trajectory: Trajectory,
}

/// A range error at top level of the file (no table prefix).
fn top_level(key: &str, value: impl std::fmt::Display, allowed: &str) -> RangeError {
    RangeError {
        key: key.to_string(),
        value: value.to_string(),
        allowed: allowed.to_string(),
    }
}

fn finite_vec(v: &Validator, key: &str, x: &Vector3<f64>) -> RangeResult<()> {
    v.require(
        key,
        x.iter().all(|c| c.is_finite()),
        format!("[{}, {}, {}]", x.x, x.y, x.z),
        "three finite numbers",
    )
}

impl Scenario {
    /// The plant of a run of this scenario at its start: at rest in the equilibrium under
    /// `p_start` (the start point's feedforward, or [`crate::plant::vented_pressures`] for a
    /// vented start), with the scenario's obstacles and disturbance (its times shifted by the
    /// pre-roll). The plant runs on its own parameters ([`Params::plant_params`], with the
    /// scenario's overrides) and is of the kind they name ([`crate::plant::start`]). The
    /// in-process simulation and the `rig-sim` process start from it.
    pub fn start_plant(
        &self,
        params: &Params,
        p_start: &[f64],
    ) -> std::result::Result<Box<dyn Plant>, PlantError> {
        let mut plant = crate::plant::start(&self.params(params.plant_params()), p_start)?;
        for ob in &self.obstacles {
            plant.add_obstacle(Box::new(ob.clone()));
        }
        if let Some(d) = &self.disturbance {
            plant.set_disturbance(Some(PlantDisturbance {
                force_n: d.force_n,
                start_s: d.start_s + PREROLL_S,
                end_s: d.end_s.map_or(f64::INFINITY, |e| e + PREROLL_S),
                arc_fraction: d.arc_fraction,
            }));
        }
        Ok(plant)
    }

    /// Parses and validates a scenario from TOML text; `path` names the source in errors.
    pub fn from_toml_str(text: &str, path: &Path) -> Result<Self> {
        let file: ScenarioFile = parse_toml(text, path)?;
        Ok(Self::resolve(file, path).map_err(|e| e.in_file(path))?)
    }

    /// Reads, parses and validates a scenario file.
    pub fn load(path: &Path) -> Result<Self> {
        Self::from_toml_str(&crate::config::read_file(path)?, path)
    }

    /// The compiled-in scenario `name` (one of [`SCENARIO_NAMES`]), read from the copy of
    /// `launch/scenarios/<name>.toml` built into the library. Its `name` key must equal `name`.
    pub fn load_named(name: &str) -> Result<Self> {
        let Some((_, text)) = COMPILED_IN.iter().find(|(n, _)| *n == name) else {
            return Err(ScenarioError::UnknownName {
                name: name.to_string(),
                known: SCENARIO_NAMES.join(", "),
            });
        };
        let path = PathBuf::from(format!("{SCENARIO_DIR}/{name}.toml"));
        let scenario = Self::from_toml_str(text, &path)?;
        if scenario.name != name {
            return Err(top_level(
                "name",
                format!("\"{}\"", scenario.name),
                &format!("\"{name}\", the file name without .toml"),
            )
            .in_file(&path)
            .into());
        }
        Ok(scenario)
    }

    /// Whether `name` is a compiled-in scenario: one of [`SCENARIO_NAMES`], or `external`
    /// (launch/scenarios/external.toml, which is no paper run).
    pub fn is_compiled_in(name: &str) -> bool {
        COMPILED_IN.iter().any(|(n, _)| *n == name)
    }

    /// Every compiled-in scenario of the paper, in the order of [`SCENARIO_NAMES`].
    pub fn all_named() -> Result<Vec<Self>> {
        SCENARIO_NAMES.iter().map(|n| Self::load_named(n)).collect()
    }

    /// The desired tip trajectory X_d(t), validated at load.
    pub fn trajectory(&self) -> &Trajectory {
        &self.trajectory
    }

    /// The settled window of the error metrics, `(settled_from_s, duration_s)`, s.
    pub fn settled_window_s(&self) -> (f64, f64) {
        (self.settled_from_s, self.duration_s)
    }

    /// The parameters of this run: `base` with the scenario's `[camera]` and `[actuator]`
    /// tables, where given, in place of its own, on the controller's side and on the plant's
    /// own parameters ([`Params::plant_params`]) alike: the scenario's camera and actuator are
    /// the physical ones, and the controller is configured with them.
    pub fn params(&self, base: &Params) -> Params {
        let mut p = base.clone();
        if let Some(c) = &self.camera {
            p.camera = c.clone();
            if let Some(plant) = p.plant_config.as_deref_mut() {
                plant.camera = c.clone();
            }
        }
        if let Some(a) = &self.actuator {
            p.actuator = a.clone();
            if let Some(plant) = p.plant_config.as_deref_mut() {
                plant.actuator = a.clone();
            }
        }
        p
    }

    /// The external force at time `t` (s), N (zero without a disturbance).
    pub fn disturbance_force_at(&self, t: f64) -> Vector3<f64> {
        self.disturbance
            .as_ref()
            .map_or(Vector3::zeros(), |d| d.force_at(t))
    }

    /// The waypoints of the trajectory with their keys: the start, the end of every move, and
    /// for a circle its points every eighth of a turn (and its end).
    pub fn waypoints(&self) -> Vec<(String, Vector3<f64>)> {
        let mut out = vec![(
            "trajectory.start_m".to_string(),
            self.trajectory.start_position(),
        )];
        for (i, seg) in self.trajectory.segments().iter().enumerate() {
            match seg {
                Segment::Move { to_m, .. } => {
                    out.push((format!("trajectory.segments[{i}].to_m"), *to_m));
                }
                Segment::Hold { .. } => {}
                Segment::Circle(c) => {
                    let phi0 = c.start_angle_deg.to_radians();
                    let steps = (c.turns.abs() * 8.0).ceil().max(1.0) as usize;
                    for k in 1..=steps {
                        let frac = k as f64 / steps as f64;
                        let phi = phi0 + std::f64::consts::TAU * c.turns * frac;
                        if let Some(x) = c.point_at(phi) {
                            out.push((
                                format!(
                                    "trajectory.segments[{i}] (circle, at {:.0} deg)",
                                    phi.to_degrees()
                                ),
                                x,
                            ));
                        }
                    }
                }
            }
        }
        out
    }

    /// Refuses a trajectory the arm cannot follow: every waypoint ([`Self::waypoints`]) must pass
    /// the [`ReachabilityCheck`] of `params` (a reachable equilibrium of the feedforward's own
    /// model inside the hard pressure limits), solved in the order of the path as the
    /// feedforward walks it. The first waypoint that does not is the error, named by its key,
    /// with the reason.
    pub fn check_reachable(&self, params: &Params) -> Result<()> {
        let mut check = ReachabilityCheck::new(params);
        for (key, x) in self.waypoints() {
            if let Err(e) = check.check(&x) {
                return Err(ScenarioError::Unreachable {
                    path: self.source.clone(),
                    key,
                    target: [x.x, x.y, x.z],
                    why: e.to_string(),
                });
            }
        }
        Ok(())
    }

    /// The scenario of the file `f` read from `path`, its values checked (an error names the
    /// key; the caller adds the file).
    fn resolve(f: ScenarioFile, path: &Path) -> RangeResult<Self> {
        let name_ok = !f.name.is_empty()
            && f.name
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_');
        if !name_ok {
            return Err(top_level(
                "name",
                format!("\"{}\"", f.name),
                "a non-empty name of letters, digits, '-' and '_'",
            ));
        }

        let trajectory = f.trajectory.build().map_err(|e| match e {
            TrajectoryError::OutOfRange {
                key,
                value,
                allowed,
            } => top_level(&format!("trajectory.{key}"), value, &allowed),
        })?;
        for (i, o) in f.obstacles.iter().enumerate() {
            o.validate().map_err(|e| match e {
                ObstacleError::OutOfRange {
                    key,
                    value,
                    allowed,
                } => top_level(&format!("obstacles[{i}].{key}"), value, &allowed),
            })?;
        }

        let motion_end = trajectory.motion_end();
        let duration_s = match f.duration_s {
            Some(d) => d,
            None if trajectory.duration() > 0.0 => trajectory.duration(),
            None => {
                return Err(top_level(
                    "duration_s",
                    "missing",
                    "given: the trajectory has no segments to take its length from",
                ));
            }
        };
        if !(duration_s.is_finite() && duration_s > 0.0 && duration_s >= motion_end) {
            return Err(top_level(
                "duration_s",
                duration_s,
                &format!(
                    "a finite number > 0 and >= {motion_end} s, the end of the last move or circle"
                ),
            ));
        }
        let settled_from_s = f.settled_from_s.unwrap_or(if motion_end < duration_s {
            motion_end
        } else {
            (duration_s - DEFAULT_SETTLED_WINDOW_S).max(0.0)
        });
        if !(settled_from_s.is_finite() && settled_from_s >= 0.0 && settled_from_s < duration_s) {
            return Err(top_level(
                "settled_from_s",
                settled_from_s,
                &format!("in [0, {duration_s}) s, inside the run"),
            ));
        }

        if let Some(d) = &f.disturbance {
            let v = Validator::new("disturbance");
            finite_vec(&v, "force_n", &d.force_n)?;
            v.require(
                "start_s",
                d.start_s.is_finite() && d.start_s >= 0.0 && d.start_s < duration_s,
                d.start_s,
                &format!("in [0, {duration_s}) s, inside the run"),
            )?;
            if let Some(end) = d.end_s {
                v.require(
                    "end_s",
                    end.is_finite() && end > d.start_s,
                    end,
                    &format!("a finite time > start_s = {} s", d.start_s),
                )?;
            }
            v.within("arc_fraction", d.arc_fraction, 0.0, 1.0)?;
        }

        for (axis, e) in [("paper.x", &f.paper.x), ("paper.z", &f.paper.z)] {
            let v = Validator::new(axis);
            v.positive("mean_abs", e.mean_abs)?;
            v.require(
                "peak_abs",
                e.peak_abs.is_finite() && e.peak_abs >= e.mean_abs,
                e.peak_abs,
                &format!("a finite number >= mean_abs = {} m", e.mean_abs),
            )?;
        }

        if let Some(ol) = &f.open_loop {
            let v = Validator::new("open_loop");
            let arm = Params::default_arm().arm;
            ol.validate(&v, arm.p_min_pa, arm.p_max_pa)?;
            v.require(
                "segments",
                ol.duration_s() <= duration_s,
                format!("{} s in all", ol.duration_s()),
                &format!("at most duration_s = {duration_s} s"),
            )?;
            Validator::new("controller").require(
                "mode",
                f.controller.mode == ControllerMode::FeedforwardOnly,
                "\"smc\"",
                "\"feedforward_only\" with an [open_loop] schedule (no feedback acts on it)",
            )?;
        }

        if let Some(ext) = &f.external {
            validate_external(ext, &trajectory, f.open_loop.is_some(), duration_s)?;
        }

        // The overrides are whole tables of the parameter file: validate them as there (the key
        // of an error, e.g. `camera.rate_hz`, is the same in both files).
        if f.camera.is_some() || f.actuator.is_some() {
            let mut p = Params::default_arm();
            if let Some(c) = &f.camera {
                p.camera = c.clone();
            }
            if let Some(a) = &f.actuator {
                p.actuator = a.clone();
            }
            p.validate()?;
        }

        Ok(Self {
            name: f.name,
            description: f.description,
            paper_figure: f.paper_figure,
            duration_s,
            seed: f.seed,
            obstacles: f.obstacles,
            disturbance: f.disturbance,
            controller: f.controller,
            camera: f.camera,
            actuator: f.actuator,
            settled_from_s,
            paper: f.paper,
            open_loop: f.open_loop,
            external: f.external,
            source: path.to_path_buf(),
            trajectory,
        })
    }
}

/// Validates the `[external]` table: positive limits, a script inside the run in time order,
/// and a trajectory of holds only (its start point is where the goals start from).
fn validate_external(
    ext: &ExternalSpec,
    trajectory: &Trajectory,
    open_loop: bool,
    duration_s: f64,
) -> RangeResult<()> {
    let v = Validator::new("external");
    v.positive("max_speed_m_s", ext.max_speed_m_s)?;
    v.within("min_duration_s", ext.min_duration_s, 0.0, 60.0)?;
    v.require(
        "max_pending",
        (1..=64).contains(&ext.max_pending),
        ext.max_pending,
        "in 1..=64",
    )?;
    v.within("wait_for_client_s", ext.wait_for_client_s, 0.0, 600.0)?;
    let mut last = 0.0;
    for (i, g) in ext.goals.iter().enumerate() {
        v.require(
            &format!("goals[{i}].at_s"),
            g.at_s.is_finite() && g.at_s >= last && g.at_s < duration_s,
            g.at_s,
            &format!("in [{last}, {duration_s}) s: inside the run, in time order"),
        )?;
        finite_vec(&v, &format!("goals[{i}].to_m"), &g.to_m)?;
        v.within(
            &format!("goals[{i}].duration_s"),
            g.duration_s,
            0.0,
            crate::goal::MAX_GOAL_DURATION_S,
        )?;
        last = g.at_s;
    }
    Validator::new("trajectory").require(
        "segments",
        trajectory.segments().iter().all(|s| !s.moves()),
        "a move or circle",
        "holds only in an external run (the goals move the tip)",
    )?;
    v.require(
        "goals",
        !open_loop,
        "an [open_loop] schedule",
        "no [open_loop] schedule in an external run",
    )?;
    Ok(())
}

/// Why a target point is not a reachable equilibrium of the arm ([`ReachabilityCheck`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum UnreachableKind {
    /// A coordinate is NaN or infinite.
    NotFinite,
    /// At or above the mount (z <= 0; z points down from the mount).
    AboveMount,
    /// Farther from the mount than the arm reaches in that direction.
    BeyondReach,
    /// Within reach, but no chamber pressures inside the hard limits hold the tip there
    /// (`f_xg` finds no equilibrium, shared/docs/model.md, section 2.4).
    OutsidePressureLimits,
}

/// A target point that failed the [`ReachabilityCheck`]: why, and what the feedforward found
/// nearest.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[error("{}; the nearest equilibrium the feedforward finds puts the tip at [{:.3}, {:.3}, {:.3}] m, {:.3} m away", self.describe(), nearest_m[0], nearest_m[1], nearest_m[2], residual_m)]
pub struct Unreachable {
    /// Why.
    pub kind: UnreachableKind,
    /// The target, base frame, m.
    pub target_m: [f64; 3],
    /// The tip of the nearest equilibrium found, base frame, m.
    pub nearest_m: [f64; 3],
    /// Distance from the target to that tip, m.
    pub residual_m: f64,
    /// Hard pressure limits of the arm, Pa (for the message).
    pub limits_pa: [f64; 2],
}

impl Unreachable {
    fn describe(&self) -> String {
        let x = Vector3::from(self.target_m);
        match self.kind {
            UnreachableKind::NotFinite => "not a finite position".to_string(),
            UnreachableKind::AboveMount => format!(
                "at or above the mount (z = {} m; z points down from the mount, and the arm hangs below it)",
                x.z
            ),
            UnreachableKind::BeyondReach => format!(
                "farther than the arm can reach ({:.3} m from the mount; in that direction the tip reaches {:.3} m)",
                x.norm(),
                Vector3::from(self.nearest_m).norm()
            ),
            UnreachableKind::OutsidePressureLimits => format!(
                "no chamber pressures inside [{}, {}] Pa hold the tip there",
                self.limits_pa[0], self.limits_pa[1]
            ),
        }
    }
}

/// The one reachability test of target points, for the scenario's waypoints at load
/// ([`Scenario::check_reachable`]) and for the goals of an external run at run time
/// ([`crate::goal::GoalValidator`]): a target is reachable if the feedforward's own inverse
/// statics `f_xg` (the controller's model of the parameters, inside the hard pressure limits;
/// shared/docs/model.md, section 2.4) finds an equilibrium there, the test the feedforward
/// flags unreachable setpoints with. Targets are solved in the order given, each warm started
/// at the last reachable solution (from the straight arm if that fails), as the feedforward
/// walks a path.
#[derive(Debug, Clone)]
pub struct ReachabilityCheck {
    solver: InverseStatics,
    workspace_radius_m: f64,
    straight: nalgebra::DVector<f64>,
    q: nalgebra::DVector<f64>,
    limits_pa: [f64; 2],
}

impl ReachabilityCheck {
    /// The check of the arm of `params`, starting from the straight arm.
    pub fn new(params: &Params) -> Self {
        let model = ArmModel::controller(&params.arm);
        let straight = model.straight(params.arm.work_length_m);
        Self {
            solver: InverseStatics::new(model, params.feedforward.clone()),
            workspace_radius_m: crate::estimate::guard::workspace_radius_m(
                params.arm.sections,
                params.arm.section_natural_length_m,
            ),
            q: straight.clone(),
            straight,
            limits_pa: [params.arm.p_min_pa, params.arm.p_max_pa],
        }
    }

    /// Whether the tip can be held at `x` (base frame, m); on success the solution warm starts
    /// the next check.
    pub fn check(&mut self, x: &Vector3<f64>) -> std::result::Result<(), Unreachable> {
        let target_m = [x.x, x.y, x.z];
        if !x.iter().all(|c| c.is_finite()) {
            return Err(Unreachable {
                kind: UnreachableKind::NotFinite,
                target_m,
                nearest_m: [f64::NAN; 3],
                residual_m: f64::NAN,
                limits_pa: self.limits_pa,
            });
        }
        let mut sol = self.solver.solve(x, &self.q);
        if !sol.reachable {
            sol = self.solver.solve(x, &self.straight);
        }
        let inside = x.norm() <= self.workspace_radius_m;
        if sol.reachable && inside {
            self.q = sol.q;
            return Ok(());
        }
        let kind = if x.z <= 0.0 {
            UnreachableKind::AboveMount
        } else if !inside || x.norm() > sol.tip_m.norm() + 1e-3 {
            UnreachableKind::BeyondReach
        } else {
            UnreachableKind::OutsidePressureLimits
        };
        // Outside the workspace sphere the nearest point is on it, whatever the model allows.
        let (nearest, residual_m) = if inside {
            (sol.tip_m, sol.residual_m)
        } else {
            let on_sphere = x * (self.workspace_radius_m / x.norm());
            (on_sphere, (x - on_sphere).norm())
        };
        Err(Unreachable {
            kind,
            target_m,
            nearest_m: [nearest.x, nearest.y, nearest.z],
            residual_m,
            limits_pa: self.limits_pa,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::kinematics::{BackbonePoint, backbone_position, tip_position};
    use nalgebra::DVector;

    fn v(x: f64, y: f64, z: f64) -> Vector3<f64> {
        Vector3::new(x, y, z)
    }

    fn load(name: &str) -> Scenario {
        match Scenario::load_named(name) {
            Ok(s) => s,
            Err(e) => panic!("{name}: {e}"),
        }
    }

    /// The waypoints of a scenario: its start and the end of every move.
    fn waypoints(s: &Scenario) -> Vec<Vector3<f64>> {
        let t = s.trajectory();
        let mut pts = vec![t.start_position()];
        for seg in t.segments() {
            if let Segment::Move { to_m, .. } = seg {
                pts.push(*to_m);
            }
        }
        pts
    }

    fn paper(s: &Scenario) -> [f64; 4] {
        [
            s.paper.x.mean_abs,
            s.paper.x.peak_abs,
            s.paper.z.mean_abs,
            s.paper.z.peak_abs,
        ]
    }

    /// The paper's eight runs with the default timing: 2 s quintic legs, a 2 s final hold, the
    /// straight start (0, 0, 0.56), and the paper's reported errors.
    #[test]
    fn all_eight_scenarios_load_with_model_md_properties() {
        let all = Scenario::all_named().expect("every compiled-in scenario is valid");
        assert_eq!(all.len(), 8);
        let start = v(0.0, 0.0, 0.56);
        let reach = v(0.16, 0.0, 0.53);
        for s in &all {
            let t = s.trajectory();
            assert_eq!(t.start_position(), start, "{}", s.name);
            assert!(s.paper_figure.starts_with("Fig. "), "{}", s.name);
            for seg in t.segments() {
                if seg.moves() && !matches!(seg, Segment::Circle(_)) {
                    assert_eq!(seg.duration_s(), 2.0, "{}: legs of 2 s", s.name);
                }
            }
            assert!(
                matches!(t.segments().last(), Some(Segment::Hold { .. })),
                "{} ends in a hold",
                s.name
            );
            assert_eq!(s.duration_s, t.duration(), "{}", s.name);
            assert!(s.settled_from_s >= t.motion_end(), "{}", s.name);
            assert_eq!(
                s.obstacles.is_empty(),
                !s.name.starts_with("collide"),
                "{}: obstacles only in collide*",
                s.name
            );
            assert_eq!(
                s.disturbance.is_some(),
                s.name == "reach-disturbed",
                "{}: disturbance only in reach-disturbed",
                s.name
            );
            assert!(s.camera.is_none() && s.actuator.is_none(), "{}", s.name);
            assert_eq!(
                s.controller.mode == ControllerMode::FeedforwardOnly,
                s.name == "reach-ff"
            );
            assert_eq!(
                s.controller.feedforward == FeedforwardKind::ContactAware,
                s.name == "collide-aware"
            );
            // Hold after the end, exactly at the last waypoint.
            assert_eq!(t.sample(s.duration_s).position, t.end_position());
        }

        let by = |n: &str| {
            all.iter()
                .find(|s| s.name == n)
                .unwrap_or_else(|| panic!("{n} missing"))
        };
        for n in ["reach-ff", "reach"] {
            assert_eq!(waypoints(by(n)), vec![start, reach]);
            assert_eq!(by(n).duration_s, 4.0);
            assert_eq!(by(n).settled_from_s, 2.0);
        }
        assert_eq!(paper(by("reach-ff")), [0.028, 0.035, 0.018, 0.021]);
        assert_eq!(paper(by("reach")), [0.0024, 0.0064, 0.0054, 0.0081]);

        let d = by("reach-disturbed");
        assert_eq!(waypoints(d), vec![start, reach]);
        assert_eq!(d.duration_s, 6.0);
        let dist = d.disturbance.as_ref().expect("disturbance");
        assert_eq!(dist.force_n, v(4.0, 0.0, 0.0));
        assert_eq!(
            (dist.start_s, dist.end_s, dist.arc_fraction),
            (3.0, None, 0.5)
        );
        assert_eq!(d.disturbance_force_at(2.999), Vector3::zeros());
        assert_eq!(d.disturbance_force_at(3.0), v(4.0, 0.0, 0.0));
        assert_eq!(d.disturbance_force_at(6.0), v(4.0, 0.0, 0.0));
        assert_eq!(paper(d), [0.008, 0.056, 0.0081, 0.016]);

        let c = by("circle");
        let first = v(0.12, 0.0, 0.53);
        assert_eq!(waypoints(c), vec![start, first]);
        assert_eq!(c.duration_s, 12.0);
        assert_eq!(c.settled_from_s, 10.0);
        let Some(Segment::Circle(circle)) = c.trajectory().segments().get(1) else {
            panic!("circle's second segment is the circle");
        };
        assert_eq!(circle.centre_m, v(0.0, 0.0, 0.53));
        assert_eq!(
            (circle.radius_m, circle.turns, circle.duration_s),
            (0.12, 1.0, 8.0)
        );
        // Counter-clockwise seen from above: right-handed about the upward normal -z.
        assert!(circle.normal.normalize().dot(&v(0.0, 0.0, -1.0)) > 1.0 - 1e-12);
        let traj = c.trajectory();
        assert!(
            (traj.sample(10.0).position - first).norm() < 1e-15,
            "back to its first point"
        );
        for k in 0..=80 {
            let p = traj.sample(2.0 + 0.1 * k as f64).position;
            assert!(((p - circle.centre_m).norm() - 0.12).abs() < 1e-12);
        }
        assert_eq!(paper(c), [0.0098, 0.0201, 0.0051, 0.0093]);

        let t = by("track");
        assert_eq!(
            waypoints(t),
            vec![start, v(0.1, 0.0, 0.57), v(0.2, 0.0, 0.53)]
        );
        assert_eq!(t.duration_s, 6.0);
        assert_eq!(t.paper.condition, PaperCondition::Rig);
        assert_eq!(paper(t), [0.025, 0.04, 0.009, 0.018]);

        let s = by("swing");
        assert_eq!(
            waypoints(s),
            vec![start, v(0.2, 0.0, 0.53), v(-0.2, 0.0, 0.53), start]
        );
        assert_eq!(s.duration_s, 8.0);
        assert_eq!(paper(s), [0.021, 0.0404, 0.0098, 0.02]);

        for n in ["collide", "collide-aware"] {
            let s = by(n);
            assert_eq!(waypoints(s), vec![start, v(-0.2, 0.0, 0.53)]);
            assert_eq!(s.duration_s, 4.0);
            assert_eq!(
                s.obstacles,
                vec![Obstacle::Capsule {
                    a: v(-0.16, -0.3, 0.40),
                    b: v(-0.16, 0.3, 0.40),
                    radius: 0.02
                }]
            );
        }
        assert_eq!(paper(by("collide")), [0.038, 0.073, 0.0201, 0.0263]);
        assert_eq!(paper(by("collide-aware")), [0.0277, 0.0617, 0.0095, 0.021]);
        for s in &all {
            let sim = ["reach-ff", "reach", "reach-disturbed", "circle"].contains(&s.name.as_str());
            let expected = if sim {
                PaperCondition::Sim
            } else {
                PaperCondition::Rig
            };
            assert_eq!(s.paper.condition, expected, "{}", s.name);
        }
    }

    /// A geometric proxy of the check that the collide run really makes contact
    /// (shared/docs/model.md, section 2.5): the arm's backbone spheres (radius r_s) clear the
    /// capsule at the straight start pose, and overlap it on a single constant-curvature arc to the
    /// target (-0.2, 0.53). The check on the feedforward's own shapes belongs to the contact-aware
    /// feedforward.
    #[test]
    fn collide_obstacle_is_in_the_way_of_the_target_but_clear_of_the_start() {
        let s = load("collide");
        let r_s = Params::default_arm().arm.contact_radius_m;
        let obstacle = &s.obstacles[0];
        let deepest = |q: &DVector<f64>| {
            (0..2)
                .flat_map(|seg| (0..=50).map(move |k| (seg, k as f64 / 50.0)))
                .filter_map(|(segment, fraction)| {
                    let x = backbone_position(q, BackbonePoint { segment, fraction });
                    obstacle.sphere_penetration(&x, r_s).map(|p| p.depth)
                })
                .fold(0.0, f64::max)
        };
        let straight = DVector::from_vec(vec![0.28, 0.0, 0.0, 0.28, 0.0, 0.0]);
        assert_eq!(tip_position(&straight), v(0.0, 0.0, 0.56));
        assert_eq!(deepest(&straight), 0.0, "clear at the start");

        // One arc from the base, tangent to +z, through the tip (x, z) = (-0.2, 0.53).
        let (x, z) = (-0.2_f64, 0.53_f64);
        let radius = (x * x + z * z) / (2.0 * x.abs());
        let theta = z.atan2(radius + x);
        let half = theta / 2.0;
        let arc = DVector::from_vec(vec![radius * half, -half, 0.0, radius * half, -half, 0.0]);
        assert!((tip_position(&arc) - v(x, 0.0, z)).norm() < 1e-12);
        let depth = deepest(&arc);
        assert!(
            depth > 0.01,
            "the path runs into the capsule: depth {depth} m"
        );
    }

    #[test]
    fn load_by_path_equals_compiled_in_copy() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../..")
            .join(SCENARIO_DIR);
        for name in SCENARIO_NAMES {
            let from_file = Scenario::load(&dir.join(format!("{name}.toml")))
                .unwrap_or_else(|e| panic!("{name}: {e}"));
            let mut compiled = load(name);
            compiled.source = from_file.source.clone();
            assert_eq!(from_file, compiled, "{name}");
        }
        let e = Scenario::load(&dir.join("no-such.toml")).expect_err("missing file");
        assert!(e.to_string().contains("no-such.toml"), "{e}");
    }

    /// The complete example of `docs/scenarios.md` is a valid scenario, as documented.
    #[test]
    fn documented_example_loads() {
        let doc = include_str!("../../docs/scenarios.md");
        let example = doc
            .split("```toml\n")
            .nth(1)
            .and_then(|rest| rest.split("```").next())
            .expect("docs/scenarios.md has a ```toml example");
        let s = Scenario::from_toml_str(example, Path::new("docs/scenarios.md"))
            .unwrap_or_else(|e| panic!("{e}"));
        assert_eq!((s.duration_s, s.settled_from_s), (8.0, 6.0));
        assert_eq!(s.controller.feedforward, FeedforwardKind::Static);
        assert_eq!(s.camera.as_ref().map(|c| c.rate_hz), Some(60.0));
        assert_eq!(s.trajectory().end_position(), v(0.0, 0.0, 0.56));
    }

    #[test]
    fn unknown_name_lists_the_known_ones() {
        let e = Scenario::load_named("reech").expect_err("unknown");
        let msg = e.to_string();
        assert!(
            msg.contains("reech") && msg.contains("collide-aware"),
            "{msg}"
        );
    }

    const REACH: &str = include_str!("../../../launch/scenarios/reach.toml");

    fn with_replaced(from: &str, to: &str) -> Result<Scenario> {
        assert!(REACH.contains(from), "fixture text `{from}` not found");
        Scenario::from_toml_str(&REACH.replacen(from, to, 1), Path::new("s.toml"))
    }

    fn message(r: Result<Scenario>) -> String {
        match r {
            Ok(s) => panic!("accepted an invalid scenario: {s:?}"),
            Err(e) => e.to_string(),
        }
    }

    const IDENTIFY_SHORT: &str = include_str!("../../../launch/scenarios/identify-short.toml");

    /// identify-short.toml with its first `from` replaced by `to`.
    fn open_loop_with(from: &str, to: &str) -> Result<Scenario> {
        assert!(
            IDENTIFY_SHORT.contains(from),
            "fixture text `{from}` not found"
        );
        Scenario::from_toml_str(&IDENTIFY_SHORT.replacen(from, to, 1), Path::new("s.toml"))
    }

    /// `[open_loop]` schedules are validated at load: pressures beyond the arm's limits, a
    /// ramp longer than its hold, a chirp without a hold before it or swinging beyond the
    /// limits, a non-positive frequency or taper beyond half the chirp, an empty schedule, a
    /// schedule longer than the run and the smc mode are refused, naming the key.
    #[test]
    fn open_loop_schedules_are_validated_naming_the_key() {
        let ok = open_loop_with("seed = 17", "seed = 17").expect("identify-short loads");
        assert!(ok.open_loop.is_some());
        let first_hold = "pressures_pa = [50000, 50000, 50000, 50000, 50000, 50000]\nramp_s = 2.0";
        for (from, to, needle) in [
            (
                first_hold,
                "pressures_pa = [50000, 50000, 50000, 50000, 50000, 1300000]\nramp_s = 2.0",
                "open_loop.segments[0].pressures_pa",
            ),
            (
                first_hold,
                "pressures_pa = [50000, 50000, 50000, -1, 50000, 50000]\nramp_s = 2.0",
                "open_loop.segments[0].pressures_pa",
            ),
            (
                first_hold,
                "pressures_pa = [50000, 50000, 50000, 50000, 50000, 50000]\nramp_s = 6.0",
                "open_loop.segments[0].ramp_s",
            ),
            (
                "kind = \"hold\"\npressures_pa = [50000, 50000, 50000, 50000, 50000, 50000]\nramp_s = 2.0\nduration_s = 5.0",
                "kind = \"chirp\"\namplitude_pa = [1000, 0, 0, 0, 0, 0]\nf0_hz = 0.3\nf1_hz = 6.0\nduration_s = 5.0\ntaper_s = 1.0",
                "open_loop.segments[0].kind",
            ),
            ("f0_hz = 0.3", "f0_hz = 0.0", "f0_hz"),
            (
                "mode = \"feedforward_only\"",
                "mode = \"smc\"",
                "controller.mode",
            ),
            (
                "duration_s = 5.0",
                "duration_s = 500.0",
                "open_loop.segments",
            ),
        ] {
            let e = message(open_loop_with(from, to));
            assert!(e.contains(needle), "`{to}`: expected `{needle}` in: {e}");
        }
        // A chirp whose swing leaves [p_min, p_max] about its hold's pattern.
        let chirp = IDENTIFY_SHORT
            .find("kind = \"chirp\"")
            .expect("identify-short has a chirp");
        let amp = IDENTIFY_SHORT[chirp..]
            .lines()
            .find(|l| l.starts_with("amplitude_pa"))
            .expect("its amplitudes");
        let e = message(open_loop_with(
            amp,
            "amplitude_pa = [1300000, 0, 0, 0, 0, 0]",
        ));
        assert!(e.contains("amplitude_pa"), "{e}");
        let taper = IDENTIFY_SHORT[chirp..]
            .lines()
            .find(|l| l.starts_with("taper_s"))
            .expect("its taper");
        let e = message(open_loop_with(taper, "taper_s = 1000.0"));
        assert!(e.contains("taper_s"), "{e}");
        // No segment at all.
        let cut = IDENTIFY_SHORT
            .find("[[open_loop.segments]]")
            .expect("segments");
        let paper = IDENTIFY_SHORT.find("[paper]").expect("paper");
        let e = message(Scenario::from_toml_str(
            &format!(
                "{}segments = []\n\n{}",
                &IDENTIFY_SHORT[..cut],
                &IDENTIFY_SHORT[paper..]
            ),
            Path::new("s.toml"),
        ));
        assert!(e.contains("open_loop.segments"), "{e}");
    }

    /// The schedule's pressures: a hold ramps linearly from the previous pattern and stays;
    /// a chirp starts and ends at its hold's pattern (the taper) and stays within +- its
    /// amplitude; after the end the last pattern holds.
    #[test]
    fn open_loop_pressures_follow_the_schedule() {
        let ol = OpenLoop {
            segments: vec![
                PressureSegment::Hold {
                    pressures_pa: [200e3; OPEN_LOOP_CHAMBERS],
                    ramp_s: 2.0,
                    duration_s: 4.0,
                },
                PressureSegment::Chirp {
                    amplitude_pa: [50e3, 0.0, 0.0, 0.0, 0.0, 10e3],
                    f0_hz: 0.5,
                    f1_hz: 3.0,
                    duration_s: 6.0,
                    taper_s: 1.0,
                },
            ],
        };
        let start = [100e3; OPEN_LOOP_CHAMBERS];
        assert_eq!(ol.duration_s(), 10.0);
        assert_eq!(ol.pressures_at(0.0, &start), start);
        let mid = ol.pressures_at(1.0, &start);
        assert!(mid.iter().all(|p| (p - 150e3).abs() < 1e-6), "{mid:?}");
        assert_eq!(ol.pressures_at(3.0, &start), [200e3; OPEN_LOOP_CHAMBERS]);
        let mut peak: f64 = 0.0;
        for k in 0..=600 {
            let t = 4.0 + k as f64 * 0.01;
            let p = ol.pressures_at(t, &start);
            assert!(p[1..5].iter().all(|v| *v == 200e3), "{t}: {p:?}");
            assert!((p[0] - 200e3).abs() <= 50e3 + 1e-6, "{t}: {p:?}");
            assert!((p[5] - 200e3).abs() <= 10e3 + 1e-6, "{t}: {p:?}");
            peak = peak.max((p[0] - 200e3).abs());
        }
        assert!(peak > 40e3, "the chirp swings: {peak}");
        for t in [4.0, 4.001, 9.999, 10.0, 12.0] {
            let p = ol.pressures_at(t, &start);
            assert!((p[0] - 200e3).abs() < 1e3, "{t}: {p:?}");
        }
    }

    /// Every compiled-in scenario passes the load-time reachability check.
    #[test]
    fn compiled_in_scenarios_are_reachable() {
        let p = Params::default_arm();
        for name in SCENARIO_NAMES {
            let s = load(name);
            if let Err(e) = s.check_reachable(&s.params(&p)) {
                panic!("{name}: {e}");
            }
        }
    }

    /// A waypoint far below the arm (z = 5.7 m), one above the mount and one beside it are
    /// refused, naming the waypoint's key, its value and why.
    #[test]
    fn unreachable_waypoints_are_refused_naming_the_waypoint_and_why() {
        let p = Params::default_arm();
        let mut check = ReachabilityCheck::new(&p);
        let radius = crate::estimate::guard::workspace_radius_m(
            p.arm.sections,
            p.arm.section_natural_length_m,
        );
        let e = check
            .check(&v(0.0, 0.0, 0.95))
            .expect_err("outside the guard's sphere");
        assert_eq!(e.kind, UnreachableKind::BeyondReach);
        assert!(
            (Vector3::from(e.nearest_m).norm() - radius).abs() < 1e-9,
            "{e:?}"
        );
        for (to, why) in [
            ("[0.16, 0.0, 5.7]", "farther than the arm can reach"),
            ("[0.0, 0.0, -0.2]", "above the mount"),
            ("[0.9, 0.0, 0.1]", "farther than the arm can reach"),
            // Held by the controller's linear axial model, but outside the workspace sphere
            // the estimator's guard refuses markers beyond (twice the natural length, 0.92 m).
            ("[0.0, 0.0, 0.95]", "farther than the arm can reach"),
        ] {
            let s = with_replaced("to_m = [0.16, 0.0, 0.53]", &format!("to_m = {to}"))
                .expect("a valid file");
            let e = s.check_reachable(&p).expect_err("unreachable").to_string();
            assert!(
                e.contains("s.toml")
                    && e.contains("`trajectory.segments[0].to_m`")
                    && e.contains("unreachable")
                    && e.contains(why)
                    && e.contains("nearest equilibrium"),
                "{to}: {e}"
            );
        }
        // The start point too.
        let s = with_replaced("start_m = [0.0, 0.0, 0.56]", "start_m = [0.0, 0.0, 5.7]")
            .expect("a valid file");
        let e = s.check_reachable(&p).expect_err("unreachable").to_string();
        assert!(e.contains("`trajectory.start_m` = [0, 0, 5.7]"), "{e}");
    }

    /// `--duration` takes a finite number of seconds > 0, with an error naming the value.
    #[test]
    fn durations_must_be_positive() {
        assert_eq!(parse_duration_s("2.5"), Ok(2.5));
        for bad in ["0", "-1", "-0.5", "nan", "inf", "abc", ""] {
            let e = parse_duration_s(bad).expect_err(bad);
            assert!(e.contains("> 0") && e.contains(&format!("`{bad}`")), "{e}");
        }
    }

    #[test]
    fn unknown_keys_are_refused_with_file_and_key() {
        let msg = message(with_replaced("seed = ", "sede = 1\nseed = "));
        assert!(msg.contains("s.toml") && msg.contains("sede"), "{msg}");
        let msg = message(with_replaced(
            "kind = \"hold\"",
            "kind = \"hold\"\nto_m = [0.0, 0.0, 0.5]",
        ));
        assert!(msg.contains("s.toml") && msg.contains("to_m"), "{msg}");
        let msg = message(with_replaced("mode = \"smc\"", "mode = \"pid\""));
        assert!(msg.contains("pid"), "{msg}");
    }

    #[test]
    fn out_of_range_values_name_file_key_and_range() {
        let cases = [
            (
                "duration_s = 2.0\n",
                "duration_s = -2.0\n",
                "trajectory.segments[0].duration_s",
                "> 0",
            ),
            (
                "seed = ",
                "duration_s = 1.0\nseed = ",
                "`duration_s`",
                ">= 2 s",
            ),
            (
                "seed = ",
                "settled_from_s = 4.0\nseed = ",
                "`settled_from_s`",
                "[0, 4)",
            ),
            (
                "mean_abs = 0.0024, peak_abs = 0.0064",
                "mean_abs = 0.0024, peak_abs = 0.001",
                "paper.x.peak_abs",
                ">= mean_abs",
            ),
            (
                "[trajectory]",
                "[camera]\nrate_hz = 0.0\nnoise_m = 0.0\ndelay_s = 0.0\ndrop_probability = 0.0\n\n[trajectory]",
                "camera.rate_hz",
                "[1, 10000]",
            ),
            (
                "[trajectory]",
                "[disturbance]\nforce_n = [4.0, 0.0, 0.0]\nstart_s = 5.0\n\n[trajectory]",
                "disturbance.start_s",
                "[0, 4)",
            ),
            (
                "[trajectory]",
                "[[obstacles]]\nkind = \"sphere\"\ncentre_m = [0.0, 0.0, 0.3]\nradius_m = 0.0\n\n[trajectory]",
                "obstacles[0].radius_m",
                "> 0",
            ),
            ("name = \"reach\"", "name = \"re ach\"", "`name`", "letters"),
        ];
        for (from, to, key, range) in cases {
            let msg = message(with_replaced(from, to));
            assert!(
                msg.contains("s.toml") && msg.contains(key) && msg.contains(range),
                "{key}: {msg}"
            );
        }
    }

    #[test]
    fn overrides_and_defaults_resolve() {
        let s = with_replaced(
            "[trajectory]",
            "[actuator]\nlag_s = 0.0\nrate_limit_pa_per_s = 1e8\nhysteresis_pa = 0.0\n\n\
             [disturbance]\nforce_n = [0.0, 1.0, 0.0]\nstart_s = 1.0\nend_s = 2.0\narc_fraction = 1.0\n\n[trajectory]",
        )
        .expect("valid");
        let base = Params::default_arm();
        let p = s.params(&base);
        assert_eq!(p.actuator.lag_s, 0.0);
        assert_eq!(p.camera, base.camera);
        assert_eq!(s.disturbance_force_at(1.5), v(0.0, 1.0, 0.0));
        assert_eq!(s.disturbance_force_at(2.0), Vector3::zeros());
        // A run longer than its trajectory holds the end; without a final hold the settled
        // window is the last second.
        let long = with_replaced("seed = ", "duration_s = 10.0\nseed = ").expect("valid");
        assert_eq!((long.duration_s, long.settled_from_s), (10.0, 2.0));
        let no_hold = REACH.replacen(
            "kind = \"hold\"",
            "kind = \"move\"\nto_m = [0.0, 0.0, 0.56]",
            1,
        );
        let s = Scenario::from_toml_str(&no_hold, Path::new("s.toml")).expect("valid");
        assert_eq!((s.duration_s, s.settled_from_s), (4.0, 3.0));
    }
}
