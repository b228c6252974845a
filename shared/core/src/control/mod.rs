//! Control stages: the feedforward and the sliding mode controller, and their settings
//! (`launch/control.toml`).

pub mod adapt;
pub mod controller;
pub mod elastic;
pub mod feedforward;
pub mod hysteresis;
pub mod resonance;
pub mod schedule;
pub mod shaping;
pub mod smc;

use std::collections::BTreeMap;
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::config::{ConfigError, RangeResult, Validator, parse_toml};
use crate::estimate::TipFilterParams;
use adapt::FeedforwardAdaptationParams;
use schedule::AuthorityScheduleParams;
use shaping::LoopShapingParams;
use smc::SmcGains;

/// Everything `launch/control.toml` holds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControlConfig {
    /// Control loop rate, Hz.
    pub rate_hz: f64,
    /// Gain presets by name (at least `paper` and `default`).
    pub presets: BTreeMap<PresetName, SmcGains>,
    /// Preset used while the contact-aware feedforward reports contact (gain scheduling on the
    /// contact state); none: the run's preset throughout.
    #[serde(default)]
    pub contact_preset: Option<PresetName>,
    /// Gain scheduling on lost authority (another preset while the command stays saturated,
    /// [`schedule`]); none: no such schedule.
    #[serde(default)]
    pub authority_schedule: Option<AuthorityScheduleParams>,
    /// Compensation of the valves' hysteresis ([`hysteresis`]); none: no compensation. Never
    /// applied with the `paper` preset.
    #[serde(default)]
    pub hysteresis_compensation: Option<HysteresisCompensationParams>,
    /// Loop shaping of the feedback pressures (a lead on the valves' lag, a notch,
    /// [`shaping`]); none: no shaping. Never applied with the `paper` preset.
    #[serde(default)]
    pub loop_shaping: Option<LoopShapingParams>,
    /// Adaptation of the static feedforward's gain to the arm ([`adapt`]); none: the model's
    /// feedforward as it is. Never applied with the `paper` preset.
    #[serde(default)]
    pub feedforward_adaptation: Option<FeedforwardAdaptationParams>,
    /// The arm's elastic scale, estimated in the run's first hold ([`elastic`]); none: the
    /// model's modulus. Never applied with the `paper` preset.
    #[serde(default)]
    pub elastic_scale: Option<elastic::ElasticScaleParams>,
    /// The resonance watch, which moves the loop shaping's notch onto an oscillation it does
    /// not cover ([`resonance`]); none: the notch stays where the shaping and the elastic
    /// scale put it. Only with the loop shaping; never with the `paper` preset.
    #[serde(default)]
    pub resonance_watch: Option<resonance::ResonanceWatchParams>,
    /// The tip estimator.
    pub tip_filter: TipFilterParams,
}

/// `[hysteresis_compensation]` of `launch/control.toml`: the inverse of the valves' play
/// ([`hysteresis::HysteresisCompensator`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HysteresisCompensationParams {
    /// Fraction of the configured play (`[actuator] hysteresis_pa` of the controller's
    /// parameters) that is compensated, in [0, 1].
    pub fraction: f64,
    /// How far the wanted pressure must move back from its last extreme before a reversal
    /// counts, Pa (the Schmitt trigger against noise), in [0, 50e3].
    pub reversal_pa: f64,
}

/// The project's default controller settings, compiled in.
pub const DEFAULT_CONTROL_TOML: &str = include_str!("../../../../launch/control.toml");

impl ControlConfig {
    /// Parses and validates controller settings; `path` names the source in errors.
    pub fn from_toml_str(text: &str, path: &Path) -> Result<Self, ConfigError> {
        let c: ControlConfig = parse_toml(text, path)?;
        c.validate().map_err(|e| e.in_file(path))?;
        Ok(c)
    }

    /// Checks every table against its ranges, and that the presets it names exist (the file
    /// loader adds the file: [`crate::config::RangeError::in_file`]).
    pub fn validate(&self) -> RangeResult<()> {
        let c = self;
        let v = Validator::new("control");
        v.within("rate_hz", c.rate_hz, 10.0, 20_000.0)?;
        for (name, gains) in &c.presets {
            gains
                .validate()
                .map_err(|e| e.under(&format!("presets.{name}")))?;
        }
        for required in [PresetName::PAPER, PresetName::DEFAULT] {
            v.require(
                "presets",
                c.presets.contains_key(required),
                format!("{:?}", c.presets.keys().collect::<Vec<_>>()),
                &format!("a table that includes presets.{required}"),
            )?;
        }
        if let Some(cp) = &c.contact_preset {
            v.require(
                "contact_preset",
                c.presets.contains_key(cp.as_str()),
                cp,
                "the name of a preset of [presets]",
            )?;
        }
        if let Some(a) = &c.authority_schedule {
            a.validate()?;
            v.require(
                "authority_schedule.preset",
                c.presets.contains_key(a.preset.as_str()),
                &a.preset,
                "the name of a preset of [presets]",
            )?;
        }
        if let Some(h) = &c.hysteresis_compensation {
            v.within("hysteresis_compensation.fraction", h.fraction, 0.0, 1.0)?;
            v.within(
                "hysteresis_compensation.reversal_pa",
                h.reversal_pa,
                0.0,
                50e3,
            )?;
        }
        if let Some(l) = &c.loop_shaping {
            l.validate()?;
        }
        if let Some(a) = &c.feedforward_adaptation {
            a.validate()?;
        }
        if let Some(e) = &c.elastic_scale {
            e.validate()?;
        }
        if let Some(r) = &c.resonance_watch {
            r.validate()?;
        }
        c.tip_filter.validate()?;
        Ok(())
    }

    /// Reads and validates a controller settings file.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        Self::from_toml_str(&crate::config::read_file(path)?, path)
    }

    /// The project's default settings (`launch/control.toml`).
    pub fn default_control() -> Self {
        match Self::from_toml_str(DEFAULT_CONTROL_TOML, Path::new("launch/control.toml")) {
            Ok(c) => c,
            Err(e) => panic!("the compiled-in launch/control.toml is invalid: {e}"),
        }
    }

    /// The gains of preset `name`, or an error listing the known presets.
    pub fn preset(&self, name: &str) -> Result<&SmcGains, ControlError> {
        self.presets
            .get(name)
            .ok_or_else(|| ControlError::UnknownPreset {
                name: name.to_string(),
                known: self
                    .presets
                    .keys()
                    .map(PresetName::as_str)
                    .collect::<Vec<_>>()
                    .join(", "),
            })
    }
}

/// The name of a gain preset: a table `[presets.<name>]` of the controller settings.
///
/// Not an enum: the presets are the settings file's own tables (`default` and `paper` must be
/// there; `contact`, `blocked` and any other are the user's), so a name is checked twice: its
/// spelling when it is read (a file's key, a flag: [`PresetName::new`]), and that the settings
/// define it when a controller is built from them ([`ControlConfig::preset`], which lists the
/// presets there are).
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(try_from = "String", into = "String")]
pub struct PresetName(String);

impl PresetName {
    /// Ours, for the camera in the loop (must be defined).
    pub const DEFAULT: &'static str = "default";
    /// The paper's law exactly (eq. 23, Table 1; must be defined, never gain-scheduled).
    pub const PAPER: &'static str = "paper";
    /// What a name may be spelt of, in words.
    pub const ALLOWED: &'static str = "a non-empty name of ASCII letters, digits, '-' and '_'";

    /// The name `name`, or an error if it is not spelt as [`PresetName::ALLOWED`] says.
    pub fn new(name: &str) -> Result<Self, ControlError> {
        let ok = !name.is_empty()
            && name
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_');
        if ok {
            Ok(Self(name.to_string()))
        } else {
            Err(ControlError::PresetNameSpelling {
                name: name.to_string(),
            })
        }
    }

    /// The name as text.
    pub fn as_str(&self) -> &str {
        &self.0
    }

    /// Whether this is the paper's preset, [`PresetName::PAPER`].
    pub fn is_paper(&self) -> bool {
        self.0 == Self::PAPER
    }
}

impl Default for PresetName {
    /// [`PresetName::DEFAULT`].
    fn default() -> Self {
        Self(Self::DEFAULT.to_string())
    }
}

impl std::str::FromStr for PresetName {
    type Err = ControlError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Self::new(s)
    }
}

impl TryFrom<String> for PresetName {
    type Error = ControlError;
    fn try_from(s: String) -> Result<Self, Self::Error> {
        Self::new(&s)
    }
}

impl From<PresetName> for String {
    fn from(p: PresetName) -> Self {
        p.0
    }
}

impl std::borrow::Borrow<str> for PresetName {
    fn borrow(&self) -> &str {
        &self.0
    }
}

impl std::fmt::Display for PresetName {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

/// Errors of choosing the controller's settings.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ControlError {
    /// The controller settings have no preset of this name.
    #[error("unknown preset `{name}`: known presets are {known}")]
    UnknownPreset {
        /// The name asked for.
        name: String,
        /// The presets there are, comma-separated.
        known: String,
    },
    /// A preset name that no settings file could define.
    #[error("`{name}` is not a preset name: a preset name is {allowed}", allowed = PresetName::ALLOWED)]
    PresetNameSpelling {
        /// The name given.
        name: String,
    },
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_control_file_loads_with_the_paper_preset_exactly() {
        let c = ControlConfig::default_control();
        let p = c.preset("paper").expect("paper preset");
        assert_eq!(
            (p.c_per_s, p.k_per_s, p.eps_m_s2, p.disturbance_bound_n),
            (3.0, 10.0, 0.01, 5.0)
        );
        assert_eq!((p.boundary_layer_m_s, p.integral_per_s2), (0.0, 0.0));
        assert!(
            c.preset("nope")
                .expect_err("must be refused")
                .to_string()
                .contains("default, paper")
        );
    }

    /// A preset name is read once, whether from a flag or from the settings file: a name no
    /// table could have is refused saying what a name may be; an unknown but well-spelt name
    /// is refused when a controller asks for it, listing the presets there are.
    #[test]
    fn preset_names_are_checked_with_the_valid_ones_named() {
        assert_eq!(
            "contact".parse::<PresetName>().expect("a name").as_str(),
            "contact"
        );
        for bad in ["", "fast preset", "paper!", "défaut"] {
            let e = bad.parse::<PresetName>().expect_err(bad).to_string();
            assert!(e.contains("letters, digits, '-' and '_'"), "{e}");
        }
        let text = DEFAULT_CONTROL_TOML.replacen(
            "contact_preset = \"contact\"",
            "contact_preset = \"the contact\"",
            1,
        );
        let e = ControlConfig::from_toml_str(&text, Path::new("c.toml"))
            .expect_err("a name with a space")
            .to_string();
        assert!(
            e.contains("c.toml") && e.contains("not a preset name"),
            "{e}"
        );
        let text = DEFAULT_CONTROL_TOML.replacen("[presets.blocked]", "[presets.\"a b\"]", 1);
        let e = ControlConfig::from_toml_str(&text, Path::new("c.toml"))
            .expect_err("a table with a space")
            .to_string();
        assert!(
            e.contains("c.toml") && e.contains("not a preset name"),
            "{e}"
        );
        let c = ControlConfig::default_control();
        let e = c.preset("fast").expect_err("unknown").to_string();
        assert!(
            e.contains("unknown preset `fast`") && e.contains("blocked, contact, default, paper"),
            "{e}"
        );
    }

    #[test]
    fn bad_gain_names_key_and_range() {
        let text = DEFAULT_CONTROL_TOML.replacen("c_per_s = 3.0", "c_per_s = -3.0", 1);
        let e = ControlConfig::from_toml_str(&text, Path::new("c.toml"))
            .expect_err("must be refused")
            .to_string();
        assert!(
            e.contains("c.toml") && e.contains("presets.paper.c_per_s"),
            "{e}"
        );
    }
}
