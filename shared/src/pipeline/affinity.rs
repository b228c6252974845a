//! CPU placement of a pipeline process (`--cpus LIST`).
//!
//! On a small host the wake-up of the next stage is most of the critical path's latency, and
//! where it lands matters more than anything the stages compute: waking a process on the other
//! core costs an inter-processor interrupt (on a virtual machine, a wake-up of a halted vCPU),
//! waking one on the core that just published costs a context switch. Measured on the 2-core
//! development VM with the bare chain of `softarm bench` (4 processes, 3 hops, p50 over 1200
//! samples): 147 us unpinned, 65-70 us with the chain on one core, 248 us with the hops
//! alternating cores. The launcher therefore puts the critical path (camera, estimator, smc,
//! pressure-io) of a real-time run on one core and the rest of the pipeline on the others
//! (`softarm-launch --cpus`, [`CpuPlan`]).
//!
//! The list syntax is the kernel's (`taskset -c`, `/proc/PID/status` `Cpus_allowed_list`):
//! comma-separated CPU numbers and inclusive ranges, e.g. `1`, `0,2`, `0-3`, `0-1,6`.

use std::fmt;
use std::str::FromStr;

use nix::sched::{CpuSet, sched_setaffinity};
use nix::unistd::Pid;

use super::Stage;

/// A set of CPU numbers, as given to `--cpus`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CpuList {
    /// The CPUs, ascending, without repeats.
    cpus: Vec<usize>,
}

/// Why a CPU list is refused or could not be applied.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum AffinityError {
    /// The text is not a CPU list.
    #[error(
        "`{text}` is not a CPU list ({why}); write CPU numbers and ranges like `1`, `0,2` or `0-3`"
    )]
    Syntax {
        /// The text given.
        text: String,
        /// What is wrong with it.
        why: String,
    },
    /// The kernel refused the placement (a CPU that does not exist or is not allowed here).
    #[error("cannot run on CPUs {cpus}: {errno} (this machine has CPUs {available})")]
    Refused {
        /// The list asked for.
        cpus: String,
        /// The kernel's answer.
        errno: String,
        /// The CPUs this process may use now.
        available: String,
    },
}

impl CpuList {
    /// The CPUs of the list, ascending.
    pub fn cpus(&self) -> &[usize] {
        &self.cpus
    }

    /// Whether `cpu` is in the list.
    pub fn contains(&self, cpu: usize) -> bool {
        self.cpus.binary_search(&cpu).is_ok()
    }

    /// The list of the given CPUs (sorted, repeats dropped); `None` when empty.
    pub fn of(cpus: impl IntoIterator<Item = usize>) -> Option<Self> {
        let mut cpus: Vec<usize> = cpus.into_iter().collect();
        cpus.sort_unstable();
        cpus.dedup();
        (!cpus.is_empty()).then_some(Self { cpus })
    }

    /// Restricts every thread of this process to the list's CPUs (threads started later
    /// inherit it).
    pub fn apply_to_this_process(&self) -> Result<(), AffinityError> {
        self.apply("self")
    }

    /// Restricts every thread of the process `pid` (a child just started, say) to the list's
    /// CPUs; the threads it starts later inherit it.
    pub fn apply_to_process(&self, pid: u32) -> Result<(), AffinityError> {
        self.apply(&pid.to_string())
    }

    fn apply(&self, pid: &str) -> Result<(), AffinityError> {
        let refused = |e: nix::Error| AffinityError::Refused {
            cpus: self.to_string(),
            errno: e.desc().to_string(),
            available: allowed_cpus().map_or_else(|| "unknown".into(), |l| l.to_string()),
        };
        let mut set = CpuSet::new();
        for &cpu in &self.cpus {
            set.set(cpu).map_err(refused)?;
        }
        // Every thread (sched_setaffinity places one): the telemetry may have started one
        // before the flags were parsed.
        let tids: Vec<i32> = std::fs::read_dir(format!("/proc/{pid}/task"))
            .map_err(|e| AffinityError::Refused {
                cpus: self.to_string(),
                errno: format!("cannot list the threads of process {pid}: {e}"),
                available: allowed_cpus().map_or_else(|| "unknown".into(), |l| l.to_string()),
            })?
            .filter_map(|e| e.ok()?.file_name().to_str()?.parse().ok())
            .collect();
        for tid in tids {
            match sched_setaffinity(Pid::from_raw(tid), &set) {
                // A thread that ended meanwhile.
                Err(nix::Error::ESRCH) => {}
                other => other.map_err(refused)?,
            }
        }
        Ok(())
    }
}

/// Places the just-started `child` on `cpus` (nothing for `None`); if that fails, kills and
/// reaps it, so a caller never keeps a stage running where it was not meant to run.
pub fn place_child(
    child: &mut std::process::Child,
    cpus: Option<&CpuList>,
) -> Result<(), AffinityError> {
    let Some(cpus) = cpus else {
        return Ok(());
    };
    cpus.apply_to_process(child.id()).inspect_err(|_| {
        let _ = child.kill();
        let _ = child.wait();
    })
}

/// The CPUs this process may run on now (`Cpus_allowed_list` of `/proc/self/status`).
pub fn allowed_cpus() -> Option<CpuList> {
    cpus_allowed_of("self")
}

/// The CPUs process `pid` (or `self`) may run on, from `/proc/PID/status`.
pub fn cpus_allowed_of(pid: &str) -> Option<CpuList> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    status
        .lines()
        .find_map(|l| l.strip_prefix("Cpus_allowed_list:"))?
        .trim()
        .parse()
        .ok()
}

impl FromStr for CpuList {
    type Err = AffinityError;

    fn from_str(text: &str) -> Result<Self, AffinityError> {
        let err = |why: &str| AffinityError::Syntax {
            text: text.to_string(),
            why: why.to_string(),
        };
        // Larger than any CPU a CpuSet can hold (CPU_SETSIZE is 1024 on Linux).
        const MAX_CPU: usize = 1023;
        let number = |s: &str| -> Result<usize, AffinityError> {
            let s = s.trim();
            if s.is_empty() || !s.bytes().all(|b| b.is_ascii_digit()) {
                return Err(err(&format!("`{s}` is not a CPU number")));
            }
            match s.parse::<usize>() {
                Ok(n) if n <= MAX_CPU => Ok(n),
                _ => Err(err(&format!("CPU {s} is above {MAX_CPU}"))),
            }
        };
        let mut cpus = Vec::new();
        for part in text.split(',') {
            match part.split_once('-') {
                Some((a, b)) => {
                    let (a, b) = (number(a)?, number(b)?);
                    if a > b {
                        return Err(err(&format!("the range {a}-{b} is backwards")));
                    }
                    cpus.extend(a..=b);
                }
                None => cpus.push(number(part)?),
            }
        }
        Self::of(cpus).ok_or_else(|| err("no CPU"))
    }
}

impl fmt::Display for CpuList {
    /// The kernel's compact form: ranges for runs of consecutive CPUs.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let mut first = true;
        let mut i = 0;
        while i < self.cpus.len() {
            let start = self.cpus[i];
            let mut end = start;
            while i + 1 < self.cpus.len() && self.cpus[i + 1] == end + 1 {
                i += 1;
                end = self.cpus[i];
            }
            if !first {
                f.write_str(",")?;
            }
            first = false;
            if end == start {
                write!(f, "{start}")?;
            } else {
                write!(f, "{start}-{end}")?;
            }
            i += 1;
        }
        Ok(())
    }
}

/// The launcher names of the stages of the critical path (frame -> command), kept together
/// on one core by a [`CpuPlan`]: the camera process (any camera), the estimator, the smc and
/// pressure-io ([`Stage::is_critical`]).
pub const CRITICAL_STAGES: [&str; 4] = [
    Stage::Camera(super::CameraSource::Sim).name(),
    Stage::Estimator.name(),
    Stage::Smc.name(),
    Stage::PressureIo.name(),
];

/// Whether the stage `name` (a launcher stage name or a binary name such as `camera-sim`) is
/// on the critical path.
pub fn is_critical(name: &str) -> bool {
    Stage::from_name(name).is_some_and(Stage::is_critical)
}

/// Where the launcher places the stages (`softarm-launch --cpus`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum CpuPlan {
    /// Real time: [`CpuPlan::split_last`]; lockstep: [`CpuPlan::Off`] (see [`CpuPlan::resolve`]).
    Auto,
    /// Leave every stage to the scheduler.
    Off,
    /// The critical path ([`CRITICAL_STAGES`]) on `critical`, everything else on `rest`.
    Split {
        /// CPUs of the critical path.
        critical: CpuList,
        /// CPUs of the other stages (rig-sim, feedforward, recorder).
        rest: CpuList,
    },
}

impl CpuPlan {
    /// The plan of a run: [`CpuPlan::Auto`] becomes [`CpuPlan::split_last`] in real time and
    /// [`CpuPlan::Off`] in lockstep, where the stages run one after the other and the scheduler
    /// does better (measured on the 2-core VM, 10 s of `reach`: 7.0 simulated s per wall s left
    /// to the scheduler, 4.3 with the critical path on one core). Other plans stay as given.
    pub fn resolve(&self, realtime: bool) -> Self {
        match self {
            CpuPlan::Auto if realtime => Self::split_last(),
            CpuPlan::Auto => CpuPlan::Off,
            other => other.clone(),
        }
    }

    /// The critical path on the last CPU this process may use, the rest on the others;
    /// [`CpuPlan::Off`] with fewer than 2 CPUs.
    pub fn split_last() -> Self {
        match allowed_cpus() {
            Some(l) if l.cpus().len() >= 2 => {
                let (last, others) = l.cpus().split_last().unwrap_or((&0, &[]));
                match (CpuList::of([*last]), CpuList::of(others.iter().copied())) {
                    (Some(critical), Some(rest)) => CpuPlan::Split { critical, rest },
                    _ => CpuPlan::Off,
                }
            }
            _ => CpuPlan::Off,
        }
    }

    /// The CPUs of the stage `name`, if the plan places it ([`CpuPlan::Auto`] places nothing
    /// until resolved).
    pub fn for_stage(&self, name: &str) -> Option<&CpuList> {
        match self {
            CpuPlan::Auto | CpuPlan::Off => None,
            CpuPlan::Split { critical, rest } => {
                Some(if is_critical(name) { critical } else { rest })
            }
        }
    }
}

impl FromStr for CpuPlan {
    type Err = AffinityError;

    /// `auto`, `off`, or `CRITICAL:REST` (two CPU lists, e.g. `1:0` or `3:0-2`).
    fn from_str(text: &str) -> Result<Self, AffinityError> {
        match text.trim() {
            "auto" => Ok(Self::Auto),
            "off" => Ok(Self::Off),
            t => {
                let (c, r) = t.split_once(':').ok_or_else(|| AffinityError::Syntax {
                    text: text.to_string(),
                    why: "give `auto`, `off` or CRITICAL:REST, e.g. `1:0`".into(),
                })?;
                Ok(Self::Split {
                    critical: c.parse()?,
                    rest: r.parse()?,
                })
            }
        }
    }
}

impl fmt::Display for CpuPlan {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            CpuPlan::Auto => f.write_str("auto"),
            CpuPlan::Off => f.write_str("off"),
            CpuPlan::Split { critical, rest } => write!(f, "{critical}:{rest}"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn kernel_syntax_is_read() {
        let l: CpuList = "0-2,5,7-7".parse().expect("list");
        assert_eq!(l.cpus(), [0, 1, 2, 5, 7]);
        assert_eq!(l.to_string(), "0-2,5,7");
        let l: CpuList = " 3 , 1 ".parse().expect("list");
        assert_eq!(l.cpus(), [1, 3]);
        assert!(l.contains(3) && !l.contains(2));
    }

    #[test]
    fn bad_lists_are_refused_with_the_reason() {
        for (bad, why) in [
            ("", "is not a CPU number"),
            ("1,", "is not a CPU number"),
            ("a", "is not a CPU number"),
            ("-1", "is not a CPU number"),
            ("3-1", "backwards"),
            ("1-2-3", "is not a CPU number"),
            ("+1", "is not a CPU number"),
            ("4096", "above 1023"),
            ("99999999999999999999999", "above 1023"),
        ] {
            let e = bad.parse::<CpuList>().expect_err(bad).to_string();
            assert!(e.contains(why), "{bad}: {e}");
            assert!(e.contains(&format!("`{bad}`")), "{bad}: {e}");
        }
    }

    /// This process's own allowed CPUs: applying them changes nothing and is read back.
    #[test]
    fn applying_the_allowed_cpus_reads_back() {
        let allowed = allowed_cpus().expect("/proc/self/status");
        allowed.apply_to_this_process().expect("apply");
        assert_eq!(allowed_cpus(), Some(allowed));
    }

    /// A child process is placed with all its threads, as the launcher places its stages.
    #[test]
    fn a_child_process_is_placed() {
        let mut child = std::process::Command::new("sleep")
            .arg("30")
            .spawn()
            .expect("sleep");
        let allowed = allowed_cpus().expect("/proc/self/status");
        let one = CpuList::of([allowed.cpus()[allowed.cpus().len() - 1]]).expect("a CPU");
        let placed = place_child(&mut child, Some(&one));
        let seen = cpus_allowed_of(&child.id().to_string());
        let _ = child.kill();
        let _ = child.wait();
        placed.expect("apply to the child");
        assert_eq!(seen, Some(one));
    }

    /// A CPU the machine does not have is refused by the kernel, naming what is available.
    #[test]
    fn a_missing_cpu_is_refused() {
        let l: CpuList = "1000".parse().expect("list");
        let e = l.apply_to_this_process().expect_err("no CPU 1000 here");
        assert!(matches!(e, AffinityError::Refused { .. }), "{e}");
        assert!(e.to_string().contains("this machine has CPUs"), "{e}");
    }

    #[test]
    fn plans_place_the_critical_path_together() {
        let p: CpuPlan = "3:0-2".parse().expect("plan");
        for name in [
            "camera",
            "camera-sim",
            "camera-udp",
            "estimator",
            "smc",
            "pressure-io",
        ] {
            assert_eq!(
                p.for_stage(name).map(ToString::to_string).as_deref(),
                Some("3"),
                "{name}"
            );
        }
        for name in ["rig-sim", "feedforward", "recorder"] {
            assert_eq!(
                p.for_stage(name).map(ToString::to_string).as_deref(),
                Some("0-2"),
                "{name}"
            );
        }
        assert_eq!(p.to_string(), "3:0-2");
        assert_eq!(
            "off".parse::<CpuPlan>().expect("off").for_stage("smc"),
            None
        );
        for bad in ["1", "1:", ":0", "x:0", "on"] {
            assert!(bad.parse::<CpuPlan>().is_err(), "{bad}");
        }
        // auto: in lockstep nothing is placed; in real time the last allowed CPU for the
        // critical path, disjoint from the rest.
        let auto: CpuPlan = "auto".parse().expect("auto");
        assert_eq!(auto.resolve(false), CpuPlan::Off);
        assert_eq!(
            p.resolve(false),
            p,
            "an explicit plan holds in lockstep too"
        );
        let allowed = allowed_cpus().expect("/proc/self/status");
        match auto.resolve(true) {
            CpuPlan::Split { critical, rest } => {
                assert_eq!(critical.cpus(), [*allowed.cpus().last().expect("a CPU")]);
                assert!(
                    rest.cpus()
                        .iter()
                        .all(|c| allowed.contains(*c) && !critical.contains(*c))
                );
                assert_eq!(
                    critical.cpus().len() + rest.cpus().len(),
                    allowed.cpus().len()
                );
            }
            CpuPlan::Off => assert_eq!(allowed.cpus().len(), 1),
            CpuPlan::Auto => panic!("auto resolves to a placement"),
        }
    }

    proptest! {
        /// Display then parse gives the same set, for any set.
        #[test]
        fn display_round_trips(cpus in proptest::collection::btree_set(0usize..1024, 1..40)) {
            let l = CpuList::of(cpus.iter().copied()).expect("non-empty");
            let back: CpuList = l.to_string().parse().expect("own output parses");
            prop_assert_eq!(back.cpus(), l.cpus());
            prop_assert!(cpus.iter().copied().eq(l.cpus().iter().copied()));
        }
    }
}
