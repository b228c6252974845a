//! `softarm identify` as a lab runs it: an excitation run on a plant whose parameters differ
//! from the configuration, the fit, and the identified file back in `--config`; and its errors.

use std::path::{Path, PathBuf};

use crate::harness::{softarm, softarm_ok, workspace_root};

fn temp_dir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("softarm-identify-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("temp dir");
    d
}

fn s(p: &Path) -> String {
    p.display().to_string()
}

/// launch/arm.toml with the modulus +15 %, the chamber area -10 %, the chamber angles moved by
/// +3, -2 and +3 deg and the lag 30 ms -> 45 ms: the "real" arm.
fn mismatched_plant(dir: &Path) -> PathBuf {
    let text = std::fs::read_to_string(workspace_root().join("launch/arm.toml")).expect("arm.toml");
    let mut out = text.clone();
    for (from, to) in [
        ("elastic_modulus_pa = 0.6e6", "elastic_modulus_pa = 0.69e6"),
        ("chamber_area_m2 = 3.14e-4", "chamber_area_m2 = 2.826e-4"),
        (
            "chamber_angles_deg = [90.0, 210.0, 330.0]",
            "chamber_angles_deg = [93.0, 208.0, 333.0]",
        ),
        ("lag_s = 0.03 ", "lag_s = 0.045 "),
    ] {
        assert!(out.contains(from), "launch/arm.toml has no `{from}`");
        out = out.replace(from, to);
    }
    let path = dir.join("real-arm.toml");
    std::fs::write(&path, out).expect("write plant config");
    path
}

/// [`mismatched_plant`] with, besides, the PCC plant's damping alpha 5 -> 7.5 1/s and beta
/// 6 -> 4.5 ms, and static offsets of the six chambers (`[plant] pressure_offsets_pa`).
fn damped_offset_plant(dir: &Path) -> PathBuf {
    let path = mismatched_plant(dir);
    let mut out = std::fs::read_to_string(&path).expect("plant config");
    for (from, to) in [
        (
            "damping_mass_rate_per_s = 5.0 ",
            "damping_mass_rate_per_s = 7.5 ",
        ),
        (
            "damping_stiffness_time_s = 0.006 ",
            "pressure_offsets_pa = [8.0e3, -5.0e3, 3.0e3, -6.0e3, 4.0e3, 10.0e3]\ndamping_stiffness_time_s = 0.0045 ",
        ),
    ] {
        assert!(out.contains(from), "launch/arm.toml has no `{from}`");
        out = out.replacen(from, to, 1);
    }
    let path = dir.join("real-damped-offset-arm.toml");
    std::fs::write(&path, out).expect("write plant config");
    path
}

/// The true offsets of [`damped_offset_plant`], Pa.
const TRUE_OFFSETS_PA: [f64; 6] = [8.0e3, -5.0e3, 3.0e3, -6.0e3, 4.0e3, 10.0e3];

fn short_scenario() -> String {
    s(&workspace_root().join("launch/scenarios/identify-short.toml"))
}

/// The excitation run's log on the plant of `plant_config` (None: the nominal arm).
fn excite(dir: &Path, name: &str, plant_config: Option<&Path>) -> PathBuf {
    excite_on(dir, name, plant_config, None)
}

/// [`excite`] on the plant model `plant` (None: the file's, "pcc").
fn excite_on(dir: &Path, name: &str, plant_config: Option<&Path>, plant: Option<&str>) -> PathBuf {
    let log = dir.join(name);
    let mut args = vec![
        "simulate".to_string(),
        "--scenario".into(),
        short_scenario(),
    ];
    if let Some(p) = plant_config {
        args.extend(["--plant-config".into(), s(p)]);
    }
    if let Some(p) = plant {
        args.extend(["--plant".into(), p.into()]);
    }
    args.extend(["--log".into(), s(&log)]);
    softarm_ok(&args);
    log
}

fn value(v: &serde_json::Value, table: &str, key: &str) -> f64 {
    v[table]["params"]
        .as_array()
        .expect("params")
        .iter()
        .find(|e| e["key"] == key)
        .and_then(|e| e["value"].as_f64())
        .unwrap_or_else(|| panic!("{key} missing in {v}"))
}

/// The tip where `softarm plant` settles under `pressures` on the arm of `config`, m.
/// `softarm identify LOG --out OUT --json DIR/identified.json --mass-kg 2.5` and any `extra`
/// flags; the run's output and the JSON report.
fn identify(
    dir: &Path,
    log: &Path,
    out_toml: &Path,
    extra: &[&str],
) -> (std::process::Output, serde_json::Value) {
    let json = dir.join("identified.json");
    let mut args = vec![
        "identify".to_string(),
        s(log),
        "--out".into(),
        s(out_toml),
        "--json".into(),
        s(&json),
        "--mass-kg".into(),
        "2.5".into(),
    ];
    args.extend(extra.iter().map(|a| a.to_string()));
    let out = softarm_ok(&args);
    let v = serde_json::from_str(&std::fs::read_to_string(&json).expect("json")).expect("parse");
    (out, v)
}

fn settled_tip(config: &Path, pressures: &str) -> [f64; 3] {
    let out = softarm_ok([
        "plant",
        "--config",
        &s(config),
        "--pressures",
        pressures,
        "--duration",
        "8",
        "--json",
        "-",
    ]);
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("json");
    let t = v["tip"].as_array().expect("tip");
    [0, 1, 2].map(|a| t[a].as_f64().expect("coordinate"))
}

/// The reach-ff errors (`errors` of `simulate --json`: whole run and settled hold, m) on the
/// plant of `real` (model `plant`) with the controller's file `config` (None: the nominal).
fn reach_ff(config: Option<&Path>, real: &Path, plant: &str) -> serde_json::Value {
    let mut args = vec!["simulate".to_string()];
    if let Some(c) = config {
        args.extend(["--config".into(), s(c)]);
    }
    args.extend(
        [
            "--plant-config",
            &s(real),
            "--plant",
            plant,
            "--scenario",
            "reach-ff",
            "--json",
            "-",
        ]
        .map(String::from),
    );
    let out = softarm_ok(&args);
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("json");
    v["errors"].clone()
}

fn error_m(e: &serde_json::Value, window: &str, axis: &str, stat: &str) -> f64 {
    e[window][axis][stat]
        .as_f64()
        .unwrap_or_else(|| panic!("{window}.{axis}.{stat} missing in {e}"))
}

/// The feedforward alone (reach-ff) with the identified file reaches within 10 mm: the mean
/// |error| of x and z over the run and their peak over the final hold; the nominal file misses
/// by more than 30 mm (mean x over the run).
fn assert_reach_ff_within_10_mm(identified: &Path, real: &Path, plant: &str) {
    let id = reach_ff(Some(identified), real, plant);
    for axis in ["x", "z"] {
        let mean = error_m(&id, "whole", axis, "mean_abs");
        let peak = error_m(&id, "settled", axis, "peak_abs");
        assert!(
            mean <= 0.010,
            "{plant}: reach-ff {axis} mean {mean} m: {id}"
        );
        assert!(
            peak <= 0.010,
            "{plant}: reach-ff {axis} settled peak {peak} m: {id}"
        );
    }
    let nominal = reach_ff(None, real, plant);
    let x = error_m(&nominal, "whole", "x", "mean_abs");
    assert!(
        x > 0.030,
        "{plant}: the nominal file's reach-ff x mean {x} m: {nominal}"
    );
}

/// The controller model's tip errors (`[fitted, held_out]`, each identified and the physical
/// values alone) of an identify JSON report.
fn controller_model_held_out(v: &serde_json::Value) -> (f64, f64) {
    let h = &v["controller_model"]["held_out"];
    (
        h[0]["max_m"].as_f64().expect("max"),
        h[1]["max_m"].as_f64().expect("max"),
    )
}

fn distance(a: [f64; 3], b: [f64; 3]) -> f64 {
    (0..3).map(|i| (a[i] - b[i]).powi(2)).sum::<f64>().sqrt()
}

/// simulate -> identify -> the file: on the PCC plant with a known mismatch the fit recovers
/// the modulus, the chamber area and the lag within 5 % and the chamber angles within 1 deg;
/// the file loads with --config, and its arm settles where the real one does under a pattern
/// that was not in the excitation.
#[test]
fn identify_recovers_a_mismatched_pcc_arm_and_the_file_plugs_into_config() {
    let dir = temp_dir("recover");
    let real = mismatched_plant(&dir);
    let log = excite(&dir, "excite.log", Some(&real));
    let out_toml = dir.join("identified.toml");
    let report = dir.join("report");
    let (out, v) = identify(&dir, &log, &out_toml, &["--report", &s(&report)]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("95 % interval"), "{stdout}");
    let rel = |got: f64, truth: f64| ((got - truth) / truth).abs();
    let e = value(&v, "statics", "arm.elastic_modulus_pa");
    let a = value(&v, "statics", "arm.chamber_area_m2");
    let lag = value(&v, "actuator", "actuator.lag_s");
    assert!(rel(e, 0.69e6) < 0.05, "modulus {e}");
    assert!(rel(a, 2.826e-4) < 0.05, "chamber area {a}");
    assert!(rel(lag, 0.045) < 0.05, "lag {lag}");
    for (j, truth) in [93.0, 208.0, 333.0].iter().enumerate() {
        let b = value(&v, "statics", &format!("arm.chamber_angles_deg[{j}]"));
        assert!(
            (b - truth).abs() < 1.0,
            "angle {j}: {b} deg against {truth}"
        );
    }
    // Held-out holds: predicted within 5 mm, where the given configuration misses by > 1 cm.
    let held = &v["statics"]["held_out"];
    assert!(held[0]["max_m"].as_f64().expect("max") < 5e-3, "{held}");
    assert!(held[1]["max_m"].as_f64().expect("max") > 1e-2, "{held}");
    for png in ["identify-tips.png", "identify-residuals.png"] {
        let len = std::fs::metadata(report.join(png))
            .map(|m| m.len())
            .unwrap_or(0);
        assert!(len > 1000, "{png}: {len} bytes");
    }
    // The file plugs into --config: a pattern outside the excitation's grid settles within
    // 2 mm of the real arm on the identified file, not on the nominal one.
    let pattern = "120000,260000,180000,220000,100000,240000";
    let truth = settled_tip(&real, pattern);
    let identified = settled_tip(&out_toml, pattern);
    let nominal = settled_tip(&workspace_root().join("launch/arm.toml"), pattern);
    assert!(
        distance(identified, truth) < 2e-3,
        "{identified:?} vs {truth:?}"
    );
    assert!(distance(nominal, truth) > 1e-2, "{nominal:?} vs {truth:?}");
    // The controller's own model (n = 2, lumped masses) with the fitted effective parameters
    // predicts the held-out holds within 5 mm (with the physical values alone: centimetres),
    // and its feedforward alone reaches within 10 mm.
    let (id_max, physical_max) = controller_model_held_out(&v);
    assert!(
        id_max < 5e-3 && physical_max > 1e-2,
        "{id_max} {physical_max}"
    );
    assert_reach_ff_within_10_mm(&out_toml, &real, "pcc");
    // And the closed loop runs on it.
    softarm_ok([
        "simulate",
        "--config",
        &s(&out_toml),
        "--plant-config",
        &s(&real),
        "--scenario",
        "reach",
    ]);
    let _ = std::fs::remove_dir_all(&dir);
}

/// simulate -> identify on the PCC plant whose damping (alpha, beta) and chamber offsets also
/// differ from the configuration: the fit recovers alpha and beta within 10 % from the steps
/// and the chirp (through the identified lag), and every offset within 2 kPa from the holds;
/// the file carries them under launch/arm.toml's keys (the simulated arm's `[plant]`, the
/// controller's `[arm.controller_model]`), and the feedforward alone reaches within 10 mm
/// with them and misses the final hold by millimetres more in z without the controller's
/// offsets.
#[test]
fn identify_recovers_damping_and_chamber_offsets_on_the_pcc_plant() {
    let dir = temp_dir("damping");
    let real = damped_offset_plant(&dir);
    let log = excite(&dir, "excite.log", Some(&real));
    let out_toml = dir.join("identified.toml");
    let (_, v) = identify(&dir, &log, &out_toml, &[]);
    let rel = |got: f64, truth: f64| ((got - truth) / truth).abs();
    let alpha = value(&v, "damping", "plant.damping_mass_rate_per_s");
    let beta = value(&v, "damping", "plant.damping_stiffness_time_s");
    assert!(rel(alpha, 7.5) < 0.10, "alpha {alpha}");
    assert!(rel(beta, 0.0045) < 0.10, "beta {beta}");
    let mut offsets = [0.0; 6];
    for (j, (o, truth)) in offsets.iter_mut().zip(TRUE_OFFSETS_PA).enumerate() {
        *o = value(
            &v,
            "statics",
            &format!("arm.controller_model.pressure_offsets_pa[{j}]"),
        );
        assert!(
            (*o - truth).abs() < 2.0e3,
            "offset {j}: {o} Pa against {truth}"
        );
    }
    // The modulus and the lag are still recovered beside them.
    assert!(
        rel(value(&v, "statics", "arm.elastic_modulus_pa"), 0.69e6) < 0.05,
        "{v}"
    );
    assert!(
        rel(value(&v, "actuator", "actuator.lag_s"), 0.045) < 0.05,
        "{v}"
    );
    // The file: the same keys as launch/arm.toml.
    let file = softarm::config::Params::load(&out_toml).expect("the identified file loads");
    assert_eq!(file.plant.damping_mass_rate_per_s, alpha);
    assert_eq!(file.plant.damping_stiffness_time_s, beta);
    assert_eq!(
        file.plant.pressure_offsets_pa.as_deref(),
        Some(&offsets[..])
    );
    let own = file
        .arm
        .controller_model
        .as_ref()
        .expect("[arm.controller_model]");
    assert_eq!(own.pressure_offsets_pa.as_deref(), Some(&offsets[..]));
    // The feedforward applies the offsets: within 10 mm with them; the same file without the
    // controller's offsets misses by more.
    assert_reach_ff_within_10_mm(&out_toml, &real, "pcc");
    let text = std::fs::read_to_string(&out_toml).expect("identified file");
    let (head, tail) = text
        .split_once("\n[arm.controller_model]\n")
        .expect("the table in the file");
    let (table, rest) = tail.split_once("\n[").expect("a table after it");
    let without: String = table
        .lines()
        .filter(|l| !l.starts_with("pressure_offsets_pa"))
        .collect::<Vec<_>>()
        .join("\n");
    let no_offsets = dir.join("identified-no-offsets.toml");
    std::fs::write(
        &no_offsets,
        format!("{head}\n[arm.controller_model]\n{without}\n\n[{rest}"),
    )
    .expect("write");
    let check = softarm::config::Params::load(&no_offsets).expect("loads");
    assert!(
        check
            .arm
            .controller_model
            .is_some_and(|c| c.pressure_offsets_pa.is_none())
    );
    let with = reach_ff(Some(&out_toml), &real, "pcc");
    let without = reach_ff(Some(&no_offsets), &real, "pcc");
    // The offsets' common modes stretch the arm: without them the final hold misses in z
    // by millimetres more; in x the lumped model's own error (a few mm) dominates either way.
    let settled = |e: &serde_json::Value, a: &str| error_m(e, "settled", a, "peak_abs");
    eprintln!(
        "reach-ff settled peaks x/z: with the offsets {:.2}/{:.2} mm, without {:.2}/{:.2} mm",
        settled(&with, "x") * 1e3,
        settled(&with, "z") * 1e3,
        settled(&without, "x") * 1e3,
        settled(&without, "z") * 1e3
    );
    assert!(
        settled(&without, "z") > settled(&with, "z") + 2.0e-3,
        "with {with}; without {without}"
    );
    let norm = |e: &serde_json::Value| settled(e, "x").hypot(settled(e, "z"));
    assert!(
        norm(&without) > norm(&with),
        "with {with}; without {without}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// The full excitation, launch/scenarios/identify.toml, on the same arm as
/// [`identify_recovers_damping_and_chamber_offsets_on_the_pcc_plant`]: its one dynamic
/// segment (the 12 s after the last settled hold: the return to 150 kPa and nine 0.1 MPa
/// steps, no chirp) determines both alpha and beta, within 2 % (noiseless: 0.005 % and
/// 0.23 %), and the identified damping replays the tip's motion far closer than the given.
/// Both used to be fitted from the given pair at once, and the solver's first step took beta
/// past the searched range, where it was kept as not determined (alpha -1.1 %).
#[test]
fn identify_determines_beta_on_the_full_excitation_run() {
    let dir = temp_dir("damping-full");
    let real = damped_offset_plant(&dir);
    let log = dir.join("excite-full.log");
    let scenario = workspace_root().join("launch/scenarios/identify.toml");
    softarm_ok([
        "simulate",
        "--scenario",
        &s(&scenario),
        "--plant-config",
        &s(&real),
        "--log",
        &s(&log),
    ]);
    let (_, v) = identify(&dir, &log, &dir.join("identified.toml"), &[]);
    let damping = &v["damping"];
    assert_eq!(
        damping["windows"].as_array().map(Vec::len),
        Some(1),
        "{damping}"
    );
    assert_eq!(
        damping["not_identifiable"].as_array().map(Vec::len),
        Some(0),
        "{damping}"
    );
    for (key, truth) in [
        ("plant.damping_mass_rate_per_s", 7.5),
        ("plant.damping_stiffness_time_s", 0.0045),
    ] {
        let e = damping["params"]
            .as_array()
            .and_then(|p| p.iter().find(|e| e["key"] == key))
            .unwrap_or_else(|| panic!("{key} missing in {damping}"));
        assert_eq!(e["identified"], true, "{e}");
        let got = value(&v, "damping", key);
        assert!(
            ((got - truth) / truth).abs() < 0.02,
            "{key}: {got} against {truth}"
        );
    }
    let rms = |k: usize| damping["rms_m"][k].as_f64().expect("rms");
    assert!(rms(0) < 0.05 * rms(1), "{damping}");
    // The offsets are still recovered beside them.
    for (j, truth) in TRUE_OFFSETS_PA.iter().enumerate() {
        let o = value(
            &v,
            "statics",
            &format!("arm.controller_model.pressure_offsets_pa[{j}]"),
        );
        assert!(
            (o - truth).abs() < 1.0e3,
            "offset {j}: {o} Pa against {truth}"
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// On the independent rod (the Cosserat plant) with the same mismatch: the identified
/// file's controller model predicts the held-out holds within 5 mm and reach-ff, the
/// feedforward alone, misses by at most 10 mm (the nominal file: more than 30 mm).
#[test]
fn identified_file_brings_reach_ff_within_10_mm_on_the_rod() {
    let dir = temp_dir("rod");
    let real = mismatched_plant(&dir);
    let log = excite_on(&dir, "excite.log", Some(&real), Some("cosserat"));
    let out_toml = dir.join("identified.toml");
    let (_, v) = identify(&dir, &log, &out_toml, &[]);
    let held = &v["statics"]["held_out"];
    assert!(held[0]["max_m"].as_f64().expect("max") < 5e-3, "{held}");
    let (id_max, physical_max) = controller_model_held_out(&v);
    assert!(
        id_max < 5e-3 && physical_max > 1e-2,
        "{id_max} {physical_max}"
    );
    // The PCC plant's beta fitted to the rod's motion (not a motion of the PCC plant) runs to
    // the top of its searched range: kept, and named as such.
    let why = v["damping"]["not_identifiable"].to_string();
    assert!(
        why.contains("plant.damping_stiffness_time_s") && why.contains("upper bound"),
        "{why}"
    );
    assert_reach_ff_within_10_mm(&out_toml, &real, "cosserat");
    let _ = std::fs::remove_dir_all(&dir);
}

/// launch/arm.toml with the valves' lag `lag` (s, a key of the file as written, e.g. "0.04")
/// and rate limit `rate` (Pa/s, e.g. "6.0e6"): the "real" arm's valves.
fn valve_plant(dir: &Path, name: &str, lag: &str, rate: &str) -> PathBuf {
    let text = std::fs::read_to_string(workspace_root().join("launch/arm.toml")).expect("arm.toml");
    let mut out = text.clone();
    for (from, to) in [
        ("lag_s = 0.03 ", format!("lag_s = {lag} ")),
        (
            "rate_limit_pa_per_s = 1.0e7 ",
            format!("rate_limit_pa_per_s = {rate} "),
        ),
    ] {
        assert!(out.contains(from), "launch/arm.toml has no `{from}`");
        out = out.replace(from, &to);
    }
    let path = dir.join(name);
    std::fs::write(&path, out).expect("write plant config");
    path
}

/// The actuator's estimate `key` of an identify JSON report.
fn actuator_estimate<'a>(v: &'a serde_json::Value, key: &str) -> &'a serde_json::Value {
    v["actuator"]["params"]
        .as_array()
        .expect("params")
        .iter()
        .find(|e| e["key"] == key)
        .unwrap_or_else(|| panic!("{key} missing in {v}"))
}

/// simulate -> identify on the PCC plant whose valves are slower than the configuration's
/// (rate limit 10 -> 6 MPa/s, lag 30 -> 40 ms): the common-mode steps of the excitation reach
/// the rate limit, and the fit recovers it and the lag within 5 %, each identified with a 95 %
/// interval. Valves faster than the steps can show (40 MPa/s: the steps ask for at most
/// 0.5 MPa / 30 ms = 17 MPa/s) leave the rate limit not identified and named, set to the
/// chambers' fastest slope (a lower bound above the given 10 MPa/s, below the truth), and the
/// lag is still recovered.
#[test]
fn identify_recovers_the_valves_rate_limit_and_lag_on_the_pcc_plant() {
    let dir = temp_dir("valves");
    let slow = valve_plant(&dir, "slow-valves.toml", "0.04", "6.0e6");
    let fast = valve_plant(&dir, "fast-valves.toml", "0.03", "4.0e7");
    let rel = |got: f64, truth: f64| ((got - truth) / truth).abs();
    for (real, lag_true, rate_true) in [(&slow, 0.04, 6.0e6), (&fast, 0.03, 4.0e7)] {
        let log = excite(&dir, "excite.log", Some(real));
        let (out, v) = identify(&dir, &log, &dir.join("identified.toml"), &[]);
        let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
        let lag = actuator_estimate(&v, "actuator.lag_s");
        let rate = actuator_estimate(&v, "actuator.rate_limit_pa_per_s");
        let num = |e: &serde_json::Value, k: &str| e[k].as_f64().unwrap_or(f64::NAN);
        eprintln!(
            "valves {lag_true} s, {rate_true} Pa/s: lag {} +- {} s, rate limit {} +- {} Pa/s",
            num(lag, "value"),
            num(lag, "ci95"),
            num(rate, "value"),
            num(rate, "ci95")
        );
        assert!(lag["identified"] == true, "{lag}");
        assert!(rel(num(lag, "value"), lag_true) < 0.05, "{lag}");
        assert!(num(lag, "ci95") < 0.05 * lag_true, "{lag}");
        if rate_true < 1e7 {
            assert!(rate["identified"] == true, "{rate}");
            assert!(rel(num(rate, "value"), rate_true) < 0.05, "{rate}");
            assert!(num(rate, "ci95") < 0.05 * rate_true, "{rate}");
            assert!(
                !stdout.contains("kept from --config: actuator.rate_limit_pa_per_s"),
                "{stdout}"
            );
        } else {
            assert!(rate["identified"] == false, "{rate}");
            let value = num(rate, "value");
            assert!(value > 1e7 && value < rate_true, "{rate}");
            assert!(
                stdout.contains("kept from --config: actuator.rate_limit_pa_per_s: not reached"),
                "{stdout}"
            );
            let kept = v["kept"].to_string();
            assert!(kept.contains("lower bound"), "{kept}");
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}

fn refused(args: &[String], needle: &str) {
    let out = softarm(args);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "accepted: {args:?}");
    assert!(
        err.contains(needle),
        "{args:?}: expected `{needle}` in: {err}"
    );
    assert!(!err.contains("panicked"), "{err}");
}

/// Bad input: a cut log, logs of two different arms, a run without excitation, a mass of 0.
#[test]
fn identify_refuses_cut_mixed_and_unexciting_logs() {
    let dir = temp_dir("bad");
    let real = mismatched_plant(&dir);
    let nominal_log = excite(&dir, "nominal.log", None);
    let real_log = excite(&dir, "real.log", Some(&real));
    let out = s(&dir.join("out.toml"));
    // Cut: the last record loses its end.
    let bytes = std::fs::read(&nominal_log).expect("log");
    let cut = dir.join("cut.log");
    std::fs::write(&cut, &bytes[..bytes.len() - 100]).expect("write");
    refused(
        &["identify".into(), s(&cut), "--out".into(), out.clone()],
        "cut short",
    );
    // Mixed arms.
    refused(
        &[
            "identify".into(),
            s(&nominal_log),
            s(&real_log),
            "--out".into(),
            out.clone(),
        ],
        "not of one arm",
    );
    // No excitation: the feedforward's reach, one hold.
    let ff = dir.join("reach-ff.log");
    softarm_ok(["simulate", "--scenario", "reach-ff", "--log", &s(&ff)]);
    refused(
        &["identify".into(), s(&ff), "--out".into(), out.clone()],
        "too little excitation",
    );
    refused(
        &[
            "identify".into(),
            s(&real_log),
            "--out".into(),
            out.clone(),
            "--mass-kg".into(),
            "0".into(),
        ],
        "--mass-kg",
    );
    assert!(!Path::new(&out).exists(), "a refused identify wrote {out}");
    let _ = std::fs::remove_dir_all(&dir);
}
