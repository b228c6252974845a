//! The launcher as the tests start it: the flags that tie a run to the test's prefix and log,
//! the launcher binary or the `launch/softarm-launch` script started under a [`Run`] on the
//! harness's binaries, and its whole printed output once it has exited.

use std::path::Path;
use std::time::Duration;

use crate::harness::{Run, bin_dir, workspace_root};

/// The name of the launcher's stage in a [`Run`].
pub const LAUNCH: &str = "launch";

/// The launcher's flags for `run`: its prefix and the recorder's `log`, then `extra` (the
/// binaries' directory is added by [`spawn_launcher`] and [`spawn_launch_script`]).
pub fn launcher_args(run: &Run, log: &Path, extra: &[&str]) -> Vec<String> {
    let log = log.display().to_string();
    let mut a = crate::harness::args(&["--prefix", run.prefix(), "--log", &log]);
    a.extend(extra.iter().map(ToString::to_string));
    a
}

/// Starts the launcher binary of [`bin_dir`] with `--bin-dir` [`bin_dir`] and `args` as the
/// run's stage [`LAUNCH`]; returns at once.
pub fn spawn_launcher(run: &mut Run, args: &[String]) {
    let mut a = vec!["--bin-dir".to_string(), bin_dir().display().to_string()];
    a.extend_from_slice(args);
    run.spawn(LAUNCH, &bin_dir().join("softarm-launch"), &a, &[]);
}

/// Starts the script `launch/softarm-launch` with `args`, as a user runs it, as the run's
/// stage [`LAUNCH`], on the binaries of [`bin_dir`] (`SOFTARM_BIN_DIR`, no build); returns at
/// once.
pub fn spawn_launch_script(run: &mut Run, args: &[String]) {
    let bins = bin_dir().display().to_string();
    run.spawn(
        LAUNCH,
        &workspace_root().join("launch/softarm-launch"),
        args,
        &[("SOFTARM_NO_BUILD", "1"), ("SOFTARM_BIN_DIR", &bins)],
    );
}

/// Waits up to `timeout` for the launcher and whatever else `run` started to exit; returns
/// the launcher's whole stdout. Panics with it and every stderr if any of them failed.
pub fn launcher_output(run: &mut Run, timeout: Duration) -> String {
    let statuses = run.wait_all(timeout);
    let out = run
        .stdout_to_end(LAUNCH, Duration::from_secs(10))
        .join("\n");
    assert!(
        statuses.iter().all(|(_, s)| s.success()),
        "launcher failed: {statuses:?}\nstdout:\n{out}\nstderr:\n{}",
        run.all_stderr()
    );
    out
}

/// Hang guard of [`launch_to_end`].
const LAUNCH_TIMEOUT: Duration = Duration::from_secs(300);

/// Runs the launcher binary with `args` ([`spawn_launcher`]) and whatever `run` already
/// started to the end ([`launcher_output`], hang guard 300 s); the launcher's stdout.
pub fn launch_to_end(run: &mut Run, args: &[String]) -> String {
    spawn_launcher(run, args);
    launcher_output(run, LAUNCH_TIMEOUT)
}
