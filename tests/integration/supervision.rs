//! Issue 15, items 1 and 2: a real-time `reach` run under the launcher, and the launcher
//! stopped by a signal (SIGINT, SIGTERM, SIGHUP: a clean stop with its table and exit code
//! 128 + the signal), killed (SIGKILL: the kernel's parent-death signal stops every stage) or
//! frozen (SIGSTOP: pressure-io's heartbeat watch stops it). In each case every stage exits,
//! pressure-io's last write in the recorder's log is its safe pressures, written after the
//! signal, and no file of the run's prefix is left in /dev/shm or /tmp/iceoryx2.
//!
//! The delays (signal to the first safe write, signal to the last stage's exit) are wall-clock
//! figures: printed, and held to the 100 ms of issue 15 only with SOFTARM_STRICT_TIMING=1 (an
//! unloaded machine), like the fault tests' safe-state delays; what is asserted always is the
//! order of events and the evidence in the log.

use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

use softarm::msg::AppliedPressure;
use softarm::pipeline::monotonic_ns;
use softarm::pipeline::replay::Samples;
use softarm::record;

use crate::harness::{Run, assert_contains_all, strip_ansi};
use crate::launcher::{LAUNCH, launcher_args, spawn_launcher};

/// Issue 15: every stage stopped and pressure-io safe within 100 ms of the launcher's loss.
const STOP_WITHIN: Duration = Duration::from_millis(100);

/// Hang guard of every wait here (a loaded 2-core machine).
const HANG_GUARD: Duration = Duration::from_secs(90);

/// How the launcher is lost or stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Loss {
    /// `kill -<name>`, the launcher's clean stop (SIGINT, SIGTERM, SIGHUP).
    Stop(&'static str, i32),
    /// `kill -KILL`: nothing of the launcher runs any more.
    Kill,
    /// `kill -INT` then at once `kill -CONT`, as `timeout -s INT` does.
    InterruptThenContinue,
}

/// Sends `signal` to `pid` through kill(1).
fn signal(pid: u32, signal: &str) {
    let status = Command::new("kill")
        .args([signal, &pid.to_string()])
        .status()
        .expect("running kill");
    assert!(status.success(), "kill {signal} {pid} failed");
}

/// Whether process `pid` has exited (gone, or a zombie nobody has reaped yet).
fn exited(pid: u32) -> bool {
    match std::fs::read_to_string(format!("/proc/{pid}/stat")) {
        Err(_) => true,
        // `pid (comm) S ...`: the state follows the last `)`.
        Ok(stat) => stat
            .rsplit_once(')')
            .and_then(|(_, rest)| rest.split_whitespace().next())
            .is_some_and(|state| state == "Z" || state == "X"),
    }
}

/// The stages' pids from the launcher's `started <name> (pid N)` lines.
fn stage_pids(lines: &[String]) -> Vec<(String, u32)> {
    lines
        .iter()
        .filter_map(|l| {
            let rest = l.strip_prefix("softarm-launch: started ")?;
            let (name, pid) = rest.split_once(" (pid ")?;
            Some((name.to_string(), pid.trim_end_matches(')').parse().ok()?))
        })
        .collect()
}

/// What a lost or stopped launcher left: the launcher's stdout and stderr, when every stage
/// was gone, and the log.
struct Outcome {
    out: String,
    err: String,
    status: std::process::ExitStatus,
    t_signal_ns: u64,
    all_stopped_after: Duration,
    applied: Vec<AppliedPressure>,
}

/// A real-time `reach` run (30 s, far longer than the test) under the launcher; `loss` 4.5 s
/// after the camera started: past the 3 s pre-roll, so that the run has scored ticks and an
/// error table to print.
fn lose_launcher(tag: &str, loss: Loss) -> Outcome {
    lose_launcher_after(tag, loss, Duration::from_millis(4500))
}

/// [`lose_launcher`], `after` the pipeline started (its seven stages' start lines seen).
fn lose_launcher_after(tag: &str, loss: Loss, after: Duration) -> Outcome {
    let mut run = Run::new(tag);
    let log = run.dir.join("run.log");
    let args = launcher_args(&run, &log, &["--scenario", "reach", "--duration", "30"]);
    spawn_launcher(&mut run, &args);
    let mut seen = Vec::new();
    let deadline = Instant::now() + HANG_GUARD;
    while !seen
        .iter()
        .any(|l: &String| l.contains("started camera (pid"))
    {
        seen.extend(run.stdout(LAUNCH));
        assert!(
            Instant::now() < deadline,
            "the pipeline did not start:\n{}\n{}",
            seen.join("\n"),
            run.all_stderr()
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    let pids = stage_pids(&seen);
    assert_eq!(pids.len(), 7, "seven stages: {pids:?}");
    std::thread::sleep(after);
    let launcher = run.pid(LAUNCH);
    let t_signal_ns = monotonic_ns();
    let t_signal = Instant::now();
    match loss {
        Loss::Stop(name, _) => signal(launcher, &format!("-{name}")),
        Loss::Kill => signal(launcher, "-KILL"),
        Loss::InterruptThenContinue => {
            signal(launcher, "-INT");
            signal(launcher, "-CONT");
        }
    }
    // Every stage exits (the launcher's stop, or on their own once it is lost).
    let mut all_stopped_after = None;
    while all_stopped_after.is_none() {
        if pids.iter().all(|(_, p)| exited(*p)) {
            all_stopped_after = Some(t_signal.elapsed());
        }
        let running: Vec<_> = pids.iter().filter(|(_, p)| !exited(*p)).collect();
        assert!(
            t_signal.elapsed() < HANG_GUARD,
            "{loss:?}: still running {running:?}\n{}",
            run.all_stderr()
        );
        std::thread::sleep(Duration::from_millis(2));
    }
    let status = run.wait(LAUNCH, HANG_GUARD);
    seen.extend(run.stdout_to_end(LAUNCH, Duration::from_secs(10)));
    let err = strip_ansi(&run.stderr(LAUNCH));
    let out = seen.join("\n");
    // Nothing of the run is left: the launcher's cleanup, or the last stage's.
    assert_eq!(
        run.leftovers(),
        Vec::<std::path::PathBuf>::new(),
        "{loss:?}: files of the run left\n{out}\n{err}"
    );
    let applied = applied_of(&log, &err);
    Outcome {
        out,
        err,
        status,
        t_signal_ns,
        all_stopped_after: all_stopped_after.unwrap_or_default(),
        applied,
    }
}

fn applied_of(log: &Path, err: &str) -> Vec<AppliedPressure> {
    let log = record::read_log(log).unwrap_or_else(|e| panic!("the run's log: {e}\n{err}"));
    Samples::of(&log).applied
}

/// The evidence of a safe stop: pressure-io's last write in the log is its safe pressures
/// (`hold`: the last command written before the signal), written after the signal; the first
/// safe write after the signal and the last exit are printed (and held to 100 ms with
/// SOFTARM_STRICT_TIMING=1). Returns the first safe write's delay, ns.
fn assert_safe_stop(o: &Outcome, what: &str) -> u64 {
    let last = o.applied.last().expect("applied pressures in the log");
    assert_ne!(
        last.flags & AppliedPressure::FLAG_SAFE_STATE,
        0,
        "{what}: pressure-io's last write is not safe: {last:?}\n{}",
        o.err
    );
    assert!(
        last.t_written_ns > o.t_signal_ns,
        "{what}: no write after the signal"
    );
    let first_safe = o
        .applied
        .iter()
        .position(|a| {
            a.t_written_ns > o.t_signal_ns && a.flags & AppliedPressure::FLAG_SAFE_STATE != 0
        })
        .expect("a safe write after the signal");
    // From the first safe write on, nothing but safe writes (no command written again).
    assert!(
        o.applied[first_safe..]
            .iter()
            .all(|a| a.flags & AppliedPressure::FLAG_SAFE_STATE != 0),
        "{what}: a command was written after the safe state"
    );
    // `hold`: the safe pressures are the last command written before them.
    let before = o.applied[..first_safe]
        .iter()
        .rev()
        .find(|a| a.flags & AppliedPressure::FLAG_SAFE_STATE == 0)
        .expect("commands written before the signal");
    assert_eq!(
        last.pressures_pa, before.pressures_pa,
        "{what}: held pressures"
    );
    // pressure-io stopped through its own stop path (which writes the safe pressures).
    assert!(o.err.contains("pressure-io stopped"), "{what}:\n{}", o.err);
    let delay = o.applied[first_safe].t_written_ns - o.t_signal_ns;
    eprintln!(
        "{what}: first safe write {:.1} ms after the signal, every stage gone after {:.1} ms",
        delay as f64 * 1e-6,
        o.all_stopped_after.as_secs_f64() * 1e3
    );
    if std::env::var_os("SOFTARM_STRICT_TIMING").is_some() {
        assert!(
            Duration::from_nanos(delay) <= STOP_WITHIN,
            "{what}: safe after {delay} ns"
        );
        assert!(
            o.all_stopped_after <= STOP_WITHIN,
            "{what}: {:?}",
            o.all_stopped_after
        );
    }
    delay
}

/// SIGKILL of the launcher: every stage gets SIGTERM from the kernel (parent-death signal) and
/// stops, pressure-io writing its safe pressures first; the recorder records them; the last
/// stage removes the run's files.
#[test]
fn sigkill_of_the_launcher_stops_every_stage_safely_and_cleans_up() {
    let o = lose_launcher("lkil", Loss::Kill);
    use std::os::unix::process::ExitStatusExt as _;
    assert_eq!(o.status.signal(), Some(9), "{:?}", o.status);
    assert_safe_stop(&o, "SIGKILL of the launcher");
    assert!(
        o.err.contains("the launcher is gone: removed the run's"),
        "the last stage cleans up:\n{}",
        o.err
    );
}

/// SIGSTOP of the launcher: it is alive but silent; pressure-io's heartbeat watch (100 ms)
/// writes the safe pressures and stops it (the other stages run on until the launcher runs
/// again and stops them: only pressure-io is checked here, then the launcher is continued).
#[test]
fn a_frozen_launcher_puts_pressure_io_in_its_safe_state() {
    let mut run = Run::new("lfrz");
    let log = run.dir.join("run.log");
    let args = launcher_args(&run, &log, &["--scenario", "reach", "--duration", "30"]);
    spawn_launcher(&mut run, &args);
    let mut seen = Vec::new();
    let deadline = Instant::now() + HANG_GUARD;
    while !seen
        .iter()
        .any(|l: &String| l.contains("started camera (pid"))
    {
        seen.extend(run.stdout(LAUNCH));
        assert!(Instant::now() < deadline, "{}", run.all_stderr());
        std::thread::sleep(Duration::from_millis(20));
    }
    let pids = stage_pids(&seen);
    let pio = pids
        .iter()
        .find(|(n, _)| n == "pressure-io")
        .map(|(_, p)| *p)
        .expect("pressure-io's pid");
    std::thread::sleep(Duration::from_millis(1500));
    let launcher = run.pid(LAUNCH);
    let t_freeze = monotonic_ns();
    signal(launcher, "-STOP");
    let t0 = Instant::now();
    while !exited(pio) {
        assert!(
            t0.elapsed() < HANG_GUARD,
            "pressure-io runs on: {}",
            run.all_stderr()
        );
        std::thread::sleep(Duration::from_millis(2));
    }
    let gone_after = t0.elapsed();
    signal(launcher, "-CONT");
    // The launcher restarts pressure-io (a stage that exited early) or ends the run: stop it.
    signal(launcher, "-TERM");
    let _ = run.wait(LAUNCH, HANG_GUARD);
    let err = strip_ansi(&run.stderr(LAUNCH));
    assert!(
        err.contains("no heartbeat from the launcher: safe state and stop"),
        "{err}"
    );
    let applied = applied_of(&log, &err);
    // pressure-io's writes after the freeze: at most the heartbeat's 100 ms of commands, then
    // the safe pressures (the restarted pressure-io, if any, starts in its safe state).
    let first_safe = applied
        .iter()
        .find(|a| a.t_written_ns > t_freeze && a.flags & AppliedPressure::FLAG_SAFE_STATE != 0)
        .expect("a safe write after the freeze");
    eprintln!(
        "frozen launcher: pressure-io safe {:.1} ms after SIGSTOP, gone after {:.1} ms",
        (first_safe.t_written_ns - t_freeze) as f64 * 1e-6,
        gone_after.as_secs_f64() * 1e3
    );
    assert_eq!(run.leftovers(), Vec::<std::path::PathBuf>::new());
}

/// A clean stop by `sig`: exit code 128 + its number, the message, the error table, the safe
/// stop, no files left.
fn clean_stop(tag: &str, name: &'static str, number: i32, loss: Loss) {
    let o = lose_launcher(tag, loss);
    assert_eq!(
        o.status.code(),
        Some(128 + number),
        "{name}: exit status {:?}\n{}\n{}",
        o.status,
        o.out,
        o.err
    );
    assert!(
        o.err
            .contains(&format!("interrupted by {name}: stopping the pipeline")),
        "{}",
        o.err
    );
    assert_contains_all(
        &o.out,
        &[
            &format!("run interrupted by {name} after"),
            "| reach | camera | default |",
            "removed",
        ],
    );
    // Stopped at once: the run had 33 s to go.
    assert!(
        !o.out.contains("did not stop within") && !o.err.contains("did not stop within"),
        "a stage needed SIGKILL:\n{}",
        o.err
    );
    assert_safe_stop(&o, name);
}

/// Issue 15, item 2: SIGINT stops a real-time run at once: exit 130, the message, the table.
#[test]
fn sigint_stops_the_run_cleanly_with_exit_130() {
    clean_stop("lint", "SIGINT", 2, Loss::Stop("INT", 2));
}

/// SIGINT in the pre-roll (0.5 s after the start; the pre-roll is 3 s): exit 130 and the safe
/// stop as later, and the run says it has no error table, without calling that a failure.
#[test]
fn sigint_in_the_pre_roll_says_there_is_no_table() {
    let o = lose_launcher_after("lpre", Loss::Stop("INT", 2), Duration::from_millis(500));
    assert_eq!(
        o.status.code(),
        Some(130),
        "{:?}\n{}\n{}",
        o.status,
        o.out,
        o.err
    );
    assert_contains_all(
        &o.out,
        &[
            "run interrupted by SIGINT after",
            "no error table for the interrupted run",
        ],
    );
    assert!(
        !o.err.contains("report-table failed") && !o.out.contains("| reach | camera |"),
        "{}\n{}",
        o.out,
        o.err
    );
    assert_safe_stop(&o, "SIGINT in the pre-roll");
}

/// SIGTERM: exit 143.
#[test]
fn sigterm_stops_the_run_cleanly_with_exit_143() {
    clean_stop("lterm", "SIGTERM", 15, Loss::Stop("TERM", 15));
}

/// SIGHUP (a closed terminal, a lost ssh session) stops the run as SIGTERM does: exit 129.
#[test]
fn sighup_of_the_launcher_is_a_clean_stop() {
    clean_stop("lhup", "SIGHUP", 1, Loss::Stop("HUP", 1));
}

/// What broke (issue 15, item 2): `timeout -s INT` sends SIGCONT right after SIGINT, and
/// iceoryx2's one-slot signal latch kept only the SIGCONT: the run went on to its end.
#[test]
fn sigint_followed_by_sigcont_still_stops_the_run() {
    clean_stop("lcont", "SIGINT", 2, Loss::InterruptThenContinue);
}
