//! `softarm config show`: the effective settings (the compiled-in defaults, or the files given)
//! as TOML that loads back with the matching flag.

use anyhow::Context;
use clap::{Args, Subcommand, ValueEnum};
use softarm::config::Params;
use softarm::control::ControlConfig;

/// Arguments of `softarm config`.
#[derive(Debug, Args)]
pub struct ConfigCmdArgs {
    #[command(subcommand)]
    command: ConfigCommand,
}

#[derive(Debug, Subcommand)]
enum ConfigCommand {
    /// Print the effective settings as TOML: the parameters a run uses (launch/arm.toml compiled
    /// in, or --config FILE), the simulated plant's own (--plant-config, --plant), or the
    /// controller settings (launch/control.toml compiled in, or --control FILE). The output is
    /// a complete file: it loads with --config, --plant-config or --control.
    Show(ShowArgs),
}

/// Which settings `config show` prints.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Part {
    /// The parameters of the arm, camera, actuator and feedforward (the file of --config).
    Params,
    /// The simulated plant's parameters (the file of --plant-config; without it, those of
    /// --config), with --plant applied.
    Plant,
    /// The controller settings (the file of --control): rate, gain presets, tip filter.
    Control,
}

/// Arguments of `softarm config show`.
#[derive(Debug, Args)]
pub struct ShowArgs {
    #[command(flatten)]
    params: crate::PlantParamArgs,
    /// What to print.
    #[arg(value_enum, default_value = "params")]
    part: Part,
    /// Controller settings file (default: launch/control.toml, compiled in); for `control`.
    #[arg(long, value_name = "FILE")]
    control: Option<std::path::PathBuf>,
}

/// The TOML of `part` of the effective settings `params` and `control`, after a comment
/// naming where they come from.
pub fn show_text(
    part: Part,
    params: &Params,
    control: &ControlConfig,
    source: &str,
) -> anyhow::Result<String> {
    let body = match part {
        Part::Params => toml::to_string(params).context("encoding the parameters")?,
        Part::Plant => {
            toml::to_string(params.plant_params()).context("encoding the plant's parameters")?
        }
        Part::Control => toml::to_string(control).context("encoding the controller settings")?,
    };
    Ok(format!(
        "# softarm config show {}: {source}\n{body}",
        part_name(part)
    ))
}

fn part_name(part: Part) -> &'static str {
    match part {
        Part::Params => "params",
        Part::Plant => "plant",
        Part::Control => "control",
    }
}

/// Runs `softarm config`.
pub fn run(args: &ConfigCmdArgs) -> anyhow::Result<()> {
    let ConfigCommand::Show(show) = &args.command;
    let params = crate::load_all_params(&show.params)?;
    let file = |p: &Option<std::path::PathBuf>| {
        p.as_ref()
            .map_or("launch/arm.toml (compiled in)".to_string(), |p| {
                p.display().to_string()
            })
    };
    let arm_source = file(&show.params.config.config);
    let plant_source = match &show.params.plant_config {
        Some(p) => p.display().to_string(),
        None => arm_source.clone(),
    };
    let plant_source = match show.params.plant {
        Some(m) => format!("{plant_source}, --plant {}", m.name()),
        None => plant_source,
    };
    let (control, control_source) = match &show.control {
        Some(p) => (
            ControlConfig::load(p)
                .with_context(|| format!("loading controller settings from {}", p.display()))?,
            p.display().to_string(),
        ),
        None => (
            ControlConfig::default_control(),
            "launch/control.toml (compiled in)".to_string(),
        ),
    };
    let source = match show.part {
        Part::Params => arm_source,
        Part::Plant => plant_source,
        Part::Control => control_source,
    };
    print!("{}", show_text(show.part, &params, &control, &source)?);
    Ok(())
}

/// Parses the output of [`show_text`] back (for the tests).
#[cfg(test)]
fn parse_back(part: Part, text: &str) -> anyhow::Result<(Option<Params>, Option<ControlConfig>)> {
    let path = std::path::Path::new("config-show.toml");
    Ok(match part {
        Part::Params | Part::Plant => (Some(Params::from_toml_str(text, path)?), None),
        Part::Control => (None, Some(ControlConfig::from_toml_str(text, path)?)),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use softarm::config::PlantModel;

    /// What `config show` prints loads back as the same settings, for every part, with the
    /// defaults and with a changed value.
    #[test]
    fn shown_settings_round_trip() {
        let mut params = Params::default_arm();
        params.arm.p_max_pa = 1.1e6;
        params.camera.rate_hz = 97.5;
        let plant = Params::default_arm();
        let params = params.with_plant(Some(plant), Some(PlantModel::Cosserat));
        let control = ControlConfig::default_control();
        for part in [Part::Params, Part::Plant, Part::Control] {
            let text = show_text(part, &params, &control, "test").expect("encode");
            assert!(text.starts_with("# softarm config show "), "{text}");
            let (p, c) = parse_back(part, &text).expect("the output loads");
            match part {
                Part::Params => {
                    let p = p.expect("params");
                    assert_eq!(p.arm.p_max_pa, 1.1e6);
                    let mut want = params.clone();
                    want.plant_config = None;
                    assert_eq!(p, want);
                }
                Part::Plant => {
                    let p = p.expect("plant params");
                    assert_eq!(p.plant.model, PlantModel::Cosserat);
                    assert_eq!(&p, params.plant_params());
                }
                Part::Control => assert_eq!(c.expect("control"), control),
            }
        }
    }
}
