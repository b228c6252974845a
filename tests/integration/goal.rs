//! Commands from outside: `python/goal_client.py` (the example of launch/README.md, "Commands
//! from outside") drives a lockstep launcher run of launch/scenarios/external.toml through its
//! goals with the `iceoryx2` PyPI package, and the recorder's log shows the true tip at each
//! accepted goal and the setpoint never stepping, while the goal beyond the arm's reach was
//! refused with its reason. Skipped, with the reason printed, when `python3 -c "import
//! iceoryx2"` fails; with `CI` set that is a failure instead.

use std::path::PathBuf;
use std::time::Duration;

use softarm::msg::{GoalStatus, Setpoint};
use softarm::record::{Record, read_log};

use crate::harness::{Run, skip_without_python_iceoryx2, workspace_root};
use crate::launcher::{launcher_args, launcher_output, spawn_launcher};

const CLIENT: &str = "tests/integration/python/goal_client.py";

/// The README's example is the tested client, character for character.
#[test]
fn readme_goal_example_is_the_tested_client() {
    let root = workspace_root();
    let client = std::fs::read_to_string(root.join(CLIENT)).expect("the client");
    let readme = std::fs::read_to_string(root.join("launch/README.md")).expect("the README");
    assert!(
        readme.contains(&format!("```python\n{client}```")),
        "launch/README.md must show {CLIENT} verbatim in a python code block"
    );
}

fn json_lines(lines: &[String]) -> Vec<serde_json::Value> {
    lines
        .iter()
        .filter(|l| l.starts_with('{'))
        .map(|l| serde_json::from_str(l).expect("a JSON line"))
        .collect()
}

fn target(v: &serde_json::Value) -> [f64; 3] {
    let t: Vec<f64> = v["target_m"]
        .as_array()
        .expect("target_m")
        .iter()
        .filter_map(serde_json::Value::as_f64)
        .collect();
    [t[0], t[1], t[2]]
}

/// |a - b|, m.
fn dist(a: [f64; 3], b: [f64; 3]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y) * (x - y))
        .sum::<f64>()
        .sqrt()
}

#[test]
fn python_client_drives_an_external_run_through_its_goals() {
    if skip_without_python_iceoryx2() {
        return;
    }
    let mut run = Run::new("goal");
    let log = run.dir.join("run.log");
    let scenario = workspace_root().join("launch/scenarios/external.toml");
    let args = launcher_args(
        &run,
        &log,
        &[
            "--lockstep",
            "--scenario",
            &scenario.display().to_string(),
            "--duration",
            "25",
        ],
    );
    spawn_launcher(&mut run, &args);
    let script = workspace_root().join(CLIENT);
    run.spawn(
        "python",
        &PathBuf::from("python3"),
        &[script.display().to_string()],
        &[],
    );
    launcher_output(&mut run, Duration::from_secs(300));
    let out = json_lines(&run.stdout_to_end("python", Duration::from_secs(10)));
    let statuses: Vec<_> = out.iter().filter(|v| v["event"] == "status").collect();
    assert_eq!(statuses.len(), 4, "a status per goal: {out:?}");
    let accepted: Vec<bool> = statuses
        .iter()
        .map(|s| s["accepted"].as_bool().expect("accepted"))
        .collect();
    assert_eq!(accepted, [true, true, false, true], "{statuses:?}");
    // The third goal is beyond the arm's reach: refused, saying so.
    assert_eq!(
        statuses[2]["reason"].as_u64(),
        Some(u64::from(GoalStatus::REASON_OUTSIDE_WORKSPACE)),
        "{:?}",
        statuses[2]
    );
    assert_eq!(statuses[2]["why"], "outside the workspace");
    for s in statuses.iter().filter(|s| s["accepted"] == true) {
        assert_eq!(s["reason"].as_u64(), Some(0), "{s:?}");
    }
    // The client saw its estimate settle at every accepted goal.
    let reached: Vec<_> = out.iter().filter(|v| v["event"] == "reached").collect();
    assert_eq!(reached.len(), 3, "{out:?}");
    for r in &reached {
        assert!(r["error_m"].as_f64().expect("error_m") < 0.01, "{r:?}");
    }

    // Independent evidence: the recorder's true tip and setpoints.
    let contents = read_log(&log).expect("the recorder's log");
    let mut rig = Vec::new();
    let mut setpoints: Vec<Setpoint> = Vec::new();
    for r in &contents.records {
        match r {
            Record::Rig(s) => rig.push(*s),
            Record::Setpoint(s) => setpoints.push(*s),
            _ => {}
        }
    }
    setpoints.sort_by_key(|s| s.t_setpoint_ns);
    setpoints.dedup_by_key(|s| s.t_setpoint_ns);
    assert!(rig.len() > 1000 && setpoints.len() > 1000);
    for s in statuses.iter().filter(|s| s["accepted"] == true) {
        let goal = target(s);
        let arrival = s["t_arrival_ns"].as_u64().expect("t_arrival_ns");
        let settled = arrival + 500_000_000;
        let tip = rig
            .iter()
            .find(|r| r.t_ns >= settled)
            .expect("the run lasted past the settling");
        let err = dist(tip.tip_position_m, goal);
        assert!(
            err < 0.01,
            "true tip {err} m from {goal:?} 0.5 s after arrival"
        );
        let sp = setpoints
            .iter()
            .find(|p| p.t_setpoint_ns == arrival)
            .expect("the setpoint of the arrival tick");
        assert!(dist(sp.x_d_m, goal) < 1e-9, "{sp:?}");
    }
    // Rate-limited, never a step: 0.15 m/s of external.toml at 1 ms ticks.
    for w in setpoints.windows(2) {
        let dt = (w[1].t_setpoint_ns - w[0].t_setpoint_ns) as f64 * 1e-9;
        let v = dist(w[1].x_d_m, w[0].x_d_m) / dt;
        assert!(v <= 0.15 + 1e-6, "{v} m/s at {}", w[1].t_setpoint_ns);
    }
    // Nothing moved toward the refused goal: the setpoints stay within the arm's reach.
    assert!(setpoints.iter().all(|p| dist(p.x_d_m, [0.0; 3]) < 0.6));
}
