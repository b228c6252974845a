//! `softarm export`: every tick of a run log as CSV, for MATLAB, Python or a spreadsheet, and
//! (`--mcap`, [`crate::mcap_export`]) the samples of a recorder's log as MCAP.
//!
//! One row per tick, in the order of the log, after one header row that names each column with
//! its unit. A log of `softarm simulate --log` holds its ticks; of a recorder's log (a pipeline
//! run, `softarm-launch` or the stages by hand) the ticks are rebuilt from the samples of every
//! service, as `softarm report` does (`softarm::pipeline::replay`): one row per scored lockstep
//! tick whose rig state, setpoint and command were all recorded, or per real-time command. Numbers are printed in Rust's shortest round-trip form (`{:?}` of an `f64`:
//! `0.56`, `1.0`, `4.5e-5`, `NaN`, `inf`): parsing a field back (Python's `float`, MATLAB's
//! `readmatrix`, C's `strtod`) gives the recorded `f64` bit for bit. Flags are `0` or `1`. Columns, in order
//! (`n` = the log's plant segments, 4 for the simulated plant):
//!
//! | columns | meaning | unit |
//! |---|---|---|
//! | `t_s` | tick time since the trajectory's start | s |
//! | `desired_x_m`, `desired_y_m`, `desired_z_m` | desired tip position X_d | m |
//! | `tip_x_m`, `tip_y_m`, `tip_z_m` | true (measured) tip position | m |
//! | `estimate_x_m`, `estimate_y_m`, `estimate_z_m` | tip estimate the controller used | m |
//! | `command_p1_pa` .. `command_p6_pa` | commanded chamber pressures | Pa (gauge) |
//! | `feedforward_p1_pa` .. `feedforward_p6_pa` | feedforward pressures | Pa (gauge) |
//! | `chamber_p1_pa` .. `chamber_p6_pa` | actual chamber pressures | Pa (gauge) |
//! | `seg1_l_m`, `seg1_ux_rad`, `seg1_uy_rad`, .. `segn_uy_rad` | plant configuration per segment, base first: arc length l and `ux = theta cos phi`, `uy = theta sin phi` | m, rad |
//! | `saturated` | 1 if the command saturated | - |
//! | `contact` | 1 if the feedforward detected contact | - |
//! | `contact_force_x_n`, `contact_force_y_n`, `contact_force_z_n` | total contact force on the plant | N |
//! | `safe_state` | 1 if pressure-io wrote its safe pressures for this tick (`softarm/applied` safe-state flag) | - |
//! | `command_safe` | 1 if the smc sent its safe command (no valid input) | - |
//! | `estimate_stale`, `estimate_rejected` | 1 if the estimate the command used was a prediction without a fresh frame, or its frame was rejected by the innovation gate | - |
//! | `unreachable` | 1 if the feedforward found the setpoint unreachable | - |
//! | `clamped`, `stale_command` | 1 if pressure-io clamped a chamber to a limit, or found the command too old | - |
//! | `device_fault`, `device_fallback` | 1 if the valve controller did not answer, or reported its own fallback | - |
//!
//! The flag columns come from the pipeline's samples; a log of the in-process simulation (no
//! watchdog, no device) has them all 0.
//!
//! Positions are in the base frame: origin at the mount, z down along gravity.

use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use clap::Args;
use softarm::msg::{AppliedPressure, PressureCommand, Setpoint, StateEstimate};
use softarm::pipeline::replay::{self, TickFlags};
use softarm::record::{LogContents, read_log};
use softarm::sim::TickRecord;

/// Whether a flag column is set for a row's [`TickFlags`].
type FlagTest = fn(&TickFlags) -> bool;

/// The flag columns after the contact force: name, and the bit of [`TickFlags`] it shows.
const FLAG_COLUMNS: [(&str, FlagTest); 9] = [
    ("safe_state", |f| {
        f.applied & AppliedPressure::FLAG_SAFE_STATE != 0
    }),
    ("command_safe", |f| {
        f.command & PressureCommand::FLAG_SAFE != 0
    }),
    ("estimate_stale", |f| {
        f.state & StateEstimate::FLAG_STALE != 0
    }),
    ("estimate_rejected", |f| {
        f.state & StateEstimate::FLAG_REJECTED != 0
    }),
    ("unreachable", |f| {
        f.setpoint & Setpoint::FLAG_UNREACHABLE != 0
    }),
    ("clamped", |f| {
        f.applied & AppliedPressure::FLAG_CLAMPED != 0
    }),
    ("stale_command", |f| {
        f.applied & AppliedPressure::FLAG_STALE_COMMAND != 0
    }),
    ("device_fault", |f| {
        f.applied & AppliedPressure::FLAG_DEVICE_FAULT != 0
    }),
    ("device_fallback", |f| {
        f.applied & AppliedPressure::FLAG_DEVICE_FALLBACK != 0
    }),
];

/// The rows of a log: its ticks (rebuilt from the samples for a recorder's log) with the flags
/// of the samples behind each.
#[derive(Debug, Clone)]
pub struct Rows {
    /// The ticks.
    pub ticks: Vec<TickRecord>,
    /// Their flags (all 0 for an in-process simulation's log).
    pub flags: Vec<TickFlags>,
    /// For a recorder's log, the scored ticks left out because a sample was missing.
    pub incomplete: Option<u64>,
}

/// The rows of `log`.
pub fn rows(log: &LogContents) -> anyhow::Result<Rows> {
    if log.pipeline().is_some() {
        let r = replay::rebuild(log).context("rebuilding the ticks from the recorder's samples")?;
        Ok(Rows {
            ticks: r.ticks,
            flags: r.flags,
            incomplete: Some(r.incomplete),
        })
    } else {
        let ticks: Vec<TickRecord> = log.ticks().cloned().collect();
        Ok(Rows {
            flags: vec![TickFlags::default(); ticks.len()],
            ticks,
            incomplete: None,
        })
    }
}

/// Arguments of `softarm export`.
#[derive(Debug, Args)]
#[command(
    after_help = "Columns, in order (n = the log's plant segments, 4 for the simulated plant):
  t_s; desired_{x,y,z}_m; tip_{x,y,z}_m; estimate_{x,y,z}_m;
  command_p1_pa..command_p6_pa; feedforward_p1_pa..feedforward_p6_pa; chamber_p1_pa..chamber_p6_pa;
  seg1_l_m, seg1_ux_rad, seg1_uy_rad, .., segn_uy_rad (base first);
  saturated (0/1); contact (0/1); contact_force_{x,y,z}_n;
  safe_state, command_safe, estimate_stale, estimate_rejected, unreachable, clamped,
  stale_command, device_fault, device_fallback (0/1; 0 in an in-process simulation's log).
A recorder's log (a pipeline run) gives the ticks rebuilt from its samples, as `softarm report`.
Numbers are printed so that they parse back to the recorded values exactly."
)]
pub struct ExportArgs {
    /// The run log (written by `softarm simulate --log` or by the pipeline's recorder).
    #[arg(value_name = "LOG")]
    log: PathBuf,
    /// Output CSV file, or `-` for standard output.
    #[arg(long, value_name = "FILE", required_unless_present = "mcap")]
    csv: Option<PathBuf>,
    /// Output MCAP file (Foxglove, PlotJuggler) of a recorder's log: a channel per service, a
    /// JSON schema per sample type, every recorded sample JSON-encoded with its stamp `t_ns`
    /// as log time (see `softarm::topics` and shared/docs/wire-format.md).
    #[arg(long, value_name = "FILE")]
    mcap: Option<PathBuf>,
}

/// The names of the CSV columns, with their units, for a log of `segments` plant segments.
pub fn columns(segments: usize) -> Vec<String> {
    let mut c = vec!["t_s".to_string()];
    for what in ["desired", "tip", "estimate"] {
        for axis in ["x", "y", "z"] {
            c.push(format!("{what}_{axis}_m"));
        }
    }
    for what in ["command", "feedforward", "chamber"] {
        for j in 1..=6 {
            c.push(format!("{what}_p{j}_pa"));
        }
    }
    for s in 1..=segments {
        c.push(format!("seg{s}_l_m"));
        c.push(format!("seg{s}_ux_rad"));
        c.push(format!("seg{s}_uy_rad"));
    }
    c.push("saturated".into());
    c.push("contact".into());
    for axis in ["x", "y", "z"] {
        c.push(format!("contact_force_{axis}_n"));
    }
    c.extend(FLAG_COLUMNS.iter().map(|(name, _)| (*name).to_string()));
    c
}

/// Checks that every tick of `log` holds `3 * segments` configuration values (a log from
/// another plant, or a damaged one, is an error, not a ragged table); the log's segments.
pub fn check_ticks(log: &LogContents) -> anyhow::Result<usize> {
    let segments = log.header.plant_segments;
    check_segments(segments, log.ticks())?;
    Ok(segments)
}

/// Checks that every one of `ticks` holds `3 * segments` configuration values.
pub fn check_segments<'a>(
    segments: usize,
    ticks: impl IntoIterator<Item = &'a TickRecord>,
) -> anyhow::Result<()> {
    for (k, t) in ticks.into_iter().enumerate() {
        if t.q_plant.len() != 3 * segments {
            bail!(
                "tick {k} (t = {} s) holds {} configuration values, but the log's header says {segments} plant segments (3 values each)",
                t.t_s,
                t.q_plant.len()
            );
        }
    }
    Ok(())
}

fn write_row(w: &mut impl Write, t: &TickRecord, flags: &TickFlags) -> std::io::Result<()> {
    write!(w, "{:?}", t.t_s)?;
    let floats = t
        .desired_m
        .iter()
        .chain(&t.tip_m)
        .chain(&t.estimate_m)
        .chain(&t.command_pa)
        .chain(&t.feedforward_pa)
        .chain(&t.chamber_pa)
        .chain(&t.q_plant);
    for v in floats {
        write!(w, ",{v:?}")?;
    }
    write!(w, ",{},{}", u8::from(t.saturated), u8::from(t.contact))?;
    for v in &t.contact_force_n {
        write!(w, ",{v:?}")?;
    }
    for (_, bit) in &FLAG_COLUMNS {
        write!(w, ",{}", u8::from(bit(flags)))?;
    }
    writeln!(w)
}

/// Writes the log's rows as CSV (header row first) to `w`; returns the rows written.
#[cfg(test)]
pub fn write_csv(w: &mut impl Write, log: &LogContents) -> anyhow::Result<usize> {
    let rows = rows(log)?;
    write_rows(w, log.header.plant_segments, &rows)
}

/// Writes `rows` of a log of `segments` plant segments as CSV (header row first).
pub fn write_rows(w: &mut impl Write, segments: usize, rows: &Rows) -> anyhow::Result<usize> {
    check_segments(segments, &rows.ticks)?;
    writeln!(w, "{}", columns(segments).join(","))?;
    for (t, f) in rows.ticks.iter().zip(&rows.flags) {
        write_row(w, t, f)?;
    }
    w.flush()?;
    Ok(rows.ticks.len())
}

/// The line that says what was read from a log: its records, the damaged stretches skipped
/// (offset and length of each), and whether the tail was cut.
pub fn read_summary(path: &Path, log: &LogContents) -> String {
    let ticks = log.ticks().count();
    let records = log.records.len() + 1;
    let what = if log.pipeline().is_some() {
        let n = log.decimation();
        format!(
            "header + {} samples of a pipeline run{}",
            records - 1,
            if n > 1 {
                format!(", one tick in {n} of the 1 kHz streams")
            } else {
                String::new()
            }
        )
    } else {
        format!("header + {ticks} ticks")
    };
    let mut s = format!("read {records} records ({what}) from {}", path.display());
    let inside = log.damaged_inside();
    if !inside.is_empty() {
        let bytes: u64 = inside.iter().map(|d| d.len).sum();
        let list: Vec<String> = inside.iter().map(ToString::to_string).collect();
        s.push_str(&format!(
            "; skipped {} damaged stretch{} ({bytes} bytes; the records in them are lost, the reader resumed after each): {}",
            inside.len(),
            if inside.len() == 1 { "" } else { "es" },
            list.join(", ")
        ));
    }
    if log.tail_cut {
        let at = log.damaged.last().map_or(0, |d| d.offset);
        s.push_str(&format!(
            "; the tail was cut: the file ends in an incomplete or corrupt record at offset {at}, dropped"
        ));
    } else if inside.is_empty() {
        s.push_str("; the log is complete");
    }
    s
}

/// Reads a log, with the path in the error.
pub fn load(path: &Path) -> anyhow::Result<LogContents> {
    read_log(path).with_context(|| format!("reading log {}", path.display()))
}

/// Runs `softarm export`.
pub fn run(args: &ExportArgs) -> anyhow::Result<()> {
    let log = load(&args.log)?;
    // Standard output may be the CSV: the summary goes to standard error.
    eprintln!("{}", read_summary(&args.log, &log));
    if let Some(csv) = &args.csv {
        let rows = rows(&log)?;
        if let Some(n) = rows.incomplete {
            eprintln!(
                "rebuilt {} ticks from the recorder's samples ({n} incomplete: a sample missing)",
                rows.ticks.len()
            );
        }
        let mut w = softarm::record::create_output(csv, false)
            .with_context(|| format!("creating {}", csv.display()))?;
        let segments = log.header.plant_segments;
        let written = write_rows(&mut w, segments, &rows)
            .with_context(|| format!("writing {}", csv.display()))?;
        if !softarm::record::is_stdout(csv) {
            eprintln!("wrote {written} rows to {}", csv.display());
        }
    }
    if let Some(mcap) = &args.mcap {
        crate::mcap_export::export(&log, mcap)?;
    }
    Ok(())
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use softarm::record::parse_log;

    /// A short real closed-loop run: the reach scenario with its move and hold shortened.
    pub const TINY_SCENARIO: &str = r#"
name = "tiny"
description = "A short reach for the report and export tests."
paper_figure = "Fig. 7"
seed = 7
[controller]
mode = "smc"
feedforward = "static"
[trajectory]
start_m = [0.0, 0.0, 0.56]
[[trajectory.segments]]
kind = "move"
to_m = [0.08, 0.0, 0.55]
duration_s = 0.6
[[trajectory.segments]]
kind = "hold"
duration_s = 0.4
[paper]
condition = "sim"
x = { mean_abs = 0.0024, peak_abs = 0.0064 }
z = { mean_abs = 0.0054, peak_abs = 0.0081 }
"#;

    /// The bytes of the tiny run's log (simulated once per test binary).
    pub fn tiny_log_bytes() -> &'static [u8] {
        static BYTES: std::sync::OnceLock<Vec<u8>> = std::sync::OnceLock::new();
        BYTES.get_or_init(|| {
            let sc =
                softarm::scenario::Scenario::from_toml_str(TINY_SCENARIO, Path::new("tiny.toml"))
                    .expect("tiny scenario");
            let spec =
                softarm::sim::default_spec(sc.clone(), softarm::sim::Sensing::Ideal, "default");
            let result = softarm::sim::run(&spec).expect("tiny run");
            let dir = std::env::temp_dir().join(format!("softarm-tiny-{}", std::process::id()));
            std::fs::create_dir_all(&dir).expect("temp dir");
            let path = dir.join("tiny.log");
            softarm::record::write_run_log(
                &path,
                &sc,
                softarm::sim::Sensing::Ideal,
                "default",
                spec.seed,
                &result.ticks,
            )
            .expect("write log");
            let bytes = std::fs::read(&path).expect("read log");
            let _ = std::fs::remove_dir_all(&dir);
            bytes
        })
    }

    fn parse_csv(text: &str) -> (Vec<String>, Vec<Vec<f64>>) {
        let mut lines = text.lines();
        let header = lines
            .next()
            .expect("header row")
            .split(',')
            .map(str::to_string)
            .collect();
        let rows = lines
            .map(|l| {
                l.split(',')
                    .map(|f| f.parse::<f64>().expect("a number"))
                    .collect()
            })
            .collect();
        (header, rows)
    }

    #[test]
    fn csv_round_trips_every_tick_exactly() {
        let log = parse_log(tiny_log_bytes()).expect("log");
        assert!(!log.tail_cut);
        let mut out = Vec::new();
        let rows = write_csv(&mut out, &log).expect("csv");
        let text = String::from_utf8(out).expect("utf-8");
        let (header, table) = parse_csv(&text);
        let ticks: Vec<&TickRecord> = log.ticks().collect();
        assert_eq!(rows, ticks.len());
        assert_eq!(table.len(), ticks.len());
        assert_eq!(header, columns(4));
        assert_eq!(header.len(), 1 + 9 + 18 + 12 + 2 + 3 + 9);
        let col = |name: &str| header.iter().position(|h| h == name).expect(name);
        for (row, t) in table.iter().zip(&ticks) {
            assert_eq!(row.len(), header.len());
            // Bit-exact: the CSV holds the recorded numbers, not roundings of them.
            assert_eq!(row[col("t_s")].to_bits(), t.t_s.to_bits());
            for a in 0..3 {
                let axis = ["x", "y", "z"][a];
                assert_eq!(row[col(&format!("desired_{axis}_m"))], t.desired_m[a]);
                assert_eq!(row[col(&format!("tip_{axis}_m"))], t.tip_m[a]);
                assert_eq!(row[col(&format!("estimate_{axis}_m"))], t.estimate_m[a]);
                assert_eq!(
                    row[col(&format!("contact_force_{axis}_n"))],
                    t.contact_force_n[a]
                );
            }
            for j in 0..6 {
                let p = j + 1;
                assert_eq!(row[col(&format!("command_p{p}_pa"))], t.command_pa[j]);
                assert_eq!(
                    row[col(&format!("feedforward_p{p}_pa"))],
                    t.feedforward_pa[j]
                );
                assert_eq!(row[col(&format!("chamber_p{p}_pa"))], t.chamber_pa[j]);
            }
            for s in 0..4 {
                let n = s + 1;
                assert_eq!(row[col(&format!("seg{n}_l_m"))], t.q_plant[3 * s]);
                assert_eq!(row[col(&format!("seg{n}_ux_rad"))], t.q_plant[3 * s + 1]);
                assert_eq!(row[col(&format!("seg{n}_uy_rad"))], t.q_plant[3 * s + 2]);
            }
            assert_eq!(row[col("saturated")], f64::from(u8::from(t.saturated)));
            assert_eq!(row[col("contact")], f64::from(u8::from(t.contact)));
            // Every field compared bit for bit, in the documented order.
            let mut expected = vec![t.t_s];
            expected.extend(t.desired_m);
            expected.extend(t.tip_m);
            expected.extend(t.estimate_m);
            expected.extend(t.command_pa);
            expected.extend(t.feedforward_pa);
            expected.extend(t.chamber_pa);
            expected.extend(&t.q_plant);
            expected.push(f64::from(u8::from(t.saturated)));
            expected.push(f64::from(u8::from(t.contact)));
            expected.extend(t.contact_force_n);
            // An in-process run has no safe state, watchdog or device: every flag 0.
            expected.extend([0.0; 9]);
            let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(row), bits(&expected));
        }
    }

    /// Special and extreme numbers survive the CSV too.
    #[test]
    fn extreme_values_round_trip() {
        let mut log = parse_log(tiny_log_bytes()).expect("log");
        let specials = [
            -0.0,
            f64::MIN_POSITIVE,
            5e-324,
            f64::MAX,
            -1e300,
            0.1 + 0.2,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NAN,
        ];
        if let Some(softarm::record::Record::Tick(t)) = log.records.first_mut() {
            t.q_plant[..specials.len()].copy_from_slice(&specials);
        }
        let mut out = Vec::new();
        write_csv(&mut out, &log).expect("csv");
        let text = String::from_utf8(out).expect("utf-8");
        let (header, table) = parse_csv(&text);
        let first = header
            .iter()
            .position(|h| h == "seg1_l_m")
            .expect("seg1_l_m");
        for (k, want) in specials.iter().enumerate() {
            let got = table[0][first + k];
            if want.is_nan() {
                assert!(got.is_nan());
            } else {
                assert_eq!(
                    got.to_bits(),
                    want.to_bits(),
                    "{want:?} came back as {got:?}"
                );
            }
        }
    }

    #[test]
    fn ragged_configuration_is_an_error_not_a_panic() {
        let mut log = parse_log(tiny_log_bytes()).expect("log");
        if let Some(softarm::record::Record::Tick(t)) = log.records.get_mut(3) {
            t.q_plant.pop();
        }
        let err = write_csv(&mut Vec::new(), &log).expect_err("ragged");
        assert!(err.to_string().contains("tick 3"), "{err}");
    }

    /// A lockstep recorder's log of ticks 3000 ..= 3004 (trajectory time 0 to 4 ms) with the
    /// flags of tick 3001 (unreachable setpoint, stale estimate) and 3002 (safe command, safe
    /// state, device fault, clamped), recorded with `every` as its decimation.
    fn recorder_log(every: u32) -> LogContents {
        use softarm::msg::RigState;
        use softarm::record::{LogWriter, PipelineHeader, Record};
        let sc = softarm::scenario::Scenario::from_toml_str(TINY_SCENARIO, Path::new("tiny.toml"))
            .expect("tiny scenario");
        let header = softarm::record::scenario_header(
            "test",
            &sc,
            softarm::sim::Sensing::Camera,
            "default",
            7,
            softarm::msg::PLANT_COORDS / 3,
        );
        let mut w = LogWriter::new(Vec::new(), header).expect("header");
        let plan = softarm::pipeline::TickPlan::new(1000.0, 0.004);
        w.write(&Record::Pipeline(PipelineHeader {
            clock: "lockstep".into(),
            rate_hz: 1000.0,
            preroll_ticks: plan.preroll,
            last_tick: plan.last_tick,
            duration_s: 0.004,
            run_start_ns: 0,
            prefix: "test_".into(),
        }))
        .expect("pipeline");
        if every > 1 {
            w.write(&Record::Decimation(every)).expect("decimation");
        }
        let keep = softarm::record::Decimation {
            every: u64::from(every),
            epoch_ns: 0,
            dt_ns: plan.dt_ns,
        };
        for k in plan.preroll..=plan.last_tick {
            let t = plan.t_ns(k);
            let flagged = |at: u64, f: u32| if k == at { f } else { 0 };
            let records = [
                Record::Rig(RigState {
                    seq: k,
                    t_ns: t,
                    tip_position_m: [0.0, 0.0, 0.56],
                    ..RigState::default()
                }),
                Record::Setpoint(Setpoint {
                    seq: k,
                    t_ns: t,
                    t_setpoint_ns: t,
                    flags: flagged(3001, Setpoint::FLAG_UNREACHABLE),
                    ..Setpoint::default()
                }),
                Record::State(StateEstimate {
                    seq: k,
                    t_ns: t,
                    t_state_ns: t,
                    flags: flagged(3001, StateEstimate::FLAG_STALE),
                    ..StateEstimate::default()
                }),
                Record::Command(PressureCommand {
                    seq: k,
                    t_ns: t,
                    t_tick_ns: t,
                    setpoint_seq: k,
                    flags: flagged(3002, PressureCommand::FLAG_SAFE),
                    ..PressureCommand::default()
                }),
                Record::Applied(AppliedPressure {
                    seq: k,
                    t_ns: t,
                    t_written_ns: t,
                    command_seq: k,
                    flags: flagged(
                        3002,
                        AppliedPressure::FLAG_SAFE_STATE
                            | AppliedPressure::FLAG_DEVICE_FAULT
                            | AppliedPressure::FLAG_CLAMPED,
                    ),
                    ..AppliedPressure::default()
                }),
            ];
            for r in records.iter().filter(|r| keep.keeps(r)) {
                w.write(r).expect("sample");
            }
        }
        parse_log(w.get_ref()).expect("log")
    }

    /// Issue 15, item 6: a recorder's log (no tick records) exports one row per tick, with the
    /// flags of the samples behind it.
    #[test]
    fn recorder_log_exports_its_ticks_with_their_flags() {
        let log = recorder_log(1);
        assert_eq!(log.ticks().count(), 0);
        let mut out = Vec::new();
        assert_eq!(write_csv(&mut out, &log).expect("csv"), 5);
        let text = String::from_utf8(out).expect("utf-8");
        let (header, table) = parse_csv(&text);
        let col = |name: &str| header.iter().position(|h| h == name).expect(name);
        let set = |row: usize, names: &[&str]| {
            for (name, _) in &FLAG_COLUMNS {
                let want = f64::from(u8::from(names.contains(name)));
                assert_eq!(table[row][col(name)], want, "row {row}: {name}");
            }
        };
        set(0, &[]);
        set(1, &["unreachable", "estimate_stale"]);
        set(
            2,
            &["safe_state", "command_safe", "device_fault", "clamped"],
        );
        set(3, &[]);
        assert_eq!(table[2][col("t_s")], 0.002);
        assert_eq!(table[4][col("tip_z_m")], 0.56);
    }

    /// A log recorded with `--decimate 2` rebuilds the kept ticks only (3000, 3002, 3004),
    /// none of them counted incomplete, and says so.
    #[test]
    fn decimated_recorder_log_rebuilds_the_kept_ticks() {
        let log = recorder_log(2);
        let r = rows(&log).expect("rows");
        let times: Vec<f64> = r.ticks.iter().map(|t| t.t_s).collect();
        assert_eq!(times, [0.0, 0.002, 0.004]);
        assert_eq!(r.incomplete, Some(0));
        assert!(
            r.flags[1].applied & AppliedPressure::FLAG_SAFE_STATE != 0,
            "{:?}",
            r.flags
        );
        let s = read_summary(Path::new("d.log"), &log);
        assert!(s.contains("one tick in 2"), "{s}");
    }

    #[test]
    fn summary_says_whether_the_tail_was_cut() {
        let bytes = tiny_log_bytes();
        let full = parse_log(bytes).expect("log");
        let s = read_summary(Path::new("run.log"), &full);
        assert!(s.contains("complete"), "{s}");
        let cut = parse_log(&bytes[..bytes.len() - 10]).expect("cut log");
        let s = read_summary(Path::new("run.log"), &cut);
        assert!(s.contains("tail was cut"), "{s}");
        assert!(
            s.contains(&format!("{} ticks", full.ticks().count() - 1)),
            "{s}"
        );
    }
}
