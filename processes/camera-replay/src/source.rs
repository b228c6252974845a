//! The marker samples to replay, from a recorder's log or a CSV of `t_s,x,y,z`, with times
//! relative to the recorded run's start.

use std::path::Path;

use anyhow::{Context, bail};
use softarm::msg::MarkerSample;
use softarm::node::marker_source::{Observation, Replayed};
use softarm::record::{Record, read_log};

/// The valid markers of a recorder's log (`Record::Marker`), in publish order.
pub fn from_log(path: &Path) -> anyhow::Result<Vec<Replayed>> {
    let log = read_log(path).with_context(|| format!("reading the log {}", path.display()))?;
    let start = log.pipeline().map_or(0, |p| p.run_start_ns);
    let mut out: Vec<Replayed> = log
        .records
        .iter()
        .filter_map(|r| match r {
            Record::Marker(m) if m.is_valid() => Some(m),
            _ => None,
        })
        .map(|m| Replayed {
            t_publish_ns: m.t_ns.saturating_sub(start),
            observation: Observation {
                frame_seq: m.frame_seq,
                t_capture_ns: m.t_capture_ns.saturating_sub(start),
                position_m: m.position_m,
                velocity_m_s: (m.flags & MarkerSample::FLAG_HAS_VELOCITY != 0)
                    .then_some(m.velocity_m_s),
            },
        })
        .collect();
    out.sort_by_key(|r| r.t_publish_ns);
    Ok(out)
}

/// Parses a CSV of `t_s,x,y,z` (seconds since the run's start, pre-roll included; metres in
/// the base frame); a first line that is not numbers is a header; `#` starts a comment.
/// Capture and publish time are both `t_s`; times must not decrease.
pub fn parse_csv(text: &str, name: &str) -> anyhow::Result<Vec<Replayed>> {
    let mut out: Vec<Replayed> = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let line = line.split('#').next().unwrap_or("").trim();
        if line.is_empty() {
            continue;
        }
        let cells: Vec<&str> = line.split(',').map(str::trim).collect();
        let nums: Result<Vec<f64>, _> = cells.iter().map(|c| c.parse::<f64>()).collect();
        let nums = match nums {
            Ok(n) => n,
            Err(_) if out.is_empty() && i == 0 => continue, // header
            Err(_) => bail!("{name}:{}: not four numbers: `{line}`", i + 1),
        };
        if nums.len() != 4 || nums.iter().any(|x| !x.is_finite()) {
            bail!(
                "{name}:{}: want `t_s,x,y,z` (four finite numbers), got `{line}`",
                i + 1
            );
        }
        if nums[0] < 0.0
            || out
                .last()
                .is_some_and(|r| (nums[0] * 1e9) < r.t_publish_ns as f64)
        {
            bail!(
                "{name}:{}: time {} s is negative or earlier than the line before",
                i + 1,
                nums[0]
            );
        }
        let t = (nums[0] * 1e9).round() as u64;
        out.push(Replayed {
            t_publish_ns: t,
            observation: Observation {
                frame_seq: out.len() as u64,
                t_capture_ns: t,
                position_m: [nums[1], nums[2], nums[3]],
                velocity_m_s: None,
            },
        });
    }
    if out.is_empty() {
        bail!("{name}: no samples");
    }
    Ok(out)
}

/// A log (recognised by its header) or a CSV.
pub fn load(path: &Path) -> anyhow::Result<Vec<Replayed>> {
    let is_csv = path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("csv"));
    if is_csv {
        let text =
            std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        parse_csv(&text, &path.display().to_string())
    } else {
        from_log(path)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn csv_with_header_and_comments_parses() {
        let r = parse_csv(
            "t_s,x,y,z\n# start\n0.0, 0, 0, 0.56\n0.5,0.01,0,0.55 # later\n",
            "a.csv",
        )
        .expect("valid");
        assert_eq!(r.len(), 2);
        assert_eq!(r[1].t_publish_ns, 500_000_000);
        assert_eq!(r[1].observation.position_m, [0.01, 0.0, 0.55]);
    }

    #[test]
    fn bad_csv_lines_are_refused_with_file_and_line() {
        for (text, want) in [
            ("0,0,0\n", "a.csv:1"),
            ("t,x,y,z\n0,0,0,0\nx,1,2,3\n", "a.csv:3"),
            ("1,0,0,0\n0.5,0,0,0\n", "a.csv:2"),
            ("0,nan,0,0\n", "a.csv:1"),
            ("", "no samples"),
        ] {
            let e = parse_csv(text, "a.csv").expect_err(text).to_string();
            assert!(e.contains(want), "{e}");
        }
    }
}
