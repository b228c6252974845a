//! A Python client of the wire format: `python/read_services.py` reads softarm/marker and
//! softarm/command with the `iceoryx2` PyPI package during a lockstep run, using only the
//! layouts of shared/docs/wire-format.md, and what it read must equal the recorder's samples
//! bit for bit. Skipped, with the reason printed, when `python3 -c "import iceoryx2"` fails;
//! with `CI` set that is a failure instead (`harness::skip_without_python_iceoryx2`).

use std::collections::HashMap;
use std::path::PathBuf;
use std::time::Duration;

use softarm::record::{Record, read_log};

use crate::harness::{
    READY_TIMEOUT, Run, STAGES, lockstep_args, skip_without_python_iceoryx2, workspace_root,
};

fn bits(v: &serde_json::Value) -> Vec<u64> {
    v.as_array()
        .map(|a| a.iter().filter_map(serde_json::Value::as_u64).collect())
        .unwrap_or_default()
}

#[test]
fn python_client_reads_markers_and_commands_as_the_recorder_does() {
    if skip_without_python_iceoryx2() {
        return;
    }
    let mut run = Run::new("py");
    let log = run.dir.join("run.log");
    let mut args = lockstep_args(&run, "reach");
    args.extend(["--duration".into(), "0.5".into()]);
    // Every stage in launch order but the camera, which starts after the reader.
    let first: Vec<&str> = STAGES.into_iter().filter(|s| *s != "camera-sim").collect();
    run.start_stages(&first, &args, &log);
    // The reader subscribes before the camera starts, so before tick 0.
    let script = workspace_root().join("tests/integration/python/read_services.py");
    run.spawn(
        "python",
        &PathBuf::from("python3"),
        &[script.display().to_string()],
        &[],
    );
    let deadline = std::time::Instant::now() + READY_TIMEOUT;
    let mut lines = Vec::new();
    while !lines.iter().any(|l: &String| l == "READY python") {
        assert!(
            std::time::Instant::now() < deadline,
            "python reader not ready:\n{}",
            run.stderr("python")
        );
        std::thread::sleep(Duration::from_millis(50));
        lines.extend(run.stdout("python"));
    }
    run.start("camera-sim", &args, READY_TIMEOUT);
    run.wait_all_ok(Duration::from_secs(180));
    lines.extend(run.stdout("python"));

    let contents = read_log(&log).expect("log");
    let mut markers = HashMap::new();
    let mut commands = HashMap::new();
    for r in &contents.records {
        match r {
            Record::Marker(m) => {
                markers.insert(m.seq, *m);
            }
            Record::Command(c) => {
                commands.insert(c.seq, *c);
            }
            _ => {}
        }
    }
    let (mut n_marker, mut n_command) = (0, 0);
    for line in lines.iter().filter(|l| l.starts_with('{')) {
        let v: serde_json::Value = serde_json::from_str(line).expect("a JSON line");
        let seq = v["seq"].as_u64().expect("seq");
        match v["kind"].as_str() {
            Some("marker") => {
                let m = markers.get(&seq).expect("the recorder has this marker");
                let want: Vec<u64> = m.position_m.iter().map(|x| x.to_bits()).collect();
                assert_eq!(bits(&v["position_bits"]), want, "marker {seq}");
                // The "no frame" sentinel reads as null; a real frame (0 included) as its number.
                let frame = (m.frame_seq != softarm::msg::NO_FRAME).then_some(m.frame_seq);
                assert_eq!(v["frame_seq"].as_u64(), frame, "marker {seq}");
                assert_eq!(v["frame_seq"].is_null(), frame.is_none(), "marker {seq}");
                assert_eq!(
                    v["flags"].as_u64(),
                    Some(u64::from(m.flags)),
                    "marker {seq}"
                );
                n_marker += 1;
            }
            Some("command") => {
                let c = commands.get(&seq).expect("the recorder has this command");
                let want: Vec<u64> = c.pressures_pa.iter().map(|x| x.to_bits()).collect();
                assert_eq!(bits(&v["pressure_bits"]), want, "command {seq}");
                assert_eq!(v["t_tick_ns"].as_u64(), Some(c.t_tick_ns), "command {seq}");
                n_command += 1;
            }
            _ => panic!("unexpected line {line}"),
        }
    }
    assert!(
        n_marker >= 10 && n_command >= 10,
        "python read {n_marker} markers and {n_command} commands"
    );
}
