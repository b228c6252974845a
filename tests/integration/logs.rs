//! Run logs as a user meets them: a lockstep recorder's log exported with its flags, recorded
//! decimated, read after damage, and its error table for a run too short to settle.

use std::path::{Path, PathBuf};
use std::time::Duration;

use softarm::pipeline::replay;
use softarm::record::read_log;
use softarm::sim::TickRecord;

use crate::harness::{READY_TIMEOUT, Run, STAGES, lockstep_args, softarm_ok};

/// A lockstep run of `reach` shortened to 0.5 s through every stage, the recorder with
/// `recorder_extra`; the run (its directory holds the log) and the log's path.
fn lockstep_run(tag: &str, recorder_extra: &[&str]) -> (Run, PathBuf) {
    let mut run = Run::new(tag);
    let log = run.dir.join("run.log");
    let mut args = lockstep_args(&run, "reach");
    args.extend(["--duration".into(), "0.5".into()]);
    for name in STAGES {
        let mut a = args.clone();
        if name == "recorder" {
            a.extend(["--log".into(), log.display().to_string()]);
            a.extend(recorder_extra.iter().map(ToString::to_string));
        }
        run.start(name, &a, READY_TIMEOUT);
    }
    run.wait_all_ok(Duration::from_secs(300));
    (run, log)
}

/// `softarm export LOG --csv -`: (stdout, stderr).
fn export_to_stdout(log: &Path) -> (String, String) {
    let out = softarm_ok(["export", log.to_str().unwrap_or_default(), "--csv", "-"]);
    (
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// The CSV's header and its rows.
fn table(csv: &str) -> (Vec<String>, Vec<Vec<String>>) {
    let mut lines = csv.lines();
    let header = lines
        .next()
        .unwrap_or_default()
        .split(',')
        .map(str::to_string)
        .collect();
    let rows = lines
        .map(|l| l.split(',').map(str::to_string).collect())
        .collect();
    (header, rows)
}

fn rebuilt(log: &Path) -> Vec<TickRecord> {
    let contents = read_log(log).expect("the recorder's log");
    replay::rebuild(&contents).expect("rebuild").ticks
}

/// Issue 15, item 6: `softarm export` of a recorder's log wrote 0 rows (it looked for the tick
/// records of an in-process log only). Now: one row per scored tick, as `report` rebuilds
/// them, each with the safe-state and fault flags. With `--decimate 10` the recorder keeps one
/// tick in ten of the 1 kHz streams: the log shrinks to under half, and its ticks are exactly
/// those of the full log at every tenth tick. A run shorter than its settled window prints
/// the settled errors as absent (`-`), not 0.
#[test]
fn recorder_log_exports_every_tick_with_flags_and_decimates_to_one_tick_in_ten() {
    let (_full_run, full) = lockstep_run("expf", &[]);
    let (csv, err) = export_to_stdout(&full);
    let (header, rows) = table(&csv);
    // 0.5 s at 1 kHz: ticks 0 ..= 500 of the scored part.
    assert_eq!(rows.len(), 501, "{err}");
    assert!(err.contains("rebuilt 501 ticks"), "{err}");
    for flag in [
        "safe_state",
        "command_safe",
        "estimate_stale",
        "estimate_rejected",
        "unreachable",
        "clamped",
        "stale_command",
        "device_fault",
        "device_fallback",
    ] {
        let c = header
            .iter()
            .position(|h| h == flag)
            .unwrap_or_else(|| panic!("no column {flag}"));
        // A clean lockstep run: never safe, no device, every setpoint reachable.
        if flag != "estimate_stale" && flag != "clamped" {
            assert!(
                rows.iter().all(|r| r[c] == "0"),
                "{flag} set in a clean run"
            );
        }
    }
    let ticks = rebuilt(&full);
    let t = header.iter().position(|h| h == "t_s").expect("t_s");
    let cmd = header
        .iter()
        .position(|h| h == "command_p1_pa")
        .expect("command_p1_pa");
    for (row, tick) in rows.iter().zip(&ticks) {
        assert_eq!(row[t].parse::<f64>().ok(), Some(tick.t_s));
        assert_eq!(row[cmd].parse::<f64>().ok(), Some(tick.command_pa[0]));
    }
    // The settled window of reach starts at 2 s: a 0.5 s run has none.
    let out = softarm_ok(["report-table", full.to_str().unwrap_or_default()]);
    let text = String::from_utf8_lossy(&out.stdout);
    let row = text
        .lines()
        .find(|l| l.starts_with("| reach |"))
        .unwrap_or_else(|| panic!("no table row:\n{text}"));
    let cells: Vec<&str> = row.split('|').map(str::trim).collect();
    // | scenario | sensing | preset | x whole | z whole | x settled | z settled | ...
    assert_eq!((cells[6], cells[7]), ("-/-", "-/-"), "{row}");
    assert_ne!(cells[4], "-/-", "{row}");

    let (_dec_run, decimated) = lockstep_run("expd", &["--decimate", "10"]);
    let (full_len, dec_len) = (
        std::fs::metadata(&full).expect("full log").len(),
        std::fs::metadata(&decimated).expect("decimated log").len(),
    );
    eprintln!("log sizes: full {full_len} bytes, --decimate 10 {dec_len} bytes");
    // The four 1 kHz streams shrink tenfold; the state estimates, which a lockstep estimator
    // publishes every tick (at the camera's rate in real time), are kept whole: 3.59 MB
    // against 1.22 MB when this was written.
    assert!(
        dec_len * 2 < full_len,
        "full {full_len} bytes, decimated {dec_len}"
    );
    let every_tenth: Vec<TickRecord> = ticks
        .iter()
        .enumerate()
        .filter(|(k, _)| k % 10 == 0)
        .map(|(_, t)| t.clone())
        .collect();
    assert_eq!(rebuilt(&decimated), every_tenth);
    let (csv, err) = export_to_stdout(&decimated);
    assert_eq!(table(&csv).1.len(), 51, "{err}");
    assert!(err.contains("one tick in 10"), "{err}");
}

/// Issue 15, item 6: 4 bytes flipped at 100 kB of a recorder's multi-MB log cost the record
/// they hit, not the rest: the reader resumes at the next record and reports the damaged
/// stretch (its offset and length); every scored tick is still exported.
#[test]
fn damaged_recorder_log_loses_only_the_damaged_record() {
    let (run, log) = lockstep_run("dmg", &[]);
    let clean = read_log(&log).expect("clean log");
    let mut bytes = std::fs::read(&log).expect("log bytes");
    assert!(bytes.len() > 2_000_000, "{} bytes", bytes.len());
    for b in &mut bytes[100_000..100_004] {
        *b ^= 0x5a;
    }
    let damaged_path = run.dir.join("damaged.log");
    std::fs::write(&damaged_path, &bytes).expect("write");
    let damaged = read_log(&damaged_path).expect("damaged log");
    assert!(!damaged.tail_cut);
    assert_eq!(damaged.damaged.len(), 1, "{:?}", damaged.damaged);
    let span = damaged.damaged[0];
    assert!(
        span.offset <= 100_000 && span.offset + span.len >= 100_004 && span.len < 1_000,
        "{span:?}"
    );
    let lost = clean.records.len() - damaged.records.len();
    assert!((1..=2).contains(&lost), "{lost} records lost");
    let (csv, err) = export_to_stdout(&damaged_path);
    assert_eq!(table(&csv).1.len(), 501, "{err}");
    assert!(
        err.contains("skipped 1 damaged stretch")
            && err.contains(&format!("{} bytes at offset {}", span.len, span.offset)),
        "{err}"
    );
}
