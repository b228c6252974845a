//! `softarm bench --only load`: the real-time pipeline under a CPU hog (issue 15, item 3).
//!
//! Three real-time `reach` runs of the launcher (`softarm-launch --profile sim`), each
//! `--seconds` long after the pre-roll: unloaded, then with a CPU hog on every CPU without
//! `--realtime`, then with it and `--realtime`. The hog is one child process per CPU spinning
//! in a shell loop at nice 0, pinned to its CPU, started before the run and killed after it
//! (also when the run fails: a guard kills them on drop). Per run: the launcher's own figures
//! (its latency table: commands, missed deadlines, the control period's jitter p99 and max,
//! read from what it prints), the safe-state outages (spans of pressure-io's safe writes in
//! the recorder's log before the run's final stop) and the tracking error (mean and peak of
//! |tip - desired| over the scored ticks of the log, as `softarm report-table` scores them).
//! The target of issue 15 with `--realtime`: at most 0.1 % missed deadlines, no outage, the
//! mean error within 20 % of the unloaded run's.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};

use anyhow::{Context, bail};
use serde::Serialize;
use softarm::msg::AppliedPressure;
use softarm::pipeline::affinity::{self, CpuList};
use softarm::pipeline::replay::Samples;

/// One measured run.
#[derive(Debug, Clone, Serialize)]
pub struct LoadRun {
    /// What ran: `unloaded`, `loaded`, `loaded --realtime`.
    pub name: String,
    /// Commands the launcher's latency summary counted.
    pub commands: u64,
    /// Ticks more than one control period late (the launcher's count).
    pub missed_deadlines: u64,
    /// Missed deadlines per command, %.
    pub missed_percent: f64,
    /// Spans of safe-state writes before the final stop.
    pub safe_state_outages: usize,
    /// The control period's jitter, p99, us (the launcher's table).
    pub jitter_p99_us: f64,
    /// The control period's jitter, max, us.
    pub jitter_max_us: f64,
    /// Mean |tip - desired| over the scored ticks, mm.
    pub error_mean_mm: f64,
    /// Peak |tip - desired|, mm.
    pub error_peak_mm: f64,
}

/// The report of `softarm bench --only load`.
#[derive(Debug, Clone, Serialize)]
pub struct LoadReport {
    /// The machine.
    pub machine: String,
    /// Seconds of each run after the pre-roll.
    pub seconds: f64,
    /// The CPU hogs started (one per CPU).
    pub hogs: usize,
    /// The three runs.
    pub runs: Vec<LoadRun>,
}

/// The CPU hogs: killed and reaped on drop.
struct Hogs(Vec<Child>);

impl Hogs {
    /// One spinning shell per CPU this process may use, each pinned to its CPU.
    fn start() -> anyhow::Result<Self> {
        let cpus = affinity::allowed_cpus().context("reading the CPUs of this process")?;
        let mut hogs = Hogs(Vec::new());
        for &cpu in cpus.cpus() {
            let mut child = Command::new("sh")
                .args(["-c", "while :; do :; done"])
                .stdin(Stdio::null())
                .stdout(Stdio::null())
                .spawn()
                .context("starting a CPU hog (sh)")?;
            affinity::place_child(&mut child, CpuList::of([cpu]).as_ref())
                .context("pinning a CPU hog")?;
            hogs.0.push(child);
        }
        Ok(hogs)
    }
}

impl Drop for Hogs {
    fn drop(&mut self) {
        for c in &mut self.0 {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// The number after `key` in `text` (the first one).
fn number_after(text: &str, key: &str) -> Option<f64> {
    let rest = &text[text.find(key)? + key.len()..];
    let num: String = rest
        .trim_start()
        .chars()
        .take_while(|c| c.is_ascii_digit() || *c == '.')
        .collect();
    num.parse().ok()
}

/// The p99 and max of a row `| label | p50 | p99 | p99.9 | max |` of the launcher's table.
fn row_p99_max(text: &str, label: &str) -> Option<(f64, f64)> {
    let line = text
        .lines()
        .find(|l| l.starts_with(&format!("| {label} |")))?;
    let cells: Vec<f64> = line
        .split('|')
        .filter_map(|c| c.trim().parse().ok())
        .collect();
    Some((*cells.get(1)?, *cells.get(3)?))
}

/// Spans of safe writes in `applied` that end before the last write (the final stop's safe
/// pressures are no outage).
fn outages(applied: &[AppliedPressure]) -> usize {
    let safe: Vec<bool> = applied
        .iter()
        .map(|a| a.flags & AppliedPressure::FLAG_SAFE_STATE != 0)
        .collect();
    let mut spans = 0;
    for (i, s) in safe.iter().enumerate() {
        if *s && (i == 0 || !safe[i - 1]) {
            spans += 1;
        }
    }
    if safe.last() == Some(&true) {
        spans -= 1;
    }
    spans
}

/// Runs the launcher once; its figures.
fn one_run(
    name: &str,
    bin_dir: &Path,
    dir: &Path,
    seconds: f64,
    realtime: bool,
) -> anyhow::Result<LoadRun> {
    let log = dir.join(format!("{}.log", name.replace([' ', '-'], "")));
    let mut cmd = Command::new(bin_dir.join("softarm-launch"));
    cmd.args(["--profile", "sim", "--scenario", "reach", "--duration"])
        .arg(seconds.to_string())
        .arg("--log")
        .arg(&log)
        .arg("--realtime")
        .arg(if realtime { "on" } else { "off" })
        .stdin(Stdio::null());
    eprintln!("bench load: {name} ({seconds} s after the pre-roll)");
    let out = cmd.output().context("running softarm-launch")?;
    let text = String::from_utf8_lossy(&out.stdout).to_string();
    if !out.status.success() {
        bail!(
            "softarm-launch ({name}) failed ({}):\n{text}\n{}",
            out.status,
            String::from_utf8_lossy(&out.stderr)
        );
    }
    let commands =
        number_after(&text, "CLOCK_MONOTONIC;").context("the launcher's command count")?;
    let missed = number_after(&text, "missed deadlines:").context("the missed deadlines")?;
    let (jitter_p99_us, jitter_max_us) =
        row_p99_max(&text, "control period jitter").context("the control period's jitter")?;
    let contents =
        softarm::record::read_log(&log).with_context(|| format!("reading {}", log.display()))?;
    let scored = crate::report_table::score(&contents)?;
    let errors: Vec<f64> = scored
        .ticks
        .iter()
        .map(|t| {
            (0..3)
                .map(|i| (t.tip_m[i] - t.desired_m[i]).powi(2))
                .sum::<f64>()
                .sqrt()
        })
        .collect();
    let mean = errors.iter().sum::<f64>() / errors.len().max(1) as f64;
    let peak = errors.iter().copied().fold(0.0, f64::max);
    let applied = Samples::of(&contents).applied;
    let _ = std::fs::remove_file(&log);
    Ok(LoadRun {
        name: name.to_string(),
        commands: commands as u64,
        missed_deadlines: missed as u64,
        missed_percent: 100.0 * missed / commands.max(1.0),
        safe_state_outages: outages(&applied),
        jitter_p99_us,
        jitter_max_us,
        error_mean_mm: mean * 1e3,
        error_peak_mm: peak * 1e3,
    })
}

/// Measures the three runs of `seconds` each.
pub fn measure(machine: String, seconds: f64) -> anyhow::Result<LoadReport> {
    if !(seconds.is_finite() && seconds > 0.0) {
        bail!("--seconds must be above 0, got {seconds}");
    }
    let bin_dir: PathBuf = softarm::pipeline::bin_dir()?;
    let dir = std::env::temp_dir().join(format!("softarm-bench-load-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    let result = (|| {
        let mut runs = vec![one_run("unloaded", &bin_dir, &dir, seconds, false)?];
        let hogs = Hogs::start()?;
        let n = hogs.0.len();
        runs.push(one_run("loaded", &bin_dir, &dir, seconds, false)?);
        runs.push(one_run("loaded --realtime", &bin_dir, &dir, seconds, true)?);
        drop(hogs);
        Ok(LoadReport {
            machine,
            seconds,
            hogs: n,
            runs,
        })
    })();
    let _ = std::fs::remove_dir_all(&dir);
    result
}

/// The report as a markdown table.
pub fn table(r: &LoadReport) -> String {
    let mut out = format!(
        "real-time `reach`, {} s after the pre-roll, {} CPU hogs (nice 0) in the loaded runs:\n\
         | run | commands | missed deadlines | safe-state outages | period jitter p99 / max, us | error mean / peak, mm |\n\
         |---|---:|---:|---:|---:|---:|\n",
        r.seconds, r.hogs
    );
    for run in &r.runs {
        out.push_str(&format!(
            "| {} | {} | {} ({:.3} %) | {} | {:.0} / {:.0} | {:.2} / {:.2} |\n",
            run.name,
            run.commands,
            run.missed_deadlines,
            run.missed_percent,
            run.safe_state_outages,
            run.jitter_p99_us,
            run.jitter_max_us,
            run.error_mean_mm,
            run.error_peak_mm
        ));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_launchers_figures_are_read_from_its_table() {
        let text = "latency of the critical path, us (CLOCK_MONOTONIC; 6000 commands, each ...)\n\
                    | control period jitter | 12.0 | 150.5 | 300.0 | 900.2 |\n\
                    missed deadlines: 7 (ticks more than one control period late)";
        assert_eq!(number_after(text, "CLOCK_MONOTONIC;"), Some(6000.0));
        assert_eq!(number_after(text, "missed deadlines:"), Some(7.0));
        assert_eq!(
            row_p99_max(text, "control period jitter"),
            Some((150.5, 900.2))
        );
    }

    #[test]
    fn the_final_safe_state_is_no_outage() {
        let a = |safe: bool| AppliedPressure {
            flags: if safe {
                AppliedPressure::FLAG_SAFE_STATE
            } else {
                0
            },
            ..AppliedPressure::default()
        };
        let run = [
            a(false),
            a(true),
            a(true),
            a(false),
            a(true),
            a(false),
            a(true),
        ];
        assert_eq!(outages(&run), 2);
        assert_eq!(outages(&[a(false), a(false)]), 0);
        assert_eq!(outages(&[]), 0);
    }
}
