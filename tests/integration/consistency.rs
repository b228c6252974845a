//! Issue 16, items 7 and 8: the command line as a user meets it. `--json` takes a FILE (or `-`)
//! everywhere; a command offers only the flags it uses; internal presets are refused; the
//! launcher takes `--preset`; logs piped to a file have no colour codes; `softarm config show`
//! prints settings that load back; the launcher's `--dry-run` shows the camera and serial
//! settings.

use std::process::Command;

use crate::harness::{Run, bin_dir, softarm, softarm_ok};
use crate::launcher::{LAUNCH, launch_to_end, launcher_args};

fn text(out: &std::process::Output) -> String {
    String::from_utf8_lossy(&out.stdout).to_string()
}

fn err(out: &std::process::Output) -> String {
    String::from_utf8_lossy(&out.stderr).to_string()
}

fn temp_dir(tag: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("softarm-consistency-{tag}-{}", std::process::id()));
    std::fs::create_dir_all(&d).expect("temp dir");
    d
}

/// The launcher binary with `args`, to its end.
fn launcher(args: &[&str]) -> std::process::Output {
    Command::new(bin_dir().join("softarm-launch"))
        .arg("--bin-dir")
        .arg(bin_dir())
        .args(args)
        .output()
        .expect("running softarm-launch")
}

/// Every `--json` of every command takes a value (FILE or `-`), and `plant --json FILE` writes
/// the file and still prints its summary.
#[test]
fn json_takes_a_file_or_dash_everywhere() {
    for cmd in [
        &["plant"][..],
        &["simulate"],
        &["bench"],
        &["margins"],
        &["robustness"],
        &["identify"],
        &["echo"],
    ] {
        let mut a = cmd.to_vec();
        a.push("--help");
        let help = text(&softarm_ok(&a));
        let line = help
            .lines()
            .find(|l| l.trim_start().starts_with("--json"))
            .unwrap_or_else(|| panic!("{cmd:?} has no --json:\n{help}"));
        assert!(
            line.contains("--json <"),
            "{cmd:?}: `{line}` takes no value"
        );
    }
    let dir = temp_dir("json");
    let file = dir.join("plant.json");
    let out = softarm_ok([
        "plant",
        "--pressures",
        "150000,150000,150000,150000,150000,150000",
        "--duration",
        "0.05",
        "--json",
        file.to_str().unwrap_or_default(),
    ]);
    assert!(text(&out).contains("after 0.050 s"), "{}", text(&out));
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&file).expect("the JSON file"))
            .expect("JSON");
    assert_eq!(v["pressures_pa"].as_array().map(Vec::len), Some(6), "{v}");
    let _ = std::fs::remove_dir_all(dir);
}

/// `--config`, `--plant-config` and `--plant` are offered only by the commands that use them;
/// `export` and `cleanup` refuse them as unknown; `simulate` takes them after its name.
#[test]
fn parameter_flags_are_offered_only_where_used() {
    for cmd in ["export", "cleanup", "report-table", "list", "echo", "hz"] {
        let help = text(&softarm_ok([cmd, "--help"]));
        for flag in ["--config", "--plant-config", "--plant "] {
            assert!(
                !help.contains(flag),
                "`softarm {cmd}` offers {flag}:\n{help}"
            );
        }
    }
    let out = softarm(["export", "run.log", "--csv", "-", "--config", "arm.toml"]);
    assert!(!out.status.success());
    assert!(
        err(&out).contains("unexpected argument '--config'"),
        "{}",
        err(&out)
    );
    let out = softarm(["cleanup", "--prefix", "x_", "--config", "arm.toml"]);
    assert!(!out.status.success());
    assert!(
        err(&out).contains("unexpected argument '--config'"),
        "{}",
        err(&out)
    );
    for cmd in ["plant", "simulate", "margins", "bench", "robustness"] {
        let help = text(&softarm_ok([cmd, "--help"]));
        for flag in [
            "--config <FILE>",
            "--plant-config <FILE>",
            "--plant <MODEL>",
        ] {
            assert!(help.contains(flag), "`softarm {cmd}` lacks {flag}:\n{help}");
        }
    }
    for cmd in ["report", "top", "identify"] {
        let help = text(&softarm_ok([cmd, "--help"]));
        assert!(help.contains("--config <FILE>"), "{cmd}:\n{help}");
        assert!(!help.contains("--plant-config"), "{cmd}:\n{help}");
    }
}

/// The presets the controller switches to by itself are refused by `simulate` and the
/// launcher, naming the run presets; the launcher hands `--preset` to every stage.
#[test]
fn internal_presets_are_refused_and_the_launcher_takes_preset() {
    for preset in ["contact", "blocked"] {
        let out = softarm(["simulate", "--scenario", "reach", "--preset", preset]);
        assert!(!out.status.success());
        assert!(
            err(&out).contains(&format!("preset `{preset}` is internal"))
                && err(&out).contains("the run presets are default, paper"),
            "{}",
            err(&out)
        );
        let out = launcher(&["--dry-run", "--preset", preset]);
        assert!(!out.status.success());
        assert!(
            err(&out).contains(&format!("preset `{preset}` is internal")),
            "{}",
            err(&out)
        );
    }
    let out = launcher(&["--dry-run", "--preset", "paper"]);
    assert!(out.status.success(), "{}", err(&out));
    let listing = text(&out);
    let stages: Vec<&str> = listing
        .lines()
        .filter(|l| l.trim_start().starts_with(|c: char| c.is_ascii_digit()))
        .collect();
    assert_eq!(stages.len(), 7, "{listing}");
    for s in stages {
        assert!(s.contains(" --preset paper"), "{s}");
    }
    let help = text(&softarm_ok(["simulate", "--help"]));
    assert!(help.contains("--preset <default|paper>"), "{help}");
}

/// The launcher's `--dry-run` shows the settings the camera and the valves will use: the
/// simulated camera's table (with `--camera-rate`), and in the rig profile the UDP camera's and
/// the serial link's tables of the rig file.
#[test]
fn dry_run_shows_the_camera_and_serial_settings() {
    let out = launcher(&["--dry-run", "--camera-rate", "60"]);
    assert!(out.status.success(), "{}", err(&out));
    let sim = text(&out);
    assert!(
        sim.contains("  camera sim: [camera] of the plant's parameters\n"),
        "{sim}"
    );
    assert!(sim.contains("    rate_hz = 60.0\n"), "{sim}");
    assert!(sim.contains("no serial link"), "{sim}");
    let dir = temp_dir("rig");
    let rig = dir.join("rig.toml");
    let toml = softarm::rig::config::DEFAULT_RIG_TOML
        .replace("device = \"/dev/ttyACM0\"", "device = \"/dev/ttyUSB7\"")
        .replace("baud = 921600", "baud = 460800");
    std::fs::write(&rig, toml).expect("write");
    let out = launcher(&[
        "--dry-run",
        "--profile",
        "rig",
        "--rig-config",
        rig.to_str().unwrap_or_default(),
    ]);
    assert!(out.status.success(), "{}", err(&out));
    let listing = text(&out);
    for want in [
        format!("  camera udp: [camera_udp] of {}\n", rig.display()),
        "    bind = \"127.0.0.1:9870\"\n".to_string(),
        format!("  valves: serial, [serial] of {}\n", rig.display()),
        "    device = \"/dev/ttyUSB7\"\n".to_string(),
        "    baud = 460800\n".to_string(),
    ] {
        assert!(listing.contains(&want), "{want:?} missing in\n{listing}");
    }
    let _ = std::fs::remove_dir_all(dir);
}

/// `softarm config show` prints the effective settings as TOML that loads back equal: the
/// defaults, a changed file, the plant's side with `--plant`, and the controller settings.
#[test]
fn config_show_round_trips() {
    use softarm::config::{Params, PlantModel};
    use softarm::control::ControlConfig;
    let dir = temp_dir("show");
    let arm = dir.join("arm.toml");
    std::fs::write(
        &arm,
        softarm::config::DEFAULT_ARM_TOML.replace("p_max_pa = 1.2e6", "p_max_pa = 1.05e6"),
    )
    .expect("write");
    let shown = text(&softarm_ok([
        "config",
        "show",
        "--config",
        arm.to_str().unwrap_or_default(),
    ]));
    assert!(
        shown.starts_with(&format!(
            "# softarm config show params: {}\n",
            arm.display()
        )),
        "{shown}"
    );
    let path = dir.join("shown.toml");
    std::fs::write(&path, &shown).expect("write");
    let back = Params::load(&path).expect("the shown file loads");
    assert_eq!(back, Params::load(&arm).expect("the given file"));
    assert_eq!(back.arm.p_max_pa, 1.05e6);
    // It is a file `--config` takes.
    softarm_ok([
        "plant",
        "--config",
        path.to_str().unwrap_or_default(),
        "--pressures",
        "0,0,0,0,0,0",
        "--duration",
        "0.01",
    ]);
    let defaults = text(&softarm_ok(["config", "show"]));
    let back = Params::from_toml_str(&defaults, &path).expect("defaults load");
    assert_eq!(back, Params::default_arm());
    let plant = text(&softarm_ok([
        "config", "show", "plant", "--plant", "cosserat",
    ]));
    let back = Params::from_toml_str(&plant, &path).expect("plant loads");
    assert_eq!(back.plant.model, PlantModel::Cosserat);
    let control = text(&softarm_ok(["config", "show", "control"]));
    let back = ControlConfig::from_toml_str(&control, &path).expect("control loads");
    assert_eq!(back, ControlConfig::default_control());
    let _ = std::fs::remove_dir_all(dir);
}

/// The stages' and the launcher's logs, piped (not a terminal), carry no ANSI escape: a log
/// file reads as plain text. The log is there (INFO lines of the stages).
#[test]
fn piped_logs_have_no_colour_codes() {
    let mut run = Run::new("nocolour");
    let log = run.dir.join("run.log");
    let args = launcher_args(&run, &log, &["--lockstep", "--duration", "0.2"]);
    launch_to_end(&mut run, &args);
    let stderr = run.stderr(LAUNCH);
    assert!(stderr.contains(" INFO "), "no log lines:\n{stderr}");
    assert!(
        !stderr.contains('\u{1b}'),
        "colour codes in a piped log:\n{stderr}"
    );
}
