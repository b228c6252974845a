//! CPU placement of a pipeline process (`--cpus LIST`), and its real-time scheduling
//! (`softarm-launch --realtime`: [`realtime_priority`], [`apply_realtime`]).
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

/// Environment variable in which the launcher (`softarm-launch --realtime`) hands a stage its
/// SCHED_FIFO priority ([`realtime_priority`]); the stage applies it first thing
/// ([`apply_realtime`], from [`super::supervision::watch_launcher`]).
pub const REALTIME_ENV: &str = "SOFTARM_REALTIME_PRIORITY";

/// The SCHED_FIFO priority (1-99) of stage `name` in a `--realtime` run, `None` for a stage
/// that stays at the normal priority (the recorder, the feedforward; the launcher itself).
/// The last stage of the chain highest, so that a command once computed is written before a
/// new frame is processed: pressure-io 49, smc 47, estimator 45, the camera 43, rig-sim 41
/// (the simulated plant, below the chain it feeds). All below 50, the priority of the kernel's
/// threaded interrupts. Every stage waits on events or a timer (no busy poll): a SCHED_FIFO
/// stage that spun would take its core from everything else.
pub fn realtime_priority(name: &str) -> Option<u8> {
    match Stage::from_name(name)? {
        Stage::PressureIo => Some(49),
        Stage::Smc => Some(47),
        Stage::Estimator => Some(45),
        Stage::Camera(_) => Some(43),
        Stage::RigSim => Some(41),
        Stage::Recorder | Stage::Feedforward => None,
    }
}

/// The priority of [`REALTIME_ENV`], if set (1-99).
pub fn realtime_priority_from_env() -> Option<u8> {
    std::env::var(REALTIME_ENV)
        .ok()?
        .trim()
        .parse::<u8>()
        .ok()
        .filter(|p| (1..=99).contains(p))
}

/// What to do where the system refuses a real-time priority.
const RTPRIO_ADVICE: &str = "allow real-time priorities for the user that starts the launcher \
     (`ulimit -r 99` in its shell, `<user> - rtprio 99` in /etc/security/limits.conf, or \
     CAP_SYS_NICE: `sudo setcap cap_sys_nice+ep` on the stage binaries; in a container, \
     `--cap-add SYS_NICE` and real-time CPU time for its cgroup), or run without --realtime";

/// Makes the calling process a real-time one: its memory locked (`mlockall`, current and
/// future pages: no page fault in the control loop) and its thread on SCHED_FIFO at
/// `priority` (threads it starts later inherit the policy). Call it before the process starts
/// any thread. What the system refuses is skipped, and returned as a warning naming the
/// error and what to do; the process runs on without it.
pub fn apply_realtime(priority: u8) -> Vec<String> {
    use iceoryx2_bb_posix::memory_lock::{LockMode, MemoryLock, MemoryLockAllError};
    use iceoryx2_bb_posix::process::{Process, ProcessGetSchedulerError, ProcessSetSchedulerError};
    use iceoryx2_bb_posix::scheduler::Scheduler;
    let mut warnings = Vec::new();
    // With a limit on locked memory, MCL_FUTURE would make every later mapping past it fail
    // (an iceoryx2 port, a thread's stack): lock only when nothing limits it.
    match memlock_limit() {
        MemlockLimit::Unlimited => {
            let locked = MemoryLock::lock_all(LockMode::LockAllPagesCurrentlyMapped)
                .and_then(|()| MemoryLock::lock_all(LockMode::LockAllPagesThatBecomeMapped));
            if let Err(e) = locked {
                let errno = match e {
                    MemoryLockAllError::UnableToLock => "EAGAIN (not all pages could be locked)",
                    MemoryLockAllError::WouldExceedMainMemory => "ENOMEM (not enough memory)",
                    MemoryLockAllError::InsufficientPermissions => "EPERM (not permitted)",
                    MemoryLockAllError::UnknownError(_) => "an unknown error",
                };
                warnings.push(format!(
                    "--realtime: mlockall refused: {errno}; running on with pageable memory \
                     (`ulimit -l unlimited`, `<user> - memlock unlimited` in \
                     /etc/security/limits.conf, or CAP_IPC_LOCK)"
                ));
            }
        }
        MemlockLimit::Bytes(n) => warnings.push(format!(
            "--realtime: memory not locked: locked memory is limited to {} kB here \
             (`ulimit -l unlimited`, `<user> - memlock unlimited` in /etc/security/limits.conf, \
             or CAP_IPC_LOCK); running on with pageable memory",
            n / 1024
        )),
    }
    let mut me = Process::from_self();
    match me.set_scheduler(Scheduler::Fifo) {
        Ok(_) => {
            // iceoryx2 scales priorities to 0..=255 over the policy's range (1..=99 for
            // SCHED_FIFO): the first value of the scale that lands on `priority`.
            let scaled = (0..=u8::MAX)
                .find(|&s| fifo_priority_of_scaled(s) == i32::from(priority))
                .unwrap_or(u8::MAX);
            if let Err(e) = me.set_priority(scaled) {
                let errno = match e {
                    ProcessGetSchedulerError::InsufficientPermissions => "EPERM (not permitted)",
                    _ => "an error",
                };
                warnings.push(format!(
                    "--realtime: SCHED_FIFO priority {priority} refused: {errno}; running at \
                     SCHED_FIFO's lowest priority ({RTPRIO_ADVICE})"
                ));
            }
        }
        Err(e) => {
            let errno = match e {
                ProcessSetSchedulerError::InsufficientPermissions => {
                    "EPERM (operation not permitted)"
                }
                ProcessSetSchedulerError::UnknownProcessId => "ESRCH",
                _ => "an unknown error",
            };
            warnings.push(format!(
                "--realtime: SCHED_FIFO priority {priority} refused: {errno}; running on at \
                 the normal priority ({RTPRIO_ADVICE})"
            ));
        }
    }
    warnings
}

/// iceoryx2-bb-posix's mapping of its 0..=255 scale onto SCHED_FIFO's 1..=99
/// (`Scheduler::policy_specific_priority`, crate-private: repeated here).
fn fifo_priority_of_scaled(scaled: u8) -> i32 {
    let relative = f32::from(scaled) / f32::from(u8::MAX);
    (98.0 * relative) as i32 + 1
}

/// The locked-memory limit of this process.
enum MemlockLimit {
    Unlimited,
    Bytes(u64),
}

/// RLIMIT_MEMLOCK (`Max locked memory` of /proc/self/limits), unlimited with CAP_IPC_LOCK
/// (which ignores it).
fn memlock_limit() -> MemlockLimit {
    let cap_ipc_lock = std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            let hex = s
                .lines()
                .find_map(|l| l.strip_prefix("CapEff:"))?
                .trim()
                .to_string();
            u64::from_str_radix(&hex, 16).ok()
        })
        .is_some_and(|caps| caps & (1 << 14) != 0);
    if cap_ipc_lock {
        return MemlockLimit::Unlimited;
    }
    let soft = std::fs::read_to_string("/proc/self/limits")
        .ok()
        .and_then(|s| {
            let line = s.lines().find(|l| l.starts_with("Max locked memory"))?;
            line.trim_start_matches("Max locked memory")
                .split_whitespace()
                .next()
                .map(str::to_string)
        });
    match soft.as_deref() {
        Some("unlimited") => MemlockLimit::Unlimited,
        Some(n) => MemlockLimit::Bytes(n.parse().unwrap_or(0)),
        None => MemlockLimit::Bytes(0),
    }
}

/// A process's scheduling as the kernel reports it (`/proc/PID/stat`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Scheduling {
    /// The policy number (0 SCHED_OTHER, 1 SCHED_FIFO, 2 SCHED_RR, 3 SCHED_BATCH, 5
    /// SCHED_IDLE, 6 SCHED_DEADLINE).
    pub policy: u32,
    /// The real-time priority (0 outside the real-time policies).
    pub rt_priority: u32,
    /// Locked memory, kB (`VmLck` of /proc/PID/status).
    pub locked_kb: u64,
}

impl Scheduling {
    /// The policy's name (`SCHED_FIFO`, ...).
    pub fn policy_name(&self) -> &'static str {
        match self.policy {
            0 => "SCHED_OTHER",
            1 => "SCHED_FIFO",
            2 => "SCHED_RR",
            3 => "SCHED_BATCH",
            5 => "SCHED_IDLE",
            6 => "SCHED_DEADLINE",
            _ => "an unknown policy",
        }
    }
}

impl fmt::Display for Scheduling {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.policy {
            1 | 2 => write!(f, "{} {}", self.policy_name(), self.rt_priority)?,
            _ => f.write_str(self.policy_name())?,
        }
        if self.locked_kb > 0 {
            write!(f, ", {} kB locked", self.locked_kb)
        } else {
            f.write_str(", memory not locked")
        }
    }
}

/// The scheduling of process `pid` (its main thread), `None` if it is gone.
pub fn scheduling_of(pid: u32) -> Option<Scheduling> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // `pid (comm) S ...`: field 3 (the state) follows the last `)`; rt_priority is field 40,
    // policy field 41 (proc(5)).
    let fields: Vec<&str> = stat.rsplit_once(')')?.1.split_whitespace().collect();
    let rt_priority = fields.get(40 - 3)?.parse().ok()?;
    let policy = fields.get(41 - 3)?.parse().ok()?;
    let locked_kb = std::fs::read_to_string(format!("/proc/{pid}/status"))
        .ok()
        .and_then(|s| {
            s.lines()
                .find_map(|l| l.strip_prefix("VmLck:"))?
                .split_whitespace()
                .next()?
                .parse()
                .ok()
        })
        .unwrap_or(0);
    Some(Scheduling {
        policy,
        rt_priority,
        locked_kb,
    })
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

    /// The priorities of issue 15: the chain's last stage highest, the recorder, the
    /// feedforward normal; the iceoryx2 scale reaches every SCHED_FIFO priority.
    #[test]
    fn realtime_priorities_fall_along_the_chain() {
        let p = |n| realtime_priority(n);
        assert!(p("pressure-io") > p("smc"));
        assert!(p("smc") > p("estimator"));
        assert!(p("estimator") > p("camera"));
        assert!(p("camera") > p("rig-sim"));
        assert_eq!(p("camera-udp"), p("camera"));
        assert_eq!(p("recorder"), None);
        assert_eq!(p("feedforward"), None);
        for prio in 1..=99 {
            assert!(
                (0..=u8::MAX).any(|s| fifo_priority_of_scaled(s) == prio),
                "{prio}"
            );
        }
        assert_eq!(fifo_priority_of_scaled(0), 1);
        assert_eq!(fifo_priority_of_scaled(u8::MAX), 99);
    }

    /// This test process runs at the normal policy, read back from /proc.
    #[test]
    fn scheduling_is_read_from_proc() {
        let s = scheduling_of(std::process::id()).expect("this process");
        if s.policy == 0 {
            assert_eq!(s.rt_priority, 0);
            assert!(s.to_string().starts_with("SCHED_OTHER"));
        }
        assert_eq!(scheduling_of(u32::MAX), None);
    }
}
