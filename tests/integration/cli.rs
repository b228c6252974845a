//! The `softarm` command as a user runs it: plant, simulate, report, export, and its errors.

use std::path::PathBuf;

use crate::harness::{softarm, softarm_ok};

fn temp_dir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("softarm-cli-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("temp dir");
    d
}

/// `softarm plant --json -` settles the straight holding pressures near the start pose.
#[test]
fn plant_command_settles_and_prints_json() {
    let out = softarm_ok([
        "plant",
        "--pressures",
        "150000,150000,150000,150000,150000,150000",
        "--duration",
        "8",
        "--json",
        "-",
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
        "plant",
        "--config",
        cfg.to_str().unwrap_or_default(),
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

/// `softarm` run in `dir` with `args`; its output.
fn softarm_in(dir: &std::path::Path, args: &[&str]) -> std::process::Output {
    std::process::Command::new(crate::harness::bin_dir().join("softarm"))
        .args(args)
        .current_dir(dir)
        .output()
        .expect("running softarm")
}

/// A copy of the compiled-in `reach` scenario with its target moved to `to`.
fn reach_with_target(dir: &std::path::Path, to: &str) -> PathBuf {
    let text = softarm::scenario::Scenario::load_named("reach")
        .map(|s| std::fs::read_to_string(crate::harness::workspace_root().join(&s.source)))
        .expect("reach")
        .expect("reach.toml");
    let path = dir.join("far.toml");
    std::fs::write(
        &path,
        text.replace("to_m = [0.16, 0.0, 0.53]", &format!("to_m = {to}")),
    )
    .expect("write scenario");
    path
}

/// Issue 15, item 7: a scenario with an unreachable waypoint (z = 5.7 m, far below what the
/// arm reaches; or above the mount) is refused at load by `simulate`, by a pipeline stage and
/// by the launcher, naming the waypoint and why, before anything runs.
#[test]
fn unreachable_scenario_is_refused_at_load_naming_the_waypoint() {
    let dir = temp_dir("far");
    for (to, why) in [
        ("[0.16, 0.0, 5.7]", "farther than the arm can reach"),
        ("[0.0, 0.0, -0.1]", "above the mount"),
    ] {
        let file = reach_with_target(&dir, to);
        let f = file.to_str().unwrap_or_default();
        let named = |err: &str| {
            assert!(
                err.contains("far.toml")
                    && err.contains("`trajectory.segments[0].to_m`")
                    && err.contains("unreachable")
                    && err.contains(why),
                "{to}: {err}"
            );
        };
        let out = softarm(["simulate", "--scenario", f]);
        assert!(!out.status.success());
        named(&String::from_utf8_lossy(&out.stderr));
        let prefix = format!("softarm_far_{}_", std::process::id());
        for (program, extra) in [
            ("feedforward", vec!["--clock", "lockstep"]),
            ("softarm-launch", vec!["--lockstep"]),
        ] {
            let mut args = vec!["--scenario", f, "--prefix", &prefix];
            args.extend(extra);
            let out = std::process::Command::new(crate::harness::bin_dir().join(program))
                .args(&args)
                .output()
                .expect("running the program");
            assert!(!out.status.success(), "{program} accepted {to}");
            named(&String::from_utf8_lossy(&out.stderr));
        }
        let _ = softarm::services::cleanup_prefix(&prefix);
    }
    let _ = std::fs::remove_dir_all(dir);
}

/// Issue 15, item 7: `--duration` must be a number of seconds > 0, wherever it exists (the
/// launcher, the pipeline's stages, `softarm plant`), with an error naming the value: a
/// negative one no longer reads as an unknown flag.
#[test]
fn duration_must_be_positive_everywhere() {
    for d in ["-1", "0", "nan"] {
        for program in ["softarm-launch", "smc"] {
            let out = std::process::Command::new(crate::harness::bin_dir().join(program))
                .args(["--duration", d])
                .output()
                .expect("running the program");
            let err = String::from_utf8_lossy(&out.stderr);
            assert!(!out.status.success(), "{program} --duration {d}");
            assert!(
                err.contains("--duration") && err.contains("> 0") && err.contains(d),
                "{program} --duration {d}: {err}"
            );
        }
        let out = softarm(["plant", "--pressures", "0,0,0,0,0,0", "--duration", d]);
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success());
        assert!(
            err.contains("--duration must be in (0, 3600]"),
            "{d}: {err}"
        );
    }
}

/// Issue 15, item 7: `-` is standard output for every output flag (`plant --csv`,
/// `simulate --json` and `--log`, `export --csv`); no file named `-` is created, and what
/// would have gone to standard output beside it goes to standard error.
#[test]
fn dash_means_standard_output_for_every_output_flag() {
    let dir = temp_dir("dash");
    let out = softarm_in(
        &dir,
        &[
            "plant",
            "--pressures",
            "150000,150000,150000,150000,150000,150000",
            "--duration",
            "0.01",
            "--csv",
            "-",
        ],
    );
    assert!(out.status.success());
    let csv = String::from_utf8_lossy(&out.stdout);
    assert!(csv.starts_with("t_s,tip_x_m"), "{csv}");
    assert_eq!(csv.lines().count(), 1 + 10);
    assert!(String::from_utf8_lossy(&out.stderr).contains("after 0.010 s"));

    let out = softarm_in(&dir, &["simulate", "--scenario", "reach", "--json", "-"]);
    assert!(out.status.success());
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("JSON on stdout");
    assert_eq!(v["scenario"], "reach");
    assert!(String::from_utf8_lossy(&out.stderr).contains("| reach | ideal | default |"));

    let out = softarm_in(&dir, &["simulate", "--scenario", "reach", "--log", "-"]);
    assert!(out.status.success());
    let log = softarm::record::parse_log(&out.stdout).expect("a log on stdout");
    assert_eq!(log.ticks().count(), 4001);
    let path = dir.join("run.log");
    std::fs::write(&path, &out.stdout).expect("write");
    let out = softarm_in(
        &dir,
        &["export", path.to_str().unwrap_or_default(), "--csv", "-"],
    );
    assert!(out.status.success());
    assert_eq!(
        String::from_utf8_lossy(&out.stdout).lines().count(),
        1 + 4001
    );

    let out = softarm_in(
        &dir,
        &[
            "simulate",
            "--scenario",
            "reach",
            "--json",
            "-",
            "--log",
            "-",
        ],
    );
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("both name standard output"));
    assert!(!dir.join("-").exists(), "a file named `-` was created");
    let _ = std::fs::remove_dir_all(dir);
}

/// Issue 15, item 6: 4 bytes flipped at 100 kB of the 2.1 MB log of `simulate --scenario
/// reach-disturbed` (6001 ticks) lose one tick, not the 5721 after it (the reader stopped
/// there before): the reader resumes at the next record, and `export` says where the damage
/// was.
#[test]
fn damaged_simulate_log_loses_one_tick_and_says_where() {
    let dir = temp_dir("damage");
    let path = dir.join("run.log");
    softarm_ok([
        "simulate",
        "--scenario",
        "reach-disturbed",
        "--log",
        path.to_str().unwrap_or_default(),
    ]);
    let mut bytes = std::fs::read(&path).expect("log");
    assert!(bytes.len() > 2_000_000, "{} bytes", bytes.len());
    for b in &mut bytes[100_000..100_004] {
        *b ^= 0xff;
    }
    std::fs::write(&path, &bytes).expect("write");
    let out = softarm_ok(["export", path.to_str().unwrap_or_default(), "--csv", "-"]);
    let rows = String::from_utf8_lossy(&out.stdout).lines().count() - 1;
    let err = String::from_utf8_lossy(&out.stderr);
    assert!((5999..=6000).contains(&rows), "{rows} rows; {err}");
    let log = softarm::record::read_log(&path).expect("damaged log");
    let [span] = log.damaged[..] else {
        panic!("not one damaged span: {:?}", log.damaged);
    };
    assert!(
        span.offset <= 100_000 && span.offset + span.len >= 100_004 && span.len < 1_000,
        "{span:?}"
    );
    assert!(
        err.contains("skipped 1 damaged stretch") && err.contains(&span.to_string()),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(dir);
}

/// The arguments of a quick sweep: two draws of reach on the PCC plant.
fn quick_sweep(extra: &[&str]) -> Vec<String> {
    let mut a: Vec<String> = [
        "robustness",
        "--draws",
        "2",
        "--scenarios",
        "reach",
        "--plants",
        "pcc",
        "--seed",
        "5",
    ]
    .iter()
    .map(ToString::to_string)
    .collect();
    a.extend(extra.iter().map(ToString::to_string));
    a
}

/// `softarm robustness`: a quick sweep writes the JSON schema and the table; the same
/// command gives the same JSON byte for byte whatever `--jobs`; the parts of `--shard 1/2` and
/// `--shard 2/2`, merged, give the unsharded JSON and table byte for byte; `--draw K` re-runs
/// one draw and prints its parameters.
#[test]
fn robustness_sweep_is_deterministic_and_shards_merge_to_the_unsharded_run() {
    let dir = temp_dir("robust");
    let path = |n: &str| dir.join(n).display().to_string();
    let a = softarm_ok(quick_sweep(&["--jobs", "2", "--json", &path("a.json")]));
    let text = std::fs::read_to_string(dir.join("a.json")).expect("a.json");
    let v: serde_json::Value = serde_json::from_str(&text).expect("json");
    assert_eq!(v["draws"], 2, "{v}");
    let failures = v["failures"].as_u64().expect("failures");
    let reach = &v["scenarios"]["reach"];
    assert_eq!(reach["failures"].as_u64(), Some(failures), "{v}");
    assert_eq!(reach["runs"], 2, "{v}");
    for key in ["p50_mean_abs_m", "p95_mean_abs_m"] {
        // A number (a metre figure), or null only when a run stopped.
        assert!(
            reach[key].as_f64().is_some_and(|m| m > 0.0 && m < 1.0) || failures > 0,
            "{key}: {v}"
        );
    }
    assert_eq!(
        v["failed"].as_array().map(Vec::len),
        Some(failures as usize),
        "{v}"
    );
    let table = String::from_utf8_lossy(&a.stdout).to_string();
    assert!(
        table.contains("| scenario | plant | runs | p50 mean (mm)"),
        "{table}"
    );
    assert!(table.contains("| reach | pcc | 2 |"), "{table}");

    softarm_ok(quick_sweep(&["--jobs", "1", "--json", &path("b.json")]));
    let again = std::fs::read_to_string(dir.join("b.json")).expect("b.json");
    assert!(again == text, "another --jobs changed the JSON");

    let parts = path("parts");
    for shard in ["2/2", "1/2"] {
        let out = softarm_ok(quick_sweep(&["--shard", shard, "--out", &parts]));
        assert!(
            String::from_utf8_lossy(&out.stdout).contains("1 draws, 1 runs written"),
            "{}",
            String::from_utf8_lossy(&out.stdout)
        );
    }
    let merged = softarm_ok(["robustness", "merge", &parts, "--json", &path("m.json")]);
    let m = std::fs::read_to_string(dir.join("m.json")).expect("m.json");
    assert!(m == text, "merged:\n{m}\nunsharded:\n{text}");
    assert_eq!(String::from_utf8_lossy(&merged.stdout), table);

    let one = softarm_ok(quick_sweep(&["--draw", "1"]));
    let out = String::from_utf8_lossy(&one.stdout);
    assert!(
        out.contains("draw 1 of seed 5") && out.contains("elastic_modulus_factor"),
        "{out}"
    );
    assert!(out.contains("reach on pcc: mean "), "{out}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// Bad flags of `softarm robustness` are refused with a message saying what is wrong, never a
/// panic.
#[test]
fn robustness_refuses_bad_flags() {
    let dir = temp_dir("robust-bad");
    let out_dir = dir.join("o").display().to_string();
    let empty = dir.join("empty");
    std::fs::create_dir_all(&empty).expect("empty dir");
    let empty = empty.display().to_string();
    let cases: Vec<(Vec<String>, &str)> = vec![
        (
            quick_sweep(&["--shard", "0/2", "--out", &out_dir]),
            "1 <= I <= N",
        ),
        (
            quick_sweep(&["--shard", "3/2", "--out", &out_dir]),
            "1 <= I <= N",
        ),
        (quick_sweep(&["--shard", "1/2"]), "--out"),
        (
            vec!["robustness".into(), "--draws".into(), "0".into()],
            "at least 1 draw",
        ),
        (
            vec![
                "robustness".into(),
                "--scenarios".into(),
                "reach,orbit".into(),
            ],
            "unknown scenario `orbit`",
        ),
        (
            vec!["robustness".into(), "--plants".into(), "rod".into()],
            "unknown plant `rod`",
        ),
        (quick_sweep(&["--draw", "2"]), "draws 0..2"),
        (
            vec!["robustness".into(), "merge".into(), empty.clone()],
            "no part-I-of-N.json",
        ),
    ];
    for (args, needle) in cases {
        let out = softarm(&args);
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{args:?} was accepted");
        assert!(
            err.contains(needle) && !err.contains("panicked"),
            "{args:?}: {err}"
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}
