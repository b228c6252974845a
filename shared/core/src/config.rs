//! Typed, validated parameters of the arm, the simulated plant, the actuator and the camera.
//!
//! Every physical constant lives in one TOML file (`launch/arm.toml`); nothing is a literal in
//! code. A file is read with `deny_unknown_fields` and validated once: a bad value is a
//! [`ConfigError`] that names the file, the key and the allowed range.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

/// Errors of loading or validating a parameter file.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("cannot read {path}: {source}")]
    Io {
        /// File that was read.
        path: PathBuf,
        /// Underlying error.
        source: std::io::Error,
    },
    /// The file is not valid TOML for this structure (unknown key, wrong type, missing key).
    #[error("{path}: {message}")]
    Parse {
        /// File that was read.
        path: PathBuf,
        /// What the TOML parser said, with the key and line.
        message: String,
    },
    /// A value is outside its allowed range.
    #[error("{path}: key `{key}` = {value} is out of range: must be {allowed}")]
    OutOfRange {
        /// File that was read (or `<inline>`).
        path: PathBuf,
        /// Dotted key, e.g. `arm.p_max_pa`.
        key: String,
        /// The offending value, printed.
        value: String,
        /// The allowed range, in words.
        allowed: String,
    },
}

/// Result alias of this module.
pub type Result<T> = std::result::Result<T, ConfigError>;

/// Reads a settings file as text; a failure is [`ConfigError::Io`] naming the file.
pub fn read_file(path: &Path) -> Result<String> {
    std::fs::read_to_string(path).map_err(|source| ConfigError::Io {
        path: path.to_path_buf(),
        source,
    })
}

/// Parses a settings file's TOML `text` into `T`; a failure (unknown key, wrong type, missing
/// key) is [`ConfigError::Parse`] naming the file `path`.
pub fn parse_toml<T: serde::de::DeserializeOwned>(text: &str, path: &Path) -> Result<T> {
    toml::from_str(text).map_err(|e| ConfigError::Parse {
        path: path.to_path_buf(),
        message: e.to_string(),
    })
}

/// A value outside its allowed range, named by its dotted key (`camera.rate_hz`): what the
/// `validate` of a parameter type returns. The same check serves the type's checked
/// constructor and the file loader, which adds the file ([`RangeError::in_file`]).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("key `{key}` = {value} is out of range: must be {allowed}")]
pub struct RangeError {
    /// Dotted key, e.g. `arm.p_max_pa`.
    pub key: String,
    /// The offending value, printed.
    pub value: String,
    /// The allowed range, in words.
    pub allowed: String,
}

impl RangeError {
    /// This error as one of the file `path` ([`ConfigError::OutOfRange`]).
    pub fn in_file(self, path: &Path) -> ConfigError {
        ConfigError::OutOfRange {
            path: path.to_path_buf(),
            key: self.key,
            value: self.value,
            allowed: self.allowed,
        }
    }

    /// This error with its key inside the table `table` (`c_per_s` -> `presets.paper.c_per_s`).
    pub fn under(mut self, table: &str) -> Self {
        self.key = format!("{table}.{}", self.key);
        self
    }
}

/// Result alias of the parameter types' `validate`.
pub type RangeResult<T> = std::result::Result<T, RangeError>;

/// Checks the values of one table against their ranges ([`RangeError`] names the key).
pub struct Validator<'a> {
    prefix: &'a str,
}

impl<'a> Validator<'a> {
    /// A validator for the table `prefix` (empty: keys at the top level).
    pub fn new(prefix: &'a str) -> Self {
        Self { prefix }
    }

    fn fail(&self, key: &str, value: impl std::fmt::Display, allowed: &str) -> RangeError {
        RangeError {
            key: if self.prefix.is_empty() {
                key.to_string()
            } else {
                format!("{}.{}", self.prefix, key)
            },
            value: value.to_string(),
            allowed: allowed.to_string(),
        }
    }

    /// `value` must be finite and strictly positive.
    pub fn positive(&self, key: &str, value: f64) -> RangeResult<()> {
        if value.is_finite() && value > 0.0 {
            Ok(())
        } else {
            Err(self.fail(key, value, "a finite number > 0"))
        }
    }

    /// `value` must be finite and >= 0.
    pub fn non_negative(&self, key: &str, value: f64) -> RangeResult<()> {
        if value.is_finite() && value >= 0.0 {
            Ok(())
        } else {
            Err(self.fail(key, value, "a finite number >= 0"))
        }
    }

    /// `value` must lie in the closed interval `[lo, hi]`.
    pub fn within(&self, key: &str, value: f64, lo: f64, hi: f64) -> RangeResult<()> {
        if value.is_finite() && value >= lo && value <= hi {
            Ok(())
        } else {
            Err(self.fail(key, value, &format!("in [{lo}, {hi}]")))
        }
    }

    /// Integer `value` must lie in `[lo, hi]`.
    pub fn count(&self, key: &str, value: usize, lo: usize, hi: usize) -> RangeResult<()> {
        if (lo..=hi).contains(&value) {
            Ok(())
        } else {
            Err(self.fail(key, value, &format!("an integer in [{lo}, {hi}]")))
        }
    }

    /// A free-form condition, with its description as the allowed range.
    pub fn require(
        &self,
        key: &str,
        ok: bool,
        value: impl std::fmt::Display,
        allowed: &str,
    ) -> RangeResult<()> {
        if ok {
            Ok(())
        } else {
            Err(self.fail(key, value, allowed))
        }
    }
}

/// The physical arm (shared/docs/model.md, sections 1 and 3). SI units throughout.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ArmParams {
    /// Number of physical sections in series (the paper's arm has 2).
    pub sections: usize,
    /// Natural length L0 of each section, unloaded and unpressurised, m (0.23).
    pub section_natural_length_m: f64,
    /// Total mass m of the arm, kg (2.5).
    pub mass_kg: f64,
    /// Gravitational acceleration g along +z of the base frame, m/s^2 (9.81).
    pub gravity_m_s2: f64,
    /// Elastic modulus E of the silicone, Pa (0.6e6, Table 1).
    pub elastic_modulus_pa: f64,
    /// Effective inner area A_d of one chamber, m^2 (3.14e-4, Table 1).
    pub chamber_area_m2: f64,
    /// Annular solid area A_s of one chamber wall, m^2 (3.93e-4, Table 1).
    pub solid_area_m2: f64,
    /// Bending moment of inertia I of a section cross-section, m^4 (8.17e-7; shared/docs/model.md,
    /// section 3 item 4: three chamber tubes moved to r_d by the parallel-axis rule).
    pub bending_inertia_m4: f64,
    /// Cross-section radius r_s of the arm, used for contact, m (0.05, Table 1).
    pub contact_radius_m: f64,
    /// Radius r_d of the chamber axes from the section axis, m (0.035).
    pub chamber_radius_m: f64,
    /// Angles beta_j of the three chambers about the section axis, degrees (90, 210, 330).
    pub chamber_angles_deg: [f64; 3],
    /// Arm length at the start pose, m (0.56: the paper's start point (0, 0.56)).
    pub work_length_m: f64,
    /// Lowest chamber gauge pressure p_min, Pa (0).
    pub p_min_pa: f64,
    /// Highest chamber gauge pressure p_max, Pa (1.2e6).
    pub p_max_pa: f64,
    /// Optional `[arm.controller_model]`: effective parameters of the controller's own n = 2
    /// model (shared/docs/model.md, "The controller's model's own parameters"); the plants
    /// ignore it. Absent: the controller's model is built from the keys above.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub controller_model: Option<ControllerModelParams>,
}

/// Effective parameters of the controller's model (one segment per section, point masses at
/// the section tips), as `softarm identify` fits them: that coarse model cannot match a real
/// arm with the physical values, so it gets its own. Every key is optional, one value per
/// section; an absent key keeps the value the `[arm]` keys give. The plants never read them.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControllerModelParams {
    /// Elastic modulus of each section's model segment, Pa (default: `elastic_modulus_pa`
    /// for each): its bending stiffness `E_i I / l0` and, with `solid_area_m2`, its axial one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub elastic_modulus_pa: Option<Vec<f64>>,
    /// Solid chamber-wall area of each section's model segment, m^2 (default: `solid_area_m2`
    /// for each): its axial stiffness `3 E_i A_s,i / l0`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub solid_area_m2: Option<Vec<f64>>,
    /// Fraction of `mass_kg` lumped at each section's tip (default: equal, `1 / sections`
    /// each, the paper's eq. 8); each > 0, summing to 1.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mass_fractions: Option<Vec<f64>>,
    /// Static pressure offset `delta_j` of each chamber (section-major: section 0's three
    /// chambers first), Pa (default: 0 each): the arm needs `delta_j` more pressure in chamber
    /// j than the model for the same shape (a valve's offset, a chamber's pretension). The
    /// feedforward adds it to its pressures, `p_ff,j + delta_j`; `softarm identify` fits it
    /// (the simulated arm's own is `[plant] pressure_offsets_pa`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pressure_offsets_pa: Option<Vec<f64>>,
}

/// Validates a per-chamber offset list `values` of `key` (one per chamber, each within a
/// quarter of the pressure range).
fn validate_offsets(v: &Validator, key: &str, values: &[f64], arm: &ArmParams) -> RangeResult<()> {
    v.require(
        key,
        values.len() == arm.chambers(),
        format!("{} values", values.len()),
        &format!("one value per chamber ({})", arm.chambers()),
    )?;
    let bound = 0.25 * (arm.p_max_pa - arm.p_min_pa);
    for (i, x) in values.iter().enumerate() {
        v.within(&format!("{key}[{i}]"), *x, -bound, bound)?;
    }
    Ok(())
}

impl ControllerModelParams {
    /// The ranges of `[arm.controller_model]` for the arm `arm`: one value per section (per
    /// chamber for the offsets), positive, mass fractions summing to 1.
    pub fn validate(&self, arm: &ArmParams) -> RangeResult<()> {
        let sections = arm.sections;
        let v = Validator::new("arm.controller_model");
        if let Some(o) = &self.pressure_offsets_pa {
            validate_offsets(&v, "pressure_offsets_pa", o, arm)?;
        }
        for (key, values) in [
            ("elastic_modulus_pa", &self.elastic_modulus_pa),
            ("solid_area_m2", &self.solid_area_m2),
            ("mass_fractions", &self.mass_fractions),
        ] {
            let Some(values) = values else { continue };
            v.require(
                key,
                values.len() == sections,
                format!("{} values", values.len()),
                &format!("one value per section ({sections})"),
            )?;
            for (i, x) in values.iter().enumerate() {
                v.positive(&format!("{key}[{i}]"), *x)?;
            }
        }
        if let Some(f) = &self.mass_fractions {
            let sum: f64 = f.iter().sum();
            v.require(
                "mass_fractions",
                (sum - 1.0).abs() <= 1e-9,
                format!("{f:?} (sum {sum})"),
                "fractions summing to 1 (the total is arm.mass_kg)",
            )?;
        }
        Ok(())
    }
}

impl ArmParams {
    /// The ranges of `[arm]` (and its `[arm.controller_model]`).
    pub fn validate(&self) -> RangeResult<()> {
        let v = Validator::new("arm");
        v.count("sections", self.sections, 1, 16)?;
        v.positive("section_natural_length_m", self.section_natural_length_m)?;
        v.positive("mass_kg", self.mass_kg)?;
        v.non_negative("gravity_m_s2", self.gravity_m_s2)?;
        v.positive("elastic_modulus_pa", self.elastic_modulus_pa)?;
        v.positive("chamber_area_m2", self.chamber_area_m2)?;
        v.positive("solid_area_m2", self.solid_area_m2)?;
        v.positive("bending_inertia_m4", self.bending_inertia_m4)?;
        v.positive("contact_radius_m", self.contact_radius_m)?;
        v.positive("chamber_radius_m", self.chamber_radius_m)?;
        v.require(
            "chamber_radius_m",
            self.chamber_radius_m < self.contact_radius_m,
            self.chamber_radius_m,
            "smaller than contact_radius_m (the chambers lie inside the arm)",
        )?;
        for (j, a) in self.chamber_angles_deg.iter().enumerate() {
            v.within(&format!("chamber_angles_deg[{j}]"), *a, -360.0, 360.0)?;
        }
        // The three chambers must span the plane, or B (shared/docs/model.md, section 2.2) is
        // singular.
        let b = crate::model::actuation::chamber_matrix(self.chamber_radius_m, self.beta_rad());
        let det = b.determinant().abs() / self.chamber_radius_m.powi(2);
        v.require(
            "chamber_angles_deg",
            det > 1e-3,
            format!("{:?}", self.chamber_angles_deg),
            "three distinct directions that span the cross-section (B invertible)",
        )?;
        v.positive("work_length_m", self.work_length_m)?;
        v.non_negative("p_min_pa", self.p_min_pa)?;
        v.require(
            "p_max_pa",
            self.p_max_pa.is_finite() && self.p_max_pa > self.p_min_pa,
            self.p_max_pa,
            "a finite number > p_min_pa",
        )?;
        if let Some(c) = &self.controller_model {
            c.validate(self)?;
        }
        Ok(())
    }

    /// Chamber angles beta_j in radians.
    pub fn beta_rad(&self) -> [f64; 3] {
        self.chamber_angles_deg.map(f64::to_radians)
    }

    /// Weight G = m g of the whole arm, N.
    pub fn weight_n(&self) -> f64 {
        self.mass_kg * self.gravity_m_s2
    }

    /// Number of chambers (3 per section).
    pub fn chambers(&self) -> usize {
        3 * self.sections
    }
}

/// Which simulated plant runs (shared/docs/model.md, "The plants").
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "snake_case")]
pub enum PlantModel {
    /// The piecewise-constant-curvature arm of shared/docs/model.md, section 2.10 (the controller's
    /// model family).
    #[default]
    Pcc,
    /// The discrete Cosserat rod (Simo-Reissner: stretch, shear, bending, torsion).
    Cosserat,
}

impl PlantModel {
    /// The name used in files, on the command line and in reports.
    pub fn name(self) -> &'static str {
        match self {
            PlantModel::Pcc => "pcc",
            PlantModel::Cosserat => "cosserat",
        }
    }
}

/// The Cosserat-rod plant (`[plant.cosserat]`; shared/docs/model.md, "The Cosserat plant").
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CosseratParams {
    /// Number N of rod elements over the arm's natural length (40); a multiple of the PCC
    /// plant's segment count, so that each segment's equivalent coordinates cover whole
    /// elements.
    pub elements: usize,
    /// Fixed step of the velocity-Verlet scheme, s (2.5e-4; the explicit limit of the shear
    /// mode is about 3e-4 s at 40 elements).
    pub dt_s: f64,
    /// Shear stiffness over axial stiffness, `k GA / (3 E A_s)` (10; at least 10).
    pub shear_to_axial: f64,
    /// Mass-proportional damping rate alpha of the node velocities and element angular
    /// velocities, 1/s: zeta ~ alpha / (2 omega).
    pub damping_mass_rate_per_s: f64,
    /// Bending-rate damping time beta_b: the couple `beta_b (E I / l_v) Delta omega` on the
    /// bending components of the relative angular velocity of neighbouring elements, s.
    pub damping_bending_time_s: f64,
    /// Torsion-rate damping time beta_t, as beta_b for the twist component with G J, s.
    pub damping_torsion_time_s: f64,
    /// Stretch-rate damping time beta_a: the dashpot `beta_a (3 E A_s / l_e)` along each
    /// element's edge, s.
    pub damping_axial_time_s: f64,
}

impl CosseratParams {
    /// The ranges of `[plant.cosserat]`; `segments` is the PCC plant's segment count, which
    /// the elements must split into.
    pub fn validate(&self, segments: usize) -> RangeResult<()> {
        let v = Validator::new("plant.cosserat");
        v.count("elements", self.elements, 4, 400)?;
        v.require(
            "elements",
            segments > 0 && self.elements.is_multiple_of(segments),
            self.elements,
            &format!(
                "a multiple of the PCC plant's {segments} segments (sections x segments_per_section)"
            ),
        )?;
        v.within("dt_s", self.dt_s, 1e-6, 1e-3)?;
        v.within("shear_to_axial", self.shear_to_axial, 10.0, 1000.0)?;
        v.within(
            "damping_mass_rate_per_s",
            self.damping_mass_rate_per_s,
            0.0,
            100.0,
        )?;
        v.within(
            "damping_bending_time_s",
            self.damping_bending_time_s,
            0.0,
            1.0,
        )?;
        v.within(
            "damping_torsion_time_s",
            self.damping_torsion_time_s,
            0.0,
            1.0,
        )?;
        v.within("damping_axial_time_s", self.damping_axial_time_s, 0.0, 1.0)?;
        Ok(())
    }
}

/// The simulated plant (shared/docs/model.md, sections 2.10 and 6): which model, its
/// discretisation, damping, integration step.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlantParams {
    /// Which plant runs: "pcc" (default) or "cosserat". `--plant` overrides it.
    #[serde(default)]
    pub model: PlantModel,
    /// Model segments per physical section; they share the section's three chambers (2).
    pub segments_per_section: usize,
    /// Point masses per model segment, at arc fractions (k - 1/2)/count (4).
    pub mass_points_per_segment: usize,
    /// Fixed integration step of the classical Runge-Kutta scheme, s.
    pub dt_s: f64,
    /// Mass-proportional part alpha of the diagonal joint damping
    /// `D = alpha diag(M(q_ref)) + beta diag(K_e)`, 1/s (`q_ref`: straight at natural length).
    /// Damps the low (pendulum) modes: zeta ~ alpha / (2 omega).
    pub damping_mass_rate_per_s: f64,
    /// Stiffness-proportional part beta of the joint damping, s: zeta ~ beta omega / 2.
    pub damping_stiffness_time_s: f64,
    /// Static pressure offset `delta_j` of each chamber of the simulated arm (section-major),
    /// Pa (default: none, 0 each): the mechanics of both plants see `p_j - delta_j` of the
    /// chamber pressure `p_j` (a valve's offset or a chamber's pretension: the arm needs
    /// `delta_j` more than the model for the same shape). The recorded chamber pressures are
    /// the `p_j`. The controller reads `[arm.controller_model] pressure_offsets_pa` instead.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pressure_offsets_pa: Option<Vec<f64>>,
    /// The Cosserat rod's settings (used when `model = "cosserat"`).
    pub cosserat: CosseratParams,
}

impl PlantParams {
    /// The offset `delta_j` of chamber `j`, Pa (0 without `pressure_offsets_pa`).
    pub fn pressure_offset_pa(&self, j: usize) -> f64 {
        self.pressure_offsets_pa
            .as_ref()
            .and_then(|o| o.get(j))
            .copied()
            .unwrap_or(0.0)
    }

    /// The ranges of `[plant]` for the arm `arm` (and its `[plant.cosserat]`).
    pub fn validate(&self, arm: &ArmParams) -> RangeResult<()> {
        let sections = arm.sections;
        let v = Validator::new("plant");
        if let Some(o) = &self.pressure_offsets_pa {
            validate_offsets(&v, "pressure_offsets_pa", o, arm)?;
        }
        v.count("segments_per_section", self.segments_per_section, 1, 8)?;
        v.count(
            "mass_points_per_segment",
            self.mass_points_per_segment,
            1,
            16,
        )?;
        v.within("dt_s", self.dt_s, 1e-6, 5e-3)?;
        v.within(
            "damping_mass_rate_per_s",
            self.damping_mass_rate_per_s,
            0.0,
            100.0,
        )?;
        v.within(
            "damping_stiffness_time_s",
            self.damping_stiffness_time_s,
            0.0,
            0.1,
        )?;
        self.cosserat
            .validate(self.segments_per_section * sections)?;
        Ok(())
    }
}

/// Penalty contact between the arm's backbone spheres and obstacles
/// (shared/docs/model.md, section 2.10).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ContactParams {
    /// Normal penalty stiffness k_c, N/m.
    pub stiffness_n_per_m: f64,
    /// Normal penalty damping d_c, N s/m (acts only while penetrating).
    pub damping_n_s_per_m: f64,
    /// Coulomb friction coefficient mu.
    pub friction_coefficient: f64,
    /// Slip speed below which friction is regularised linearly, m/s.
    pub friction_slip_speed_m_s: f64,
}

impl ContactParams {
    /// The ranges of `[contact]`.
    pub fn validate(&self) -> RangeResult<()> {
        let v = Validator::new("contact");
        v.positive("stiffness_n_per_m", self.stiffness_n_per_m)?;
        v.non_negative("damping_n_s_per_m", self.damping_n_s_per_m)?;
        v.within("friction_coefficient", self.friction_coefficient, 0.0, 2.0)?;
        v.positive("friction_slip_speed_m_s", self.friction_slip_speed_m_s)?;
        Ok(())
    }
}

/// The pressure actuator between command and chamber (shared/docs/model.md, section 2.10).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ActuatorParams {
    /// Time constant of the first-order lag, s (0.03).
    pub lag_s: f64,
    /// Largest rate of pressure change, Pa/s (1e7 = 10 MPa/s).
    pub rate_limit_pa_per_s: f64,
    /// Full width of the play-type hysteresis band, Pa (5e3).
    pub hysteresis_pa: f64,
}

impl ActuatorParams {
    /// The ranges of `[actuator]`: what [`crate::actuator::Actuator::try_new`] and the file
    /// loader accept.
    pub fn validate(&self) -> RangeResult<()> {
        let v = Validator::new("actuator");
        v.non_negative("lag_s", self.lag_s)?;
        v.positive("rate_limit_pa_per_s", self.rate_limit_pa_per_s)?;
        v.non_negative("hysteresis_pa", self.hysteresis_pa)?;
        Ok(())
    }
}

/// The rig's start sequence from vented valves (`[start]`; [`crate::node::start`]): the
/// pressure ramp to the start pose's feedforward, the settle criterion on the camera's tip and
/// the time the whole start may take. Used when a run starts vented (`--vented-start`: always
/// on the rig, where the valve controller powers up vented).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct StartParams {
    /// Largest rate of the start ramp, Pa/s, in (0, the actuator's rate limit] (5e5 =
    /// 0.5 MPa/s: the start pose's 150-250 kPa in 0.3-0.5 s).
    pub ramp_rate_pa_per_s: f64,
    /// The tip counts as settled when its speed, the slope of a least-squares line through the
    /// tip estimates of the last `settle_window_s`, is at most this, m/s, in (0, 1] (0.005).
    pub settle_speed_m_s: f64,
    /// The window of the settle criterion, s, in [0.05, 1] (0.5: several periods of the arm's
    /// lowest modes; it starts when the ramp has reached the feedforward).
    pub settle_window_s: f64,
    /// The start fails (safe pressures, an error naming the tip's speed) if the loop has not
    /// closed this long after the first command, s, in [0.5, 2.5] (2.5: the trajectory begins
    /// at the end of the 3 s pre-roll, so at least 0.5 s of closed-loop hold remain).
    pub timeout_s: f64,
}

impl Default for StartParams {
    fn default() -> Self {
        Self {
            ramp_rate_pa_per_s: 5.0e5,
            settle_speed_m_s: 0.005,
            settle_window_s: 0.5,
            timeout_s: 2.5,
        }
    }
}

impl StartParams {
    /// The ranges of `[start]`; the ramp is at most the actuator's rate limit.
    pub fn validate(&self, actuator: &ActuatorParams) -> RangeResult<()> {
        let v = Validator::new("start");
        v.positive("ramp_rate_pa_per_s", self.ramp_rate_pa_per_s)?;
        v.within(
            "ramp_rate_pa_per_s",
            self.ramp_rate_pa_per_s,
            0.0,
            actuator.rate_limit_pa_per_s,
        )?;
        v.within("settle_speed_m_s", self.settle_speed_m_s, 1e-6, 1.0)?;
        v.within("settle_window_s", self.settle_window_s, 0.05, 1.0)?;
        v.within("timeout_s", self.timeout_s, 0.5, 2.5)?;
        Ok(())
    }
}

/// The camera that tracks the tip marker (shared/docs/model.md, section 2.10).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraParams {
    /// Frame rate, Hz (120).
    pub rate_hz: f64,
    /// Standard deviation of the position noise per axis, m (0.5e-3).
    pub noise_m: f64,
    /// Transport delay from capture to delivery, s (0.008).
    pub delay_s: f64,
    /// Probability that a frame is dropped, in [0, 1).
    pub drop_probability: f64,
    /// Transport faults injected at given frames (none by default): for fault studies and the
    /// tests that play a lost and a late frame through the simulation and the processes.
    #[serde(default, skip_serializing_if = "CameraFaults::is_none")]
    pub faults: CameraFaults,
}

/// Transport faults of the simulated camera at given frames (numbered by capture instant,
/// `seq / rate_hz`).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraFaults {
    /// Frames lost in transport (captured, never delivered).
    #[serde(default)]
    pub lost_frames: Vec<u64>,
    /// Frames delivered `late_by_s` after their normal delivery time; the frames behind a late
    /// one wait for it (the transport delivers in order).
    #[serde(default)]
    pub late_frames: Vec<u64>,
    /// Extra transport delay of a late frame, s (0..=1).
    #[serde(default)]
    pub late_by_s: f64,
}

impl CameraFaults {
    /// Whether no fault is injected.
    pub fn is_none(&self) -> bool {
        self.lost_frames.is_empty() && self.late_frames.is_empty()
    }
}

impl CameraParams {
    /// The ranges of `[camera]`: what [`crate::camera::Camera::new`] and the file loader
    /// accept.
    pub fn validate(&self) -> RangeResult<()> {
        let v = Validator::new("camera");
        v.within("rate_hz", self.rate_hz, 1.0, 10_000.0)?;
        v.non_negative("noise_m", self.noise_m)?;
        v.within("delay_s", self.delay_s, 0.0, 1.0)?;
        v.within("drop_probability", self.drop_probability, 0.0, 0.99)?;
        v.within("faults.late_by_s", self.faults.late_by_s, 0.0, 1.0)?;
        Ok(())
    }
}

/// The static feedforward solver (shared/docs/model.md, section 2.4).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FeedforwardParams {
    /// Margin kept from both pressure limits by the holding pressures, Pa (5e4).
    pub pressure_margin_pa: f64,
    /// Tip residual below which a solve has converged, m.
    pub tolerance_m: f64,
    /// Iteration cap of one solve.
    pub max_iterations: usize,
}

impl FeedforwardParams {
    /// The ranges of `[feedforward]` for the arm `arm` (the margin within a quarter of its
    /// pressure range).
    pub fn validate(&self, arm: &ArmParams) -> RangeResult<()> {
        let v = Validator::new("feedforward");
        v.within(
            "pressure_margin_pa",
            self.pressure_margin_pa,
            0.0,
            0.25 * (arm.p_max_pa - arm.p_min_pa),
        )?;
        v.within("tolerance_m", self.tolerance_m, 1e-15, 1e-3)?;
        v.count("max_iterations", self.max_iterations, 1, 10_000)?;
        Ok(())
    }
}

/// Everything `launch/arm.toml` holds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Params {
    /// The physical arm.
    pub arm: ArmParams,
    /// The simulated plant.
    pub plant: PlantParams,
    /// Plant contact.
    pub contact: ContactParams,
    /// The pressure actuator.
    pub actuator: ActuatorParams,
    /// The camera.
    pub camera: CameraParams,
    /// The static feedforward solver.
    pub feedforward: FeedforwardParams,
    /// The start sequence from vented valves (optional table; defaults otherwise).
    #[serde(default)]
    pub start: StartParams,
    /// The plant's own parameters when they differ from these (`--plant-config`: a real arm
    /// never matches its model). Read only by the plant's constructor
    /// ([`crate::plant::start`]); never by the controller, estimator or feedforward.
    #[serde(skip)]
    pub plant_config: Option<Box<Params>>,
}

/// The project's default parameter file, compiled in so that tests and the CLI agree with
/// `launch/arm.toml` without a path.
pub const DEFAULT_ARM_TOML: &str = include_str!("../../../launch/arm.toml");

impl Params {
    /// Parses and validates parameters from TOML text; `path` names the source in errors.
    pub fn from_toml_str(text: &str, path: &Path) -> Result<Self> {
        let params: Params = parse_toml(text, path)?;
        params.validate().map_err(|e| e.in_file(path))?;
        Ok(params)
    }

    /// Reads, parses and validates a parameter file.
    pub fn load(path: &Path) -> Result<Self> {
        Self::from_toml_str(&read_file(path)?, path)
    }

    /// The project's default parameters (`launch/arm.toml`).
    pub fn default_arm() -> Self {
        match Self::from_toml_str(DEFAULT_ARM_TOML, Path::new("launch/arm.toml")) {
            Ok(p) => p,
            // The file is compiled in and covered by a test: failing here is a build defect.
            Err(e) => panic!("the compiled-in launch/arm.toml is invalid: {e}"),
        }
    }

    /// The parameters the plant runs on: the `--plant-config` file's if one was given
    /// ([`Params::with_plant`]), else these.
    pub fn plant_params(&self) -> &Params {
        self.plant_config.as_deref().unwrap_or(self)
    }

    /// These parameters with the plant's own: `plant_config` (a parameter file of the same
    /// keys, for the plant only) and `model` (`--plant`, overriding the plant file's
    /// `[plant] model`). The controller keeps reading `self`.
    pub fn with_plant(mut self, plant_config: Option<Params>, model: Option<PlantModel>) -> Self {
        if let Some(mut p) = plant_config {
            p.plant_config = None;
            self.plant_config = Some(Box::new(p));
        }
        if let Some(m) = model {
            match self.plant_config.as_deref_mut() {
                Some(p) => p.plant.model = m,
                None => self.plant.model = m,
            }
        }
        self
    }

    /// Sets the camera rate `[camera] rate_hz` to `rate_hz` on the controller's side and on
    /// the plant's own parameters alike (`--camera-rate`): the rate is the camera's and the
    /// controller is configured with it (its watchdogs follow it,
    /// [`crate::node::watchdog::Timeouts`]).
    pub fn set_camera_rate(&mut self, rate_hz: f64) {
        self.camera.rate_hz = rate_hz;
        if let Some(p) = self.plant_config.as_deref_mut() {
            p.camera.rate_hz = rate_hz;
        }
    }

    /// Validates every table (the file loader adds the file: [`RangeError::in_file`]).
    pub fn validate(&self) -> RangeResult<()> {
        self.arm.validate()?;
        self.plant.validate(&self.arm)?;
        self.contact.validate()?;
        self.actuator.validate()?;
        self.camera.validate()?;
        self.feedforward.validate(&self.arm)?;
        self.start.validate(&self.actuator)?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_file_loads_and_matches_model_md() {
        let p = Params::default_arm();
        assert_eq!(p.arm.sections, 2);
        assert_eq!(p.arm.elastic_modulus_pa, 0.6e6);
        assert_eq!(p.arm.chamber_area_m2, 3.14e-4);
        assert_eq!(p.arm.solid_area_m2, 3.93e-4);
        assert_eq!(p.arm.contact_radius_m, 0.05);
        assert_eq!(p.arm.mass_kg, 2.5);
        assert!((p.arm.weight_n() - 24.5).abs() < 0.05);
        // I = 3 I_tube + 3/2 A_s r_d^2 with the tube radii implied by A_d and A_s.
        let r_i = (p.arm.chamber_area_m2 / std::f64::consts::PI).sqrt();
        let r_o = ((p.arm.chamber_area_m2 + p.arm.solid_area_m2) / std::f64::consts::PI).sqrt();
        let i_tube = std::f64::consts::PI * (r_o.powi(4) - r_i.powi(4)) / 4.0;
        let i = 3.0 * i_tube + 1.5 * p.arm.solid_area_m2 * p.arm.chamber_radius_m.powi(2);
        assert!((i - p.arm.bending_inertia_m4).abs() / i < 0.01, "I = {i}");
    }

    fn with_replaced(from: &str, to: &str) -> Result<Params> {
        assert!(
            DEFAULT_ARM_TOML.contains(from),
            "fixture text `{from}` not found"
        );
        Params::from_toml_str(&DEFAULT_ARM_TOML.replacen(from, to, 1), Path::new("t.toml"))
    }

    /// `[arm.controller_model]`: one value per section, positive, mass fractions summing to
    /// 1; a wrong file is refused naming the key.
    #[test]
    fn controller_model_table_is_validated() {
        let ok = with_replaced(
            "[plant]\n",
            "[arm.controller_model]\nmass_fractions = [0.7, 0.3]\n\n[plant]\n",
        )
        .expect("a valid table loads");
        let c = ok.arm.controller_model.expect("the table");
        assert_eq!(c.mass_fractions, Some(vec![0.7, 0.3]));
        assert_eq!(c.elastic_modulus_pa, None);
        for (table, key) in [
            ("mass_fractions = [0.7, 0.4]", "mass_fractions"),
            ("mass_fractions = [1.0]", "mass_fractions"),
            (
                "elastic_modulus_pa = [0.6e6, -1.0]",
                "elastic_modulus_pa[1]",
            ),
            ("solid_area_m2 = [3.9e-4, 3.9e-4, 3.9e-4]", "solid_area_m2"),
            ("stiffness = [1.0, 1.0]", "stiffness"),
            (
                "pressure_offsets_pa = [1.0e3, 2.0e3]",
                "pressure_offsets_pa",
            ),
            (
                "pressure_offsets_pa = [0.0, 0.0, 0.0, 0.0, 0.0, 9.0e5]",
                "pressure_offsets_pa[5]",
            ),
        ] {
            let e = with_replaced(
                "[plant]\n",
                &format!("[arm.controller_model]\n{table}\n\n[plant]\n"),
            )
            .expect_err(table);
            assert!(e.to_string().contains(key), "{table}: {e}");
        }
    }

    #[test]
    fn unknown_key_is_refused_with_its_name() {
        let e = with_replaced("[arm]\n", "[arm]\nstiffnes = 3\n")
            .expect_err("the file must be refused");
        let msg = e.to_string();
        assert!(msg.contains("t.toml") && msg.contains("stiffnes"), "{msg}");
    }

    #[test]
    fn wrong_type_is_refused() {
        let e = with_replaced("mass_kg = 2.5", "mass_kg = \"heavy\"")
            .expect_err("the file must be refused");
        assert!(matches!(e, ConfigError::Parse { .. }), "{e}");
        assert!(e.to_string().contains("mass_kg"), "{e}");
    }

    #[test]
    fn out_of_range_names_key_and_range() {
        let e = with_replaced("p_max_pa = 1.2e6", "p_max_pa = -1.0")
            .expect_err("the file must be refused");
        let msg = e.to_string();
        assert!(
            msg.contains("arm.p_max_pa") && msg.contains("> p_min_pa"),
            "{msg}"
        );
        let e = with_replaced("elastic_modulus_pa = 0.6e6", "elastic_modulus_pa = 0.0")
            .expect_err("the file must be refused");
        assert!(e.to_string().contains("arm.elastic_modulus_pa"), "{e}");
        let e = with_replaced("dt_s = ", "dt_s = 1.0 #").expect_err("the file must be refused");
        assert!(e.to_string().contains("plant.dt_s"), "{e}");
    }

    /// `[plant] model` and `[plant.cosserat]`: a bad model name or rod setting is refused with
    /// its key and range; a file without `model` runs the PCC plant.
    #[test]
    fn plant_model_and_rod_settings_are_validated() {
        assert_eq!(Params::default_arm().plant.model, PlantModel::Pcc);
        let e = with_replaced("model = \"pcc\"", "model = \"rod\"")
            .expect_err("the file must be refused");
        assert!(
            e.to_string().contains("t.toml") && e.to_string().contains("rod"),
            "{e}"
        );
        let p = with_replaced("model = \"pcc\"", "model = \"cosserat\"").expect("valid");
        assert_eq!(p.plant.model, PlantModel::Cosserat);
        let p = with_replaced("model = \"pcc\"\n", "").expect("valid");
        assert_eq!(p.plant.model, PlantModel::Pcc);
        let e = with_replaced("elements = 40", "elements = 42").expect_err("refused");
        assert!(
            e.to_string().contains("plant.cosserat.elements") && e.to_string().contains("multiple"),
            "{e}"
        );
        let e =
            with_replaced("shear_to_axial = 10.0", "shear_to_axial = 2.0").expect_err("refused");
        assert!(
            e.to_string().contains("plant.cosserat.shear_to_axial"),
            "{e}"
        );
        let e = with_replaced("dt_s = 2.5e-4", "dt_s = 0.01").expect_err("refused");
        assert!(e.to_string().contains("plant.cosserat.dt_s"), "{e}");
        let e = with_replaced("[plant.cosserat]\n", "[plant.cosserat]\nnodes = 3\n")
            .expect_err("refused");
        assert!(e.to_string().contains("nodes"), "{e}");
    }

    /// `--plant-config` and `--plant`: the plant's parameters come from its own file and model
    /// while the controller's stay those of `--config`.
    #[test]
    fn plant_parameters_can_differ_from_the_controllers() {
        let base = Params::default_arm();
        assert_eq!(base.plant_params(), &base);
        let mut other = Params::default_arm();
        other.arm.elastic_modulus_pa = 0.7e6;
        let p = base
            .clone()
            .with_plant(Some(other.clone()), Some(PlantModel::Cosserat));
        assert_eq!(p.arm, base.arm, "the controller keeps --config");
        assert_eq!(p.plant.model, PlantModel::Pcc);
        assert_eq!(p.plant_params().arm.elastic_modulus_pa, 0.7e6);
        assert_eq!(p.plant_params().plant.model, PlantModel::Cosserat);
        let p = base.clone().with_plant(None, Some(PlantModel::Cosserat));
        assert_eq!(p.plant_params().plant.model, PlantModel::Cosserat);
    }

    #[test]
    fn degenerate_chamber_angles_are_refused() {
        let e = with_replaced(
            "chamber_angles_deg = [90.0, 210.0, 330.0]",
            "chamber_angles_deg = [90.0, 90.0, 330.0]",
        )
        .expect_err("the file must be refused");
        assert!(e.to_string().contains("arm.chamber_angles_deg"), "{e}");
    }

    // --- Issue 7, item 3: every settings file refuses unknown keys, wrong types and
    // out-of-range values with the file, the key and the allowed range; random mutations
    // never panic. ---

    use crate::control::{ControlConfig, DEFAULT_CONTROL_TOML};
    use crate::scenario::Scenario;

    const REACH_TOML: &str = include_str!("../../../launch/scenarios/reach.toml");

    fn replaced(text: &str, from: &str, to: &str) -> String {
        assert!(text.contains(from), "fixture text `{from}` not found");
        text.replacen(from, to, 1)
    }

    fn control(from: &str, to: &str) -> String {
        ControlConfig::from_toml_str(
            &replaced(DEFAULT_CONTROL_TOML, from, to),
            Path::new("c.toml"),
        )
        .map(|_| ())
        .expect_err("the file must be refused")
        .to_string()
    }

    /// The modes of the settings files are enums: an unknown name is refused with the file
    /// and the names there are (the plant model, the controller's mode, the feedforward).
    #[test]
    fn unknown_mode_names_are_refused_listing_the_valid_ones() {
        let e = Params::from_toml_str(
            &replaced(DEFAULT_ARM_TOML, "model = \"pcc\"", "model = \"rod\""),
            Path::new("a.toml"),
        )
        .expect_err("an unknown plant")
        .to_string();
        assert!(
            e.contains("a.toml") && e.contains("`rod`") && e.contains("`pcc`"),
            "{e}"
        );
        assert!(e.contains("`cosserat`"), "{e}");
        let e = scenario("mode = \"smc\"", "mode = \"pid\"");
        assert!(
            e.contains("s.toml") && e.contains("`feedforward_only`") && e.contains("`smc`"),
            "{e}"
        );
        let e = scenario("feedforward = \"static\"", "feedforward = \"aware\"");
        assert!(
            e.contains("`static`") && e.contains("`contact_aware`"),
            "{e}"
        );
    }

    fn scenario(from: &str, to: &str) -> String {
        Scenario::from_toml_str(&replaced(REACH_TOML, from, to), Path::new("s.toml"))
            .map(|_| ())
            .expect_err("the file must be refused")
            .to_string()
    }

    #[test]
    fn arm_file_errors_name_the_file_key_and_range() {
        let e = with_replaced("mass_kg = 2.5", "mass_kg = \"heavy\"")
            .expect_err("the file must be refused")
            .to_string();
        assert!(e.contains("t.toml") && e.contains("mass_kg"), "{e}");
        let e = with_replaced("lag_s = 0.03", "lag_s = -0.03")
            .expect_err("the file must be refused")
            .to_string();
        assert!(
            e.contains("t.toml") && e.contains("actuator.lag_s") && e.contains("must be"),
            "{e}"
        );
        let e = with_replaced("[camera]\n", "[camera]\nframe_rate = 1\n")
            .expect_err("the file must be refused")
            .to_string();
        assert!(e.contains("t.toml") && e.contains("frame_rate"), "{e}");
        let e = with_replaced("rate_hz = 120.0", "rate_hz = nan")
            .expect_err("the file must be refused")
            .to_string();
        assert!(e.contains("t.toml") && e.contains("camera.rate_hz"), "{e}");
    }

    #[test]
    fn control_file_errors_name_the_file_key_and_range() {
        let e = control("[tip_filter]\n", "[tip_filter]\ngain = 2\n");
        assert!(e.contains("c.toml") && e.contains("gain"), "{e}");
        let e = control("rate_hz = 1000.0", "rate_hz = \"fast\"");
        assert!(e.contains("c.toml") && e.contains("rate_hz"), "{e}");
        let e = control("rate_hz = 1000.0", "rate_hz = 1e9");
        assert!(
            e.contains("c.toml") && e.contains("control.rate_hz") && e.contains("20000"),
            "{e}"
        );
        let e = control("stale_after_s = 0.1", "stale_after_s = 100.0");
        assert!(
            e.contains("c.toml") && e.contains("stale_after_s") && e.contains("must be"),
            "{e}"
        );
    }

    #[test]
    fn scenario_file_errors_name_the_file_key_and_range() {
        let e = scenario("seed = 7", "seed = 7\nspeed = 3");
        assert!(e.contains("s.toml") && e.contains("speed"), "{e}");
        let e = scenario("seed = 7", "seed = \"seven\"");
        assert!(e.contains("s.toml") && e.contains("seed"), "{e}");
        let e = scenario("duration_s = 2.0", "duration_s = -2.0");
        assert!(
            e.contains("s.toml") && e.contains("duration_s") && e.contains("must be"),
            "{e}"
        );
    }

    /// `PROPTEST_CASES` if set, else `default`.
    fn cases(default: u32) -> u32 {
        std::env::var("PROPTEST_CASES")
            .ok()
            .and_then(|v| v.parse().ok())
            .unwrap_or(default)
    }

    /// A mutation of a settings file's text.
    #[derive(Debug, Clone)]
    enum Mutation {
        /// Replace the n-th number by this text.
        Number(usize, &'static str),
        /// Overwrite the byte at this position.
        Byte(usize, u8),
        /// Delete a range of bytes.
        Delete(usize, usize),
        /// Insert a line with an unknown key after the n-th line.
        UnknownKey(usize),
    }

    const ODD_VALUES: [&str; 14] = [
        "nan",
        "inf",
        "-inf",
        "1e308",
        "-1e308",
        "0",
        "-1",
        "1e-320",
        "\"text\"",
        "[1, 2]",
        "true",
        "{ a = 1 }",
        "18446744073709551616",
        "",
    ];

    fn mutation() -> impl proptest::strategy::Strategy<Value = Mutation> {
        use proptest::prelude::*;
        prop_oneof![
            (any::<usize>(), proptest::sample::select(&ODD_VALUES[..]))
                .prop_map(|(n, v)| Mutation::Number(n, v)),
            (any::<usize>(), any::<u8>()).prop_map(|(i, b)| Mutation::Byte(i, b)),
            (any::<usize>(), 1usize..40).prop_map(|(i, n)| Mutation::Delete(i, n)),
            any::<usize>().prop_map(Mutation::UnknownKey),
        ]
    }

    fn apply(text: &str, m: &Mutation) -> String {
        let mut bytes = text.as_bytes().to_vec();
        if bytes.is_empty() {
            return String::new();
        }
        match m {
            Mutation::Number(n, v) => {
                // Numbers: maximal runs of digits (with sign, point, exponent) after `= ` or `[`.
                let re: Vec<(usize, usize)> = {
                    let mut spans = vec![];
                    let b = text.as_bytes();
                    let mut i = 0;
                    while i < b.len() {
                        if b[i].is_ascii_digit()
                            && (i == 0 || !b[i - 1].is_ascii_alphanumeric() && b[i - 1] != b'_')
                        {
                            let start = if i > 0 && b[i - 1] == b'-' { i - 1 } else { i };
                            let mut j = i;
                            while j < b.len()
                                && (b[j].is_ascii_digit() || b"._eE+-".contains(&b[j]))
                            {
                                j += 1;
                            }
                            spans.push((start, j));
                            i = j;
                        } else {
                            i += 1;
                        }
                    }
                    spans
                };
                if let Some(&(a, b)) = re.get(n % re.len().max(1)) {
                    bytes.splice(a..b, v.bytes());
                }
            }
            Mutation::Byte(i, b) => {
                let i = i % bytes.len();
                bytes[i] = *b;
            }
            Mutation::Delete(i, n) => {
                let i = i % bytes.len();
                let j = (i + n).min(bytes.len());
                bytes.drain(i..j);
            }
            Mutation::UnknownKey(n) => {
                let lines: Vec<usize> = bytes
                    .iter()
                    .enumerate()
                    .filter(|(_, c)| **c == b'\n')
                    .map(|(i, _)| i)
                    .collect();
                if let Some(&at) = lines.get(n % lines.len().max(1)) {
                    bytes.splice(at + 1..at + 1, b"surely_unknown_key = 1\n".iter().copied());
                }
            }
        }
        // Invalid UTF-8 is what a user's editor may write too: read it lossily, as a file
        // that fails to decode would be refused before parsing anyway.
        String::from_utf8_lossy(&bytes).into_owned()
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig::with_cases(cases(100_000)))]
        /// Random mutations of launch/arm.toml, launch/control.toml and a scenario file: the
        /// reader never panics; it gives a value that passes validation again, or an error
        /// that names the file.
        #[test]
        fn mutated_settings_files_give_a_valid_value_or_an_error_naming_the_file(
            which in 0usize..3,
            muts in proptest::collection::vec(mutation(), 1..4),
        ) {
            let base = [DEFAULT_ARM_TOML, DEFAULT_CONTROL_TOML, REACH_TOML][which];
            let mut text = base.to_string();
            for m in &muts {
                text = apply(&text, m);
            }
            let path = Path::new("mutated.toml");
            let result = match which {
                0 => Params::from_toml_str(&text, path).and_then(|p| p.validate().map_err(|e| e.in_file(path))).map_err(|e| e.to_string()),
                1 => ControlConfig::from_toml_str(&text, path).map(|_| ()).map_err(|e| e.to_string()),
                _ => Scenario::from_toml_str(&text, path).map(|_| ()).map_err(|e| e.to_string()),
            };
            if let Err(msg) = result {
                proptest::prop_assert!(msg.contains("mutated.toml"), "{}", msg);
            }
        }
    }
}
