//! `softarm plant`: the plant (PCC or Cosserat, `--plant`) from rest under constant chamber
//! pressure commands (through the actuator model: lag, rate limit, hysteresis).

use std::io::Write;
use std::path::PathBuf;

use anyhow::{Context, bail};
use clap::Args;
use serde::Serialize;
use softarm::config::Params;
use softarm::plant;

/// Arguments of `softarm plant`.
#[derive(Debug, Args)]
pub struct PlantArgs {
    /// Six chamber pressure commands in Pa (gauge), held from t = 0 and passed through the
    /// actuator model, comma-separated, in chamber order: section 1
    /// (base) chambers 1, 2, 3 at 90, 210, 330 degrees about the arm axis (chamber 1 on +y),
    /// then section 2 (tip) chambers 4, 5, 6 at the same angles. Example:
    /// 150000,150000,150000,150000,150000,150000 holds the arm straight at about 0.56 m.
    #[arg(
        long,
        value_delimiter = ',',
        required = true,
        allow_hyphen_values = true,
        value_name = "P1,..,P6"
    )]
    pressures: Vec<f64>,
    /// Simulated duration, s, in (0, 3600].
    #[arg(long, default_value_t = 5.0, allow_negative_numbers = true)]
    duration: f64,
    /// Write the trajectory (every 1 ms: t_s, tip x/y/z in m, the six chamber pressures in Pa)
    /// as CSV, `-` for standard output (the summary then goes to standard error).
    #[arg(long, value_name = "FILE")]
    csv: Option<PathBuf>,
    /// Write the result as JSON, {"tip": [x, y, z], "pressures_pa": [...], "settled": bool},
    /// to FILE, `-` for standard output (instead of the summary).
    #[arg(long, value_name = "FILE")]
    json: Option<PathBuf>,
}

#[derive(Debug, Serialize)]
struct PlantResult {
    tip: [f64; 3],
    pressures_pa: Vec<f64>,
    settled: bool,
}

/// Tip speed below which the arm counts as settled, m/s.
const SETTLED_SPEED_M_S: f64 = 1e-4;

/// Runs `softarm plant`.
pub fn run(params: &Params, args: &PlantArgs) -> anyhow::Result<()> {
    if !(args.duration.is_finite() && args.duration > 0.0 && args.duration <= 3600.0) {
        bail!("--duration must be in (0, 3600] s, got {}", args.duration);
    }
    if args.pressures.len() != params.arm.chambers() {
        bail!(
            "--pressures needs {} comma-separated values (one per chamber), got {}",
            params.arm.chambers(),
            args.pressures.len()
        );
    }
    for (j, p) in args.pressures.iter().enumerate() {
        if !p.is_finite() || *p < params.arm.p_min_pa || *p > params.arm.p_max_pa {
            bail!(
                "--pressures: chamber {} = {p} Pa is outside [{}, {}] Pa (arm.p_min_pa, arm.p_max_pa)",
                j + 1,
                params.arm.p_min_pa,
                params.arm.p_max_pa
            );
        }
    }
    // Rest: the hanging equilibrium at zero pressure, of the plant `[plant] model` names.
    let zero = vec![params.arm.p_min_pa; params.arm.chambers()];
    let mut plant = plant::start(params, &zero).context("finding the hanging rest pose")?;
    let csv_to_stdout = args.csv.as_deref().is_some_and(softarm::record::is_stdout);
    let json_to_stdout = args.json.as_deref().is_some_and(softarm::record::is_stdout);
    if csv_to_stdout && json_to_stdout {
        bail!("--csv - and --json - both write to standard output: give one of them a file");
    }
    let mut csv = match &args.csv {
        Some(path) => {
            let mut w = softarm::record::create_output(path, false)
                .with_context(|| format!("creating {}", path.display()))?;
            writeln!(
                w,
                "t_s,tip_x_m,tip_y_m,tip_z_m,p1_pa,p2_pa,p3_pa,p4_pa,p5_pa,p6_pa"
            )?;
            Some(w)
        }
        None => None,
    };
    let dt = 1e-3;
    let steps = (args.duration / dt).round() as usize;
    for _ in 0..steps {
        let s = plant
            .step(&args.pressures, dt)
            .context("simulating the plant")?;
        if let Some(w) = csv.as_mut() {
            write!(
                w,
                "{:.6},{:.9},{:.9},{:.9}",
                s.t_s, s.tip_m.x, s.tip_m.y, s.tip_m.z
            )?;
            for p in &s.chamber_pa {
                write!(w, ",{p:.3}")?;
            }
            writeln!(w)?;
        }
    }
    if let Some(mut w) = csv {
        w.flush()?;
    }
    let s = plant.state();
    let result = PlantResult {
        tip: [s.tip_m.x, s.tip_m.y, s.tip_m.z],
        pressures_pa: s.chamber_pa.clone(),
        settled: s.tip_velocity_m_s.norm() < SETTLED_SPEED_M_S,
    };
    if let Some(path) = &args.json {
        let mut w = softarm::record::create_output(path, false)
            .with_context(|| format!("creating {}", path.display()))?;
        writeln!(w, "{}", serde_json::to_string(&result)?)?;
        w.flush()
            .with_context(|| format!("writing {}", path.display()))?;
    }
    if !json_to_stdout {
        let p: Vec<String> = result
            .pressures_pa
            .iter()
            .map(|p| format!("{:.0}", p))
            .collect();
        let summary = format!(
            "after {:.3} s:\n  tip (m):            x = {:+.6}  y = {:+.6}  z = {:+.6}\n  chamber pressures (Pa): {}\n  settled: {} (tip speed {:.2e} m/s)",
            s.t_s,
            result.tip[0],
            result.tip[1],
            result.tip[2],
            p.join(", "),
            if result.settled { "yes" } else { "no" },
            s.tip_velocity_m_s.norm()
        );
        // Standard output carries the CSV with `--csv -`.
        if csv_to_stdout {
            eprintln!("{summary}");
        } else {
            println!("{summary}");
        }
    }
    Ok(())
}
