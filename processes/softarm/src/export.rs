//! `softarm export`: every tick of a run log as CSV, for MATLAB, Python or a spreadsheet.
//!
//! One row per tick, in the order of the log, after one header row that names each column with
//! its unit. Numbers are printed in Rust's shortest round-trip form (`{:?}` of an `f64`:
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
//!
//! Positions are in the base frame: origin at the mount, z down along gravity.

use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use clap::Args;
use softarm::record::{LogContents, read_log};
use softarm::sim::TickRecord;

/// Arguments of `softarm export`.
#[derive(Debug, Args)]
#[command(
    after_help = "Columns, in order (n = the log's plant segments, 4 for the simulated plant):
  t_s; desired_{x,y,z}_m; tip_{x,y,z}_m; estimate_{x,y,z}_m;
  command_p1_pa..command_p6_pa; feedforward_p1_pa..feedforward_p6_pa; chamber_p1_pa..chamber_p6_pa;
  seg1_l_m, seg1_ux_rad, seg1_uy_rad, .., segn_uy_rad (base first);
  saturated (0/1); contact (0/1); contact_force_{x,y,z}_n.
Numbers are printed so that they parse back to the recorded values exactly."
)]
pub struct ExportArgs {
    /// The run log (written by `softarm simulate --log`).
    #[arg(value_name = "LOG")]
    log: PathBuf,
    /// Output CSV file, or `-` for standard output.
    #[arg(long, value_name = "FILE")]
    csv: PathBuf,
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
    c
}

/// Checks that every tick holds `3 * segments` configuration values (a log from another plant,
/// or a damaged one, is an error, not a ragged table).
pub fn check_ticks(log: &LogContents) -> anyhow::Result<usize> {
    let segments = log.header.plant_segments;
    for (k, t) in log.ticks().enumerate() {
        if t.q_plant.len() != 3 * segments {
            bail!(
                "tick {k} (t = {} s) holds {} configuration values, but the log's header says {segments} plant segments (3 values each)",
                t.t_s,
                t.q_plant.len()
            );
        }
    }
    Ok(segments)
}

fn write_row(w: &mut impl Write, t: &TickRecord) -> std::io::Result<()> {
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
    writeln!(w)
}

/// Writes the log's ticks as CSV (header row first) to `w`; returns the rows written.
pub fn write_csv(w: &mut impl Write, log: &LogContents) -> anyhow::Result<usize> {
    let segments = check_ticks(log)?;
    writeln!(w, "{}", columns(segments).join(","))?;
    let mut rows = 0;
    for t in log.ticks() {
        write_row(w, t)?;
        rows += 1;
    }
    w.flush()?;
    Ok(rows)
}

/// The line that says what was read from a log.
pub fn read_summary(path: &Path, log: &LogContents) -> String {
    let ticks = log.ticks().count();
    let records = log.records.len() + 1;
    if log.tail_cut {
        format!(
            "read {records} records (header + {ticks} ticks) from {}; the tail was cut: the file ends in an incomplete or corrupt record, dropped with anything after it",
            path.display()
        )
    } else {
        format!(
            "read {records} records (header + {ticks} ticks) from {}; the log is complete",
            path.display()
        )
    }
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
    if args.csv.as_os_str() == "-" {
        let stdout = std::io::stdout();
        let mut w = std::io::BufWriter::new(stdout.lock());
        write_csv(&mut w, &log).context("writing CSV to standard output")?;
    } else {
        let f = std::fs::File::create(&args.csv)
            .with_context(|| format!("creating {}", args.csv.display()))?;
        let mut w = std::io::BufWriter::new(f);
        let rows =
            write_csv(&mut w, &log).with_context(|| format!("writing {}", args.csv.display()))?;
        eprintln!("wrote {rows} rows to {}", args.csv.display());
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
        assert_eq!(header.len(), 1 + 9 + 18 + 12 + 2 + 3);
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
