//! `softarm margins` as a user runs it: the table and the JSON of a quick measurement, the
//! same whatever the thread count, and clear errors for bad input.

use crate::harness::{assert_contains_all, softarm, softarm_ok};

/// The quick measurement of the tests: one plant, one pose, one direction, three points.
const QUICK: [&str; 15] = [
    "margins",
    "--plants",
    "pcc",
    "--poses",
    "reach",
    "--directions",
    "x",
    "--points",
    "3",
    "--f-min-hz",
    "1",
    "--f-max-hz",
    "4",
    "--window-s",
    "2",
];

/// One plant, pose and direction with a few points: the table (on standard output, or on
/// standard error with `--json -`) has the loop's row and the JSON its points at the
/// documented frequencies with a finite L; two threads and one give the same JSON.
#[test]
fn margins_prints_the_table_and_the_same_json_on_any_thread_count() {
    let dir = std::env::temp_dir().join(format!("softarm-margins-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("temp dir");
    let file = dir.join("m.json");
    let file_arg = file.to_str().unwrap_or_default();
    let mut a: Vec<&str> = QUICK.to_vec();
    a.extend(["--threads", "2", "--json", file_arg]);
    let out = softarm_ok(&a);
    let table = String::from_utf8_lossy(&out.stdout);
    assert_contains_all(
        &table,
        &[
            "stability margins by stepped-sine injection at the command: 3 points 1-4 Hz, 10000 Pa, windows >= 2 s",
            "| plant | pose | direction | gain margin | phase margin | pass |",
            "| pcc | reach | x | ",
        ],
    );
    let row = table
        .lines()
        .find(|l| l.starts_with("| pcc | reach | x |"))
        .expect("the loop's row");
    assert!(
        row.contains("| pass |") || row.contains("| FAIL |"),
        "{row}"
    );
    let text = std::fs::read_to_string(&file).expect("json written");
    let v: serde_json::Value = serde_json::from_str(&text).expect("json");
    assert_eq!(v["preset"], "default");
    assert_eq!(v["sensing"], "camera");
    let loops = v["loops"].as_array().expect("loops");
    assert_eq!(loops.len(), 1);
    assert_eq!(loops[0]["plant"], "pcc");
    assert_eq!(loops[0]["direction"], "x");
    let points = loops[0]["points"].as_array().expect("points");
    let freqs: Vec<f64> = points
        .iter()
        .map(|p| p["point"]["freq_hz"].as_f64().expect("freq"))
        .collect();
    for (f, nominal) in freqs.iter().zip([1.0, 2.0, 4.0]) {
        assert!((f / nominal - 1.0).abs() < 1e-3, "{freqs:?}");
    }
    for p in points {
        assert!(
            p["point"]["gain_db"].as_f64().is_some_and(f64::is_finite),
            "{p}"
        );
    }
    let vector: Vec<f64> = loops[0]["vector"]
        .as_array()
        .expect("vector")
        .iter()
        .map(|x| x.as_f64().expect("number"))
        .collect();
    let norm: f64 = vector.iter().map(|x| x * x).sum::<f64>().sqrt();
    assert_eq!(vector.len(), 6);
    assert!((norm - 1.0).abs() < 1e-9, "{vector:?}");
    // One thread, JSON on standard output, the table on standard error: the same JSON.
    let mut b: Vec<&str> = QUICK.to_vec();
    b.extend(["--threads", "1", "--json", "-"]);
    let out = softarm_ok(&b);
    assert_eq!(String::from_utf8_lossy(&out.stdout).trim(), text.trim());
    assert!(String::from_utf8_lossy(&out.stderr).contains("| pcc | reach | x | "));
    let _ = std::fs::remove_dir_all(dir);
}

/// Bad input exits non-zero with a message that names what is wrong, never a panic.
#[test]
fn margins_refuses_bad_input() {
    let cases: [(&[&str], &str); 11] = [
        (&["--points", "1"], "number of points must be 2-200"),
        (&["--amplitude-pa=-5"], "amplitude must be above 0"),
        (&["--amplitude-pa", "1e9"], "at most 50000 Pa"),
        (&["--f-min-hz", "0"], "lowest frequency must be positive"),
        (&["--f-max-hz", "400"], "Nyquist"),
        (
            &["--window-s", "0"],
            "the measurement window (--window-s) must be 0.1-1000",
        ),
        (&["--poses", "nowhere"], "unknown pose `nowhere`"),
        (&["--poses", "reach-ff"], "feedforward alone"),
        (&["--poses", "collide"], "obstacles or a disturbance"),
        (&["--preset", "fast"], "unknown preset `fast`"),
        (&["--threads", "0"], "--threads must be at least 1"),
    ];
    for (extra, message) in cases {
        let mut a = vec!["margins"];
        a.extend_from_slice(extra);
        let out = softarm(&a);
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{extra:?} accepted");
        assert!(err.contains(message), "{extra:?}: {err}");
        assert!(!err.contains("panicked"), "{extra:?}: {err}");
    }
    let out = softarm(["margins", "--plants", "beam"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("invalid value 'beam'"));
}
