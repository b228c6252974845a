//! `softarm report` as a user runs it, on a simulated run's log and on a recorder's log of a
//! lockstep pipeline run: its figures decode, their SVGs hold their text, and report.md holds
//! the numbers `softarm report-table` prints for the same log.

use std::path::Path;
use std::time::Duration;

use crate::harness::{Run, STAGES, lockstep_args, softarm_ok};

/// The figures every report writes.
const FIGURES: [&str; 5] = ["shape", "curvature", "tip", "error", "pressure"];

/// The PNG signature.
const PNG_SIGNATURE: [u8; 8] = [0x89, b'P', b'N', b'G', 0x0D, 0x0A, 0x1A, 0x0A];

/// Width and height of a PNG, from its signature and IHDR chunk (the first, by the format).
fn png_size(bytes: &[u8]) -> Option<(u32, u32)> {
    if bytes.len() < 24 || bytes[..8] != PNG_SIGNATURE || &bytes[12..16] != b"IHDR" {
        return None;
    }
    let be = |i: usize| u32::from_be_bytes([bytes[i], bytes[i + 1], bytes[i + 2], bytes[i + 3]]);
    Some((be(16), be(20)))
}

/// Every figure is a PNG of a plausible size and an SVG whose `<text>` elements include
/// `texts` (per figure).
fn check_figures(dir: &Path, texts: &[(&str, &[&str])]) {
    for stem in FIGURES {
        let png = std::fs::read(dir.join(format!("{stem}.png"))).expect("png");
        let (w, h) = png_size(&png).unwrap_or_else(|| panic!("{stem}.png is not a PNG"));
        assert!(
            (800..=2000).contains(&w) && (400..=2000).contains(&h),
            "{stem}: {w} x {h}"
        );
        let svg = std::fs::read_to_string(dir.join(format!("{stem}.svg"))).expect("svg");
        assert!(svg.starts_with("<svg"), "{stem}.svg");
        assert!(
            svg.contains(&format!("width=\"{w}\"")),
            "{stem}.svg is not {w} wide"
        );
    }
    for (stem, want) in texts {
        let svg = std::fs::read_to_string(dir.join(format!("{stem}.svg"))).expect("svg");
        for t in *want {
            assert!(
                svg.contains(&format!(">\n{t}\n</text>")),
                "{stem}.svg has no text {t:?}"
            );
        }
    }
}

/// The numbers of the first row of `text` starting `| {name} |`.
fn row(text: &str, name: &str) -> Vec<f64> {
    let prefix = format!("| {name} |");
    let line = text
        .lines()
        .find(|l| l.starts_with(&prefix))
        .unwrap_or_else(|| panic!("no row {name:?} in\n{text}"));
    line[prefix.len()..]
        .split('|')
        .filter_map(|f| f.trim().parse::<f64>().ok())
        .collect()
}

/// The mean/peak pair of a `a/b` table cell.
fn pair(cell: &str) -> Vec<f64> {
    cell.split('/')
        .filter_map(|v| v.trim().parse::<f64>().ok())
        .collect()
}

/// report.md's whole-run and settled x and z errors and whole-run y errors (3 decimals) are
/// those of `softarm report-table`'s row (2 decimals) for the same log.
fn same_errors_as_report_table(log: &Path, md: &str) {
    let out = softarm_ok(["report-table", log.to_str().unwrap_or_default()]);
    let table = String::from_utf8_lossy(&out.stdout).to_string();
    // | scenario | sensing | preset | x whole | z whole | x settled | z settled | paper x |
    // paper z | y whole | ...
    let cells: Vec<&str> = table
        .lines()
        .find(|l| l.starts_with("| ") && !l.starts_with("| scenario"))
        .expect("a table row")
        .split('|')
        .collect();
    let (x, y, z) = (row(md, "x"), row(md, "y"), row(md, "z"));
    let pairs = [
        ("x whole", &x[0..2], pair(cells[4])),
        ("z whole", &z[0..2], pair(cells[5])),
        ("x settled", &x[2..4], pair(cells[6])),
        ("z settled", &z[2..4], pair(cells[7])),
        ("y whole", &y[0..2], pair(cells[10])),
    ];
    for (what, md_pair, table_pair) in pairs {
        assert_eq!(table_pair.len(), 2, "{what}: {table}");
        for (a, b) in md_pair.iter().zip(&table_pair) {
            assert!(
                (a - b).abs() <= 0.0051,
                "{what}: report.md {md_pair:?}, report-table {table_pair:?}\n{md}\n{table}"
            );
        }
    }
}

/// The report of a simulated run: figures as PNG and SVG with their text, report.md with the
/// numbers of `report-table`, the scenario's figure of the paper, no pipeline section.
#[test]
fn report_of_a_simulated_run_writes_figures_and_the_numbers_of_report_table() {
    let dir = std::env::temp_dir().join(format!("softarm-report-sim-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("dir");
    let log = dir.join("track.log");
    softarm_ok([
        "simulate",
        "--scenario",
        "track",
        "--sensing",
        "camera",
        "--log",
        log.to_str().unwrap_or_default(),
    ]);
    let out_dir = dir.join("report");
    softarm_ok([
        "report",
        log.to_str().unwrap_or_default(),
        "--out",
        out_dir.to_str().unwrap_or_default(),
    ]);
    check_figures(
        &out_dir,
        &[
            ("shape", &["x, m", "z, m (down)", "tip path"]),
            ("tip", &["t, s", "y, m", "estimate y", "true y"]),
            (
                "pressure",
                &["p, kPa", "p_min, p_max", "chamber 1 (section 1, base)"],
            ),
        ],
    );
    let md = std::fs::read_to_string(out_dir.join("report.md")).expect("report.md");
    same_errors_as_report_table(&log, &md);
    assert!(md.contains("the paper's Fig. 11"), "{md}");
    assert!(md.contains("## The y oscillation"), "{md}");
    assert!(
        md.contains("the arm's second bending mode") && md.contains("model.md, section 9.4"),
        "{md}"
    );
    assert!(!md.contains("## Pipeline run"), "{md}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// The report of a recorder's log (a lockstep run shortened by `--duration`): the camera's
/// markers beside the tip, the safe-state, loss and latency sections, and the numbers of
/// `report-table`, scored over the same (shortened) settled window.
#[test]
fn report_of_a_pipeline_run_has_its_safe_state_loss_and_latency_sections() {
    let mut run = Run::new("report");
    let log = run.dir.join("run.log");
    let mut args = lockstep_args(&run, "reach");
    args.extend(["--duration".to_string(), "2.5".to_string()]);
    run.start_stages(&STAGES, &args, &log);
    run.wait_all_ok(Duration::from_secs(300));
    let out_dir = run.dir.join("report");
    let out = softarm_ok([
        "report",
        log.to_str().unwrap_or_default(),
        "--out",
        out_dir.to_str().unwrap_or_default(),
    ]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("the log is complete"), "{text}");
    check_figures(&out_dir, &[("tip", &["marker x", "estimate x", "true x"])]);
    let md = std::fs::read_to_string(out_dir.join("report.md")).expect("report.md");
    for part in [
        "## Pipeline run",
        "a pipeline run (lockstep clock",
        "### Safe-state episodes",
        "None: pressure-io never entered its safe state.",
        "### Lost samples",
        "| softarm/applied |",
        "### Latency",
        "| frame capture -> pressures written (includes the camera's delay) |",
        "settled window 2 .. 2.5 s",
        "the paper's Fig. 7",
    ] {
        assert!(md.contains(part), "report.md lacks {part:?}:\n{md}");
    }
    // Nothing lost in a lockstep run.
    let applied = row(&md, "softarm/applied");
    assert_eq!(applied[1..], [0.0, 0.0], "{md}");
    same_errors_as_report_table(&log, &md);
}
