//! What a run starts: the stages of the `sim` and `rig` profiles, the camera chosen by
//! `--camera NAME|PATH`, and the `--dry-run` listing.

use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use clap::{Args, ValueEnum};
use softarm::pipeline::affinity::CpuPlan;
use softarm::pipeline::{CameraSource, Stage};
use softarm::rig::config::RigSettings;

/// What runs simulated.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Profile {
    /// Everything simulated: rig-sim, the camera (camera-sim unless --camera), pressure-io with
    /// its sim backend.
    Sim,
    /// The real rig: no rig-sim; the camera of the rig file (`[launch]` camera, or --camera) and
    /// pressure-io with its serial backend (`[serial]` of the rig file). Real time only.
    Rig,
}

/// The launcher's flags about the rig and the stages.
#[derive(Debug, Clone, Args)]
pub struct RigArgs {
    /// Rig settings file, handed to camera-udp, camera-v4l and pressure-io (default:
    /// launch/rig.toml, compiled in).
    #[arg(long, value_name = "FILE")]
    pub rig_config: Option<PathBuf>,
    /// With --camera replay: the recorder's log (or CSV of t_s,x,y,z) to replay.
    #[arg(long, value_name = "FILE")]
    pub replay: Option<PathBuf>,
    /// Print the stages that would start (program, arguments, environment) and exit.
    #[arg(long)]
    pub dry_run: bool,
}

/// One stage to start.
#[derive(Debug, Clone, PartialEq)]
pub struct StagePlan {
    /// Its name in the launcher's messages and stop order.
    pub name: &'static str,
    /// The executable.
    pub program: PathBuf,
    /// Its arguments.
    pub args: Vec<String>,
    /// Whether a crash may be answered with a restart (real time).
    pub restartable: bool,
}

/// The executable of a camera name: `sim`, `udp`, `replay`, `v4l` are the project's camera
/// processes in `bin_dir`; anything else is a path.
pub fn camera_program(camera: &str, bin_dir: &Path) -> PathBuf {
    let source = match camera {
        "sim" => CameraSource::Sim,
        "udp" => CameraSource::Udp,
        "replay" => CameraSource::Replay,
        "v4l" => CameraSource::V4l,
        path => return PathBuf::from(path),
    };
    bin_dir.join(Stage::Camera(source).binary())
}

/// The stages of a run in start order. `common` holds the flags every stage gets; `camera` is
/// `--camera` if given.
pub fn stages(
    profile: Profile,
    camera: Option<&str>,
    rig: &RigArgs,
    bin_dir: &Path,
    common: &[String],
    log: &Path,
    lockstep: bool,
) -> anyhow::Result<Vec<StagePlan>> {
    let settings = RigSettings::load_or_default(rig.rig_config.as_deref())
        .context("loading the rig settings")?;
    let camera = camera_name(profile, camera, &settings);
    check_camera(profile, &camera, lockstep)?;
    let rig_config: Vec<String> = rig
        .rig_config
        .iter()
        .flat_map(|p| ["--rig-config".to_string(), p.display().to_string()])
        .collect();
    let camera_args = camera_args(&camera, rig, common, &rig_config)?;
    let with = |extra: &[String]| {
        let mut a = common.to_vec();
        a.extend(extra.iter().cloned());
        a
    };
    let stage = |s: Stage, program: PathBuf, args| StagePlan {
        name: s.name(),
        program,
        args,
        restartable: crate::restart::restartable(s.name(), lockstep),
    };
    let program = |s: Stage| bin_dir.join(s.binary());
    let mut out = vec![stage(
        Stage::Recorder,
        program(Stage::Recorder),
        with(&["--log".into(), log.display().to_string()]),
    )];
    if profile == Profile::Sim {
        out.push(stage(Stage::RigSim, program(Stage::RigSim), with(&[])));
    }
    out.push(stage(
        Stage::PressureIo,
        program(Stage::PressureIo),
        with(&pressure_io_args(profile, lockstep, &rig_config)),
    ));
    for s in [Stage::Feedforward, Stage::Smc, Stage::Estimator] {
        out.push(stage(s, program(s), with(&[])));
    }
    out.push(stage(
        Stage::Camera(CameraSource::Sim),
        camera_program(&camera, bin_dir),
        camera_args,
    ));
    Ok(out)
}

/// Refuses a camera the profile and clock cannot run: the rig profile and the real cameras
/// are real time only, and camera-sim needs rig-sim's truth.
fn check_camera(profile: Profile, camera: &str, lockstep: bool) -> anyhow::Result<()> {
    if profile == Profile::Rig && lockstep {
        bail!("profile `rig` runs in real time only: the real arm has no simulated clock");
    }
    if lockstep && matches!(camera, "udp" | "v4l") {
        bail!("--camera {camera} runs in real time only (no --lockstep)");
    }
    if profile == Profile::Rig && camera == "sim" {
        bail!("--camera sim needs rig-sim's truth: use --profile sim");
    }
    Ok(())
}

/// The camera's arguments: the common flags, and the rig file (`udp`, `v4l`) or the file to
/// replay (`replay`).
fn camera_args(
    camera: &str,
    rig: &RigArgs,
    common: &[String],
    rig_config: &[String],
) -> anyhow::Result<Vec<String>> {
    let mut args = common.to_vec();
    match camera {
        "udp" | "v4l" => args.extend(rig_config.iter().cloned()),
        "replay" => {
            let file = rig
                .replay
                .as_ref()
                .context("--camera replay needs --replay FILE (a recorder's log or a CSV)")?;
            args.extend(["--replay".into(), file.display().to_string()]);
        }
        _ => {}
    }
    Ok(args)
}

/// Pressure-io's own arguments: in real time the launcher's heartbeat to watch (signals.rs);
/// on the rig the serial backend and the rig file.
fn pressure_io_args(profile: Profile, lockstep: bool, rig_config: &[String]) -> Vec<String> {
    let mut args: Vec<String> = if lockstep {
        Vec::new()
    } else {
        vec![
            "--launcher-heartbeat-ms".into(),
            crate::signals::HEARTBEAT_TIMEOUT_MS.to_string(),
        ]
    };
    if profile == Profile::Rig {
        args.extend(["--backend".to_string(), "serial".into()]);
        args.extend(rig_config.iter().cloned());
    }
    args
}

/// The camera a run starts: `--camera`, else `sim` in the sim profile and the rig file's
/// `[launch] camera` in the rig profile.
fn camera_name(profile: Profile, camera: Option<&str>, settings: &RigSettings) -> String {
    match (camera, profile) {
        (Some(c), _) => c.to_string(),
        (None, Profile::Sim) => "sim".to_string(),
        (None, Profile::Rig) => settings.launch.camera.clone(),
    }
}

/// A settings table as TOML lines indented by four spaces.
fn table<T: serde::Serialize>(t: &T) -> anyhow::Result<String> {
    let text = toml::to_string(t).context("encoding settings")?;
    Ok(text.lines().map(|l| format!("    {l}\n")).collect())
}

/// The `--dry-run` listing of the settings the camera and the valves' link will use: the
/// camera by name with its table (the simulated camera's `[camera]` of the plant's parameters,
/// `--camera-rate` applied; `[camera_udp]` or `[camera_v4l]` of the rig file), and in the rig
/// profile the `[serial]` table pressure-io opens the valve controller with.
pub fn settings_listing(
    profile: Profile,
    camera: Option<&str>,
    rig: &RigArgs,
    sim_camera: &softarm::config::CameraParams,
) -> anyhow::Result<String> {
    let settings = RigSettings::load_or_default(rig.rig_config.as_deref())
        .context("loading the rig settings")?;
    let rig_file = rig.rig_config.as_ref().map_or_else(
        || "launch/rig.toml (compiled in)".to_string(),
        |p| p.display().to_string(),
    );
    let camera = camera_name(profile, camera, &settings);
    let mut out = String::from("softarm-launch: dry run; settings:\n");
    match camera.as_str() {
        "sim" => {
            out.push_str("  camera sim: [camera] of the plant's parameters\n");
            out.push_str(&table(sim_camera)?);
        }
        "udp" => {
            out.push_str(&format!("  camera udp: [camera_udp] of {rig_file}\n"));
            out.push_str(&table(&settings.camera_udp)?);
        }
        "v4l" => {
            out.push_str(&format!("  camera v4l: [camera_v4l] of {rig_file}\n"));
            out.push_str(&table(&settings.camera_v4l)?);
        }
        "replay" => {
            let file = rig.replay.as_ref().map_or_else(
                || "(no --replay FILE)".to_string(),
                |p| p.display().to_string(),
            );
            out.push_str(&format!("  camera replay: the markers of {file}\n"));
        }
        path => out.push_str(&format!(
            "  camera {path}: an executable with its own settings\n"
        )),
    }
    match profile {
        Profile::Sim => out.push_str("  valves: simulated (rig-sim's actuator); no serial link\n"),
        Profile::Rig => {
            out.push_str(&format!("  valves: serial, [serial] of {rig_file}\n"));
            out.push_str(&table(&settings.serial)?);
        }
    }
    Ok(out)
}

/// Quotes an argument for a shell if it needs it.
fn quote(s: &str) -> String {
    if !s.is_empty()
        && s.chars()
            .all(|c| c.is_ascii_alphanumeric() || "-_./=:,".contains(c))
    {
        s.to_string()
    } else {
        format!("'{}'", s.replace('\'', "'\\''"))
    }
}

/// The `--dry-run` listing: the environment, then one line per stage in start order, each a
/// command line that can be pasted into a shell (a missing executable is marked).
pub fn dry_run(
    stages: &[StagePlan],
    env: &[(String, String)],
    cpus: &CpuPlan,
    realtime: bool,
) -> String {
    let mut out = String::from("softarm-launch: dry run; would start, in this order:\n");
    let env_line: Vec<String> = env
        .iter()
        .map(|(k, v)| format!("{k}={}", quote(v)))
        .collect();
    out.push_str(&format!("  environment: {}\n", env_line.join(" ")));
    for (i, s) in stages.iter().enumerate() {
        let args: Vec<String> = s.args.iter().map(|a| quote(a)).collect();
        let place = cpus
            .for_stage(s.name)
            .map_or(String::new(), |l| format!("taskset -c {l} "));
        let rt = realtime
            .then(|| softarm::pipeline::affinity::realtime_priority(s.name))
            .flatten()
            .map_or(String::new(), |p| {
                format!("{}={p} ", softarm::pipeline::affinity::REALTIME_ENV)
            });
        out.push_str(&format!(
            "  {}. {}: {rt}{place}{} {}{}{}\n",
            i + 1,
            s.name,
            quote(&s.program.display().to_string()),
            args.join(" "),
            if s.restartable {
                "  (restarted on a crash)"
            } else {
                ""
            },
            if s.program.exists() {
                ""
            } else {
                "  [executable not found]"
            },
        ));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn plan(
        profile: Profile,
        camera: Option<&str>,
        rig: RigArgs,
        lockstep: bool,
    ) -> anyhow::Result<Vec<StagePlan>> {
        stages(
            profile,
            camera,
            &rig,
            Path::new("/bin-dir"),
            &["--prefix".into(), "p_".into()],
            Path::new("run.log"),
            lockstep,
        )
    }

    fn no_rig() -> RigArgs {
        RigArgs {
            rig_config: None,
            replay: None,
            dry_run: true,
        }
    }

    /// The sim profile starts the binaries of `softarm::pipeline::STAGES` (which `softarm bench`
    /// and the integration tests start as the launcher does) in that order.
    #[test]
    fn sim_profile_starts_the_seven_stages_with_camera_sim() {
        let s = plan(Profile::Sim, None, no_rig(), false).expect("plan");
        let programs: Vec<_> = s.iter().map(|s| s.program.clone()).collect();
        let binaries: Vec<_> = softarm::pipeline::STAGES
            .iter()
            .map(|b| Path::new("/bin-dir").join(b))
            .collect();
        assert_eq!(programs, binaries);
        let names: Vec<_> = s.iter().map(|s| s.name).collect();
        assert_eq!(names[..6], softarm::pipeline::STAGES[..6]);
        assert_eq!(names[6], "camera");
        assert_eq!(s[6].program, Path::new("/bin-dir/camera-sim"));
        assert_eq!(s[0].args, ["--prefix", "p_", "--log", "run.log"]);
        // Real time: pressure-io (only it) watches the launcher's heartbeat; lockstep: not.
        let watch = |s: &StagePlan| s.args.iter().any(|a| a == "--launcher-heartbeat-ms");
        assert_eq!(
            s.iter()
                .filter(|s| watch(s))
                .map(|s| s.name)
                .collect::<Vec<_>>(),
            ["pressure-io"]
        );
        assert!(
            s[2].args
                .ends_with(&["--launcher-heartbeat-ms".into(), "100".into()])
        );
        let l = plan(Profile::Sim, None, no_rig(), true).expect("plan");
        assert!(!l.iter().any(watch));
    }

    #[test]
    fn rig_profile_has_no_rig_sim_and_a_serial_pressure_io_and_the_rig_files_camera() {
        let rig = RigArgs {
            rig_config: Some("my-rig.toml".into()),
            ..no_rig()
        };
        // my-rig.toml does not exist: the rig file is read, and its error names it.
        let e = plan(Profile::Rig, None, rig, false).expect_err("missing file");
        assert!(format!("{e:#}").contains("my-rig.toml"), "{e:#}");
        let s = plan(Profile::Rig, None, no_rig(), false).expect("plan");
        let names: Vec<_> = s.iter().map(|s| s.name).collect();
        assert_eq!(
            names,
            [
                "recorder",
                "pressure-io",
                "feedforward",
                "smc",
                "estimator",
                "camera"
            ]
        );
        assert!(s[1].args.ends_with(&["--backend".into(), "serial".into()]));
        assert_eq!(s[5].program, Path::new("/bin-dir/camera-udp"));
        assert!(
            plan(Profile::Rig, None, no_rig(), true).is_err(),
            "no lockstep on the rig"
        );
    }

    #[test]
    fn camera_flag_swaps_the_camera_process() {
        let s = plan(Profile::Sim, Some("udp"), no_rig(), false).expect("plan");
        assert_eq!(s[6].program, Path::new("/bin-dir/camera-udp"));
        let s = plan(Profile::Sim, Some("/opt/my-camera"), no_rig(), true).expect("plan");
        assert_eq!(s[6].program, Path::new("/opt/my-camera"));
        assert!(!s[6].restartable, "no restarts in lockstep");
        assert!(
            plan(Profile::Sim, Some("replay"), no_rig(), true).is_err(),
            "replay needs a file"
        );
        let rig = RigArgs {
            replay: Some("old.log".into()),
            ..no_rig()
        };
        let s = plan(Profile::Sim, Some("replay"), rig, true).expect("plan");
        assert!(s[6].args.ends_with(&["--replay".into(), "old.log".into()]));
        assert!(
            plan(Profile::Sim, Some("udp"), no_rig(), true).is_err(),
            "udp is real time"
        );
    }

    #[test]
    fn dry_run_lists_every_stage_as_a_command_line() {
        let s = plan(Profile::Sim, None, no_rig(), false).expect("plan");
        let env = [("SOFTARM_IOX2_PREFIX".into(), "p_".into())];
        let text = dry_run(&s, &env, &CpuPlan::Off, false);
        assert!(text.contains("SOFTARM_IOX2_PREFIX=p_"));
        assert!(text.contains("7. camera: /bin-dir/camera-sim --prefix p_  (restarted on a crash)  [executable not found]"), "{text}");
        // A placement shows as the taskset(1) line that does the same.
        let placed = dry_run(&s, &env, &"3:0-2".parse().expect("plan"), false);
        assert!(
            placed.contains("7. camera: taskset -c 3 /bin-dir/camera-sim"),
            "{placed}"
        );
        assert!(
            placed.contains("2. rig-sim: taskset -c 0-2 /bin-dir/rig-sim"),
            "{placed}"
        );
    }

    /// `--dry-run` names the camera and valve settings a run will use, with their values: the
    /// simulated camera's rate and the rig file's `[camera_udp]` and `[serial]` tables.
    #[test]
    fn dry_run_lists_the_camera_and_serial_settings() {
        let params = softarm::config::Params::default_arm();
        let mut camera = params.camera.clone();
        camera.rate_hz = 60.0;
        let sim = settings_listing(Profile::Sim, None, &no_rig(), &camera).expect("sim");
        assert!(
            sim.contains("  camera sim: [camera] of the plant's parameters\n"),
            "{sim}"
        );
        assert!(sim.contains("    rate_hz = 60.0\n"), "{sim}");
        assert!(sim.contains("no serial link"), "{sim}");
        let rig = settings_listing(Profile::Rig, None, &no_rig(), &camera).expect("rig");
        let file = RigSettings::load_or_default(None).expect("rig.toml");
        for want in [
            "  camera udp: [camera_udp] of launch/rig.toml (compiled in)\n".to_string(),
            format!("    bind = \"{}\"\n", file.camera_udp.bind),
            "  valves: serial, [serial] of launch/rig.toml (compiled in)\n".to_string(),
            format!("    device = \"{}\"\n", file.serial.device),
            format!("    baud = {}\n", file.serial.baud),
        ] {
            assert!(rig.contains(&want), "{want:?} missing in\n{rig}");
        }
        assert!(!rig.contains("rate_hz"), "{rig}");
        let v4l = settings_listing(Profile::Rig, Some("v4l"), &no_rig(), &camera).expect("v4l");
        assert!(
            v4l.contains(&format!("    device = \"{}\"\n", file.camera_v4l.device)),
            "{v4l}"
        );
    }
}
