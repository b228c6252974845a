//! The `softarm` command as a user runs it: plant, simulate, report, export, and its errors.

use std::path::PathBuf;

use crate::harness::{softarm, softarm_ok};

fn temp_dir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("softarm-cli-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("temp dir");
    d
}

/// `softarm plant --json` settles the straight holding pressures near the start pose.
#[test]
fn plant_command_settles_and_prints_json() {
    let out = softarm_ok([
        "plant",
        "--pressures",
        "150000,150000,150000,150000,150000,150000",
        "--duration",
        "8",
        "--json",
    ]);
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("json");
    let tip = v["tip"].as_array().expect("tip");
    let z = tip[2].as_f64().expect("z");
    assert!(
        tip[0].as_f64().expect("x").abs() < 1e-6 && (0.54..0.58).contains(&z),
        "{v}"
    );
    assert_eq!(v["settled"], serde_json::Value::Bool(true), "{v}");
    assert_eq!(v["pressures_pa"].as_array().map(|a| a.len()), Some(6));
}

/// Bad input is refused with a message naming what is wrong, never a panic.
#[test]
fn plant_command_refuses_bad_input() {
    let out = softarm(["plant", "--pressures", "1,2,3", "--duration", "1"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("6 comma-separated values"));
    let out = softarm(["plant", "--pressures", "0,0,0,0,0,2e6", "--duration", "1"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("chamber 6"));
    let dir = temp_dir("badcfg");
    let cfg = dir.join("arm.toml");
    std::fs::write(
        &cfg,
        softarm::config::DEFAULT_ARM_TOML.replace("p_max_pa = 1.2e6", "p_max_pa = -1.0"),
    )
    .expect("write");
    let out = softarm([
        "--config",
        cfg.to_str().unwrap_or_default(),
        "plant",
        "--pressures",
        "0,0,0,0,0,0",
    ]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("arm.toml") && err.contains("arm.p_max_pa"),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(dir);
}

/// `softarm simulate --json` writes the documented record, the same on every run, and
/// `--log` then `report` and `export` work on its log.
#[test]
fn simulate_is_deterministic_and_its_log_reports_and_exports() {
    let dir = temp_dir("sim");
    let (a, b, log) = (dir.join("a.json"), dir.join("b.json"), dir.join("run.log"));
    for (json, with_log) in [(&a, true), (&b, false)] {
        let mut args = vec![
            "simulate",
            "--scenario",
            "reach",
            "--sensing",
            "camera",
            "--json",
            json.to_str().unwrap_or_default(),
        ];
        if with_log {
            args.extend(["--log", log.to_str().unwrap_or_default()]);
        }
        let out = softarm_ok(&args);
        assert!(String::from_utf8_lossy(&out.stdout).contains("| reach | camera | default |"));
    }
    let ja = std::fs::read_to_string(&a).expect("json a");
    assert_eq!(
        ja,
        std::fs::read_to_string(&b).expect("json b"),
        "same seed, same JSON"
    );
    let v: serde_json::Value = serde_json::from_str(&ja).expect("json");
    for key in [
        "scenario",
        "sensing",
        "preset",
        "seed",
        "duration_s",
        "paper",
        "max_pressure_pa",
        "saturated_fraction",
        "chatter_rms_pa",
    ] {
        assert!(v.get(key).is_some(), "missing {key}: {v}");
    }
    for w in ["whole", "settled"] {
        for ax in ["x", "y", "z"] {
            for s in ["mean_abs", "peak_abs"] {
                assert!(
                    v["errors"][w][ax][s].as_f64().is_some(),
                    "errors.{w}.{ax}.{s}"
                );
            }
        }
    }
    let out_dir = dir.join("report");
    softarm_ok([
        "report",
        log.to_str().unwrap_or_default(),
        "--out",
        out_dir.to_str().unwrap_or_default(),
    ]);
    for f in [
        "shape.png",
        "curvature.png",
        "tip.png",
        "error.png",
        "report.md",
    ] {
        assert!(out_dir.join(f).exists(), "{f}");
    }
    let csv = dir.join("run.csv");
    softarm_ok([
        "export",
        log.to_str().unwrap_or_default(),
        "--csv",
        csv.to_str().unwrap_or_default(),
    ]);
    let text = std::fs::read_to_string(&csv).expect("csv");
    // Header + one row per tick of the 4 s run at 1 kHz.
    assert_eq!(text.lines().count(), 1 + 4001);
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn simulate_refuses_unknown_scenarios_and_presets() {
    let out = softarm(["simulate", "--scenario", "nowhere"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("unknown scenario `nowhere`"));
    let out = softarm(["simulate", "--scenario", "reach", "--preset", "fast"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("unknown preset `fast`"));
}
