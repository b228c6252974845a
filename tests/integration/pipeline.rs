//! The multiprocess pipeline against the in-process simulation: a lockstep run of `reach`
//! through the seven processes must give the samples of `softarm::sim::run` with the same seed
//! and the camera in the loop, bit for bit.

use std::time::Duration;

use softarm::pipeline::replay;
use softarm::record::read_log;
use softarm::scenario::Scenario;
use softarm::sim::{self, Sensing, TickRecord};

use crate::harness::{Run, STAGES, lockstep_args};

/// Runs `scenario` in lockstep through the processes; returns the recorder's rebuilt ticks.
pub fn lockstep_ticks(run: &mut Run, scenario: &str) -> Vec<TickRecord> {
    let log = run.dir.join("run.log");
    let args = lockstep_args(run, scenario);
    run.start_stages(&STAGES, &args, &log);
    run.wait_all_ok(Duration::from_secs(300));
    let contents = read_log(&log).expect("the recorder's log");
    assert!(!contents.tail_cut, "the log ends in an incomplete record");
    let rebuilt = replay::rebuild(&contents).expect("rebuild the ticks");
    assert_eq!(rebuilt.incomplete, 0, "ticks with a missing sample");
    let losses = replay::Samples::of(&contents).losses;
    assert!(!losses.is_empty(), "the recorder wrote no loss report");
    for l in losses {
        assert_eq!((l.lost, l.restarts), (0, 0), "{}: {l:?}", l.service);
    }
    rebuilt.ticks
}

fn bits(v: &[f64]) -> Vec<u64> {
    v.iter().map(|x| x.to_bits()).collect()
}

/// Lockstep equivalence: the tip trajectory, the pressure commands, the setpoints, the chamber
/// pressures and the plant configuration of every scored tick are those of the in-process
/// run, compared as bit patterns (every value crosses shared memory as the same `f64`, and
/// every time is rebuilt from its tick index as `k * dt`).
#[test]
fn lockstep_pipeline_reproduces_the_in_process_simulation_bit_for_bit() {
    let mut run = Run::new("equiv");
    let piped = lockstep_ticks(&mut run, "reach");
    assert!(
        run.leftovers()
            .iter()
            .all(|p| !p.starts_with("/dev/shm") || p.to_string_lossy().contains("global_mgmt")),
        "only the global_mgmt file may be left before cleanup: {:?}",
        run.leftovers()
    );
    drop(run);

    let scenario = Scenario::load_named("reach").expect("reach");
    let spec = sim::default_spec(scenario, Sensing::Camera, "default");
    let reference = sim::run(&spec).expect("in-process run").ticks;
    assert_eq!(piped.len(), reference.len(), "number of scored ticks");
    for (k, (p, r)) in piped.iter().zip(&reference).enumerate() {
        let fields: [(&str, Vec<u64>, Vec<u64>); 8] = [
            ("t_s", bits(&[p.t_s]), bits(&[r.t_s])),
            ("tip_m", bits(&p.tip_m), bits(&r.tip_m)),
            ("command_pa", bits(&p.command_pa), bits(&r.command_pa)),
            ("desired_m", bits(&p.desired_m), bits(&r.desired_m)),
            (
                "feedforward_pa",
                bits(&p.feedforward_pa),
                bits(&r.feedforward_pa),
            ),
            ("chamber_pa", bits(&p.chamber_pa), bits(&r.chamber_pa)),
            ("q_plant", bits(&p.q_plant), bits(&r.q_plant)),
            ("estimate_m", bits(&p.estimate_m), bits(&r.estimate_m)),
        ];
        for (name, a, b) in fields {
            assert_eq!(
                a, b,
                "tick {k} (t = {} s): {name} differs: pipeline {p:?}\nin process {r:?}",
                r.t_s
            );
        }
        assert_eq!(p.saturated, r.saturated, "tick {k}: saturated");
        assert_eq!(p.contact, r.contact, "tick {k}: contact");
    }
}
