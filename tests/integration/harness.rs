//! Harness of the multi-process tests: locates (and builds, once per test binary) the pipeline's
//! process binaries, starts them with a unique iceoryx2 prefix, waits for their `READY` lines,
//! bounds every wait, and always cleans up (kills and reaps the children, removes the prefix's
//! files) when the [`Run`] is dropped, also when a test fails.
//!
//! Binaries: `CARGO_BIN_EXE_<name>` exists only for binaries of the test's own package, so the
//! harness runs `cargo build` for the process packages once, in the profile of the test binary
//! (`cargo test --release` builds them in `target/release`), and takes them from the directory
//! above the test executable (`target/<profile>/`). `SOFTARM_BIN_DIR` names another directory
//! and skips the build.

use std::ffi::OsStr;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Output, Stdio};
use std::sync::OnceLock;
use std::sync::mpsc;
use std::time::{Duration, Instant};

use nix::sys::signal::{Signal, kill};
use nix::unistd::Pid;
use softarm::services::{RunConfig, cleanup_prefix, files_of_prefix};

/// The packages whose binaries the tests run.
pub const PACKAGES: [&str; 12] = [
    "softarm-cli",
    "softarm-camera-udp",
    "softarm-camera-replay",
    "softarm-camera-v4l",
    "softarm-rig-sim",
    "softarm-camera-sim",
    "softarm-estimator",
    "softarm-feedforward",
    "softarm-smc",
    "softarm-pressure-io",
    "softarm-recorder",
    "softarm-launch",
];

/// The pipeline's stages in the order a launcher starts them (consumers before producers on
/// the critical path).
pub use softarm::pipeline::STAGES;

/// Time for a process to open its ports and print READY (a loaded 2-core machine).
pub const READY_TIMEOUT: Duration = Duration::from_secs(60);

/// The repository root.
pub fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .map_or_else(|| PathBuf::from(".."), Path::to_path_buf)
}

/// The directory of the process binaries, built once per test binary.
pub fn bin_dir() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        if let Ok(d) = std::env::var("SOFTARM_BIN_DIR") {
            return PathBuf::from(d);
        }
        // target/<profile>/deps/integration-<hash> -> target/<profile>
        let dir = softarm::pipeline::bin_dir().unwrap_or_else(|e| panic!("{e}"));
        let profile = dir
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
        let mut cmd = Command::new(cargo);
        cmd.arg("build").current_dir(workspace_root());
        match profile.as_str() {
            "debug" => {}
            "release" => {
                cmd.arg("--release");
            }
            other => {
                cmd.args(["--profile", other]);
            }
        }
        for p in PACKAGES {
            cmd.args(["-p", p]);
        }
        let status = cmd
            .status()
            .expect("running cargo build for the process binaries");
        assert!(
            status.success(),
            "cargo build of the process binaries failed"
        );
        dir
    })
}

/// A child process of a run, with its stdout lines.
struct Stage {
    name: String,
    child: Child,
    lines: mpsc::Receiver<String>,
    status: Option<ExitStatus>,
}

/// One multi-process run with its own prefix and directory; dropping it kills what still runs,
/// reaps every child and removes the prefix's files and the directory.
pub struct Run {
    /// The run's iceoryx2 configuration (its unique prefix).
    pub cfg: RunConfig,
    /// A directory for the run's files (logs).
    pub dir: PathBuf,
    stages: Vec<Stage>,
}

impl Run {
    /// A run with a unique prefix tagged `tag`.
    pub fn new(tag: &str) -> Self {
        let cfg = RunConfig::unique(tag);
        let dir = std::env::temp_dir().join(format!("softarm-test-{}", cfg.prefix()));
        std::fs::create_dir_all(&dir).expect("run directory");
        Self {
            cfg,
            dir,
            stages: Vec::new(),
        }
    }

    /// The run's prefix.
    pub fn prefix(&self) -> &str {
        self.cfg.prefix()
    }

    /// Starts `program` (a binary name in [`bin_dir`], or a path) with `args`, the run's prefix
    /// in the environment and stderr in `<dir>/<name>.err`; returns at once.
    pub fn spawn(&mut self, name: &str, program: &Path, args: &[String], env: &[(&str, &str)]) {
        let err = std::fs::File::create(self.dir.join(format!("{name}.err"))).expect("stderr file");
        let mut cmd = Command::new(program);
        cmd.args(args)
            .env(softarm::services::PREFIX_ENV, self.prefix())
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(err);
        for (k, v) in env {
            cmd.env(k, v);
        }
        let mut child = cmd
            .spawn()
            .unwrap_or_else(|e| panic!("cannot start {}: {e}", program.display()));
        let stdout = child.stdout.take().expect("piped stdout");
        let (tx, rx) = mpsc::channel();
        std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines().map_while(Result::ok) {
                if tx.send(line).is_err() {
                    break;
                }
            }
        });
        self.stages.push(Stage {
            name: name.to_string(),
            child,
            lines: rx,
            status: None,
        });
    }

    /// Starts the stage `name` of [`bin_dir`] and waits up to `timeout` for its `READY` line.
    pub fn start(&mut self, name: &str, args: &[String], timeout: Duration) {
        let program = bin_dir().join(name);
        self.spawn(name, &program, args, &[]);
        let stage = self.stages.last().expect("just spawned");
        let want = format!("READY {name}");
        let deadline = Instant::now() + timeout;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            match stage.lines.recv_timeout(left) {
                Ok(line) if line == want => return,
                Ok(_) => {}
                Err(_) => panic!(
                    "{name} did not print `{want}` within {timeout:?}; stderr:\n{}",
                    self.stderr(name)
                ),
            }
        }
    }

    /// Starts the stages `names` in turn with `args` (the recorder also with `--log log`),
    /// each once the one before printed READY ([`READY_TIMEOUT`]).
    pub fn start_stages(&mut self, names: &[&str], args: &[String], log: &Path) {
        for name in names {
            let mut a = args.to_vec();
            if *name == "recorder" {
                a.extend(["--log".to_string(), log.display().to_string()]);
            }
            self.start(name, &a, READY_TIMEOUT);
        }
    }

    /// [`Run::wait_all`], and every child must have succeeded: panics with their exit
    /// statuses and every stderr if one failed.
    pub fn wait_all_ok(&mut self, timeout: Duration) {
        let statuses = self.wait_all(timeout);
        assert!(
            statuses.iter().all(|(_, s)| s.success()),
            "a process failed: {statuses:?}\n{}",
            self.all_stderr()
        );
    }

    /// Waits up to `timeout` for every child to exit; returns their exit statuses by name.
    pub fn wait_all(&mut self, timeout: Duration) -> Vec<(String, ExitStatus)> {
        let deadline = Instant::now() + timeout;
        loop {
            for s in &mut self.stages {
                if s.status.is_none() {
                    s.status = s.child.try_wait().expect("try_wait");
                }
            }
            if self.stages.iter().all(|s| s.status.is_some()) {
                return self
                    .stages
                    .iter()
                    .filter_map(|s| s.status.map(|st| (s.name.clone(), st)))
                    .collect();
            }
            if Instant::now() > deadline {
                let running: Vec<_> = self
                    .stages
                    .iter()
                    .filter(|s| s.status.is_none())
                    .map(|s| s.name.clone())
                    .collect();
                panic!(
                    "still running after {timeout:?}: {running:?}\n{}",
                    self.all_stderr()
                );
            }
            std::thread::sleep(Duration::from_millis(50));
        }
    }

    /// Hang guard of [`Run::terminate`].
    const TERMINATE_TIMEOUT: Duration = Duration::from_secs(60);

    /// Sends SIGTERM to the (last started) child `name` and waits (hang guard 60 s) for its
    /// exit; its exit status.
    pub fn terminate(&mut self, name: &str) -> ExitStatus {
        let i = self.index(name);
        let s = &mut self.stages[i];
        if s.status.is_none() {
            s.status = s.child.try_wait().expect("try_wait");
        }
        // Not yet reaped (the pid is still the child's): signal it.
        if s.status.is_none() {
            let pid = Pid::from_raw(i32::try_from(s.child.id()).expect("pid"));
            let _ = kill(pid, Signal::SIGTERM);
        }
        self.wait(name, Self::TERMINATE_TIMEOUT)
    }

    /// The index of the last started child `name`.
    fn index(&self, name: &str) -> usize {
        self.stages
            .iter()
            .rposition(|s| s.name == name)
            .unwrap_or_else(|| panic!("no stage {name}"))
    }

    /// Waits up to `timeout` for the (last started) child `name` to exit; its exit status.
    /// Panics with its stderr if it is still running then.
    pub fn wait(&mut self, name: &str, timeout: Duration) -> ExitStatus {
        let i = self.index(name);
        let deadline = Instant::now() + timeout;
        loop {
            let s = &mut self.stages[i];
            if s.status.is_none() {
                s.status = s.child.try_wait().expect("try_wait");
            }
            if let Some(status) = s.status {
                return status;
            }
            assert!(
                Instant::now() < deadline,
                "{name} still running after {timeout:?}; stderr:\n{}",
                self.stderr(name)
            );
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// Every stdout line of the exited child `name` not yet taken, up to the end of its output
    /// (the reader thread may still be passing on the last lines when the child has exited);
    /// `timeout` is a hang guard, after which the lines received so far are returned.
    pub fn stdout_to_end(&self, name: &str, timeout: Duration) -> Vec<String> {
        let deadline = Instant::now() + timeout;
        let mut lines = Vec::new();
        for s in self.stages.iter().filter(|s| s.name == name) {
            while let Ok(line) = s
                .lines
                .recv_timeout(deadline.saturating_duration_since(Instant::now()))
            {
                lines.push(line);
            }
        }
        lines
    }

    /// Every stdout line of `name` received so far (after its READY line).
    pub fn stdout(&self, name: &str) -> Vec<String> {
        self.stages
            .iter()
            .filter(|s| s.name == name)
            .flat_map(|s| s.lines.try_iter().collect::<Vec<_>>())
            .collect()
    }

    /// The process id of the (last started) child `name`.
    pub fn pid(&self, name: &str) -> u32 {
        self.stages
            .iter()
            .rev()
            .find(|s| s.name == name)
            .map(|s| s.child.id())
            .unwrap_or_else(|| panic!("no stage {name}"))
    }

    /// The stderr of `name`.
    pub fn stderr(&self, name: &str) -> String {
        std::fs::read_to_string(self.dir.join(format!("{name}.err"))).unwrap_or_default()
    }

    /// The stderr of every stage, headed by its name.
    pub fn all_stderr(&self) -> String {
        self.stages
            .iter()
            .map(|s| format!("--- {} ---\n{}", s.name, self.stderr(&s.name)))
            .collect::<Vec<_>>()
            .join("\n")
    }

    /// The files of the run's prefix in /dev/shm and /tmp/iceoryx2.
    pub fn leftovers(&self) -> Vec<PathBuf> {
        files_of_prefix(self.prefix()).unwrap_or_default()
    }
}

impl Drop for Run {
    fn drop(&mut self) {
        for s in &mut self.stages {
            if s.status.is_none() {
                let _ = s.child.kill();
                let _ = s.child.wait();
            }
        }
        let _ = cleanup_prefix(self.prefix());
        if std::env::var_os("SOFTARM_KEEP_TEST_DIR").is_none() {
            let _ = std::fs::remove_dir_all(&self.dir);
        }
    }
}

/// The common flags of a lockstep run of `scenario` with the run's prefix.
pub fn lockstep_args(run: &Run, scenario: &str) -> Vec<String> {
    args(&[
        "--clock",
        "lockstep",
        "--scenario",
        scenario,
        "--prefix",
        run.prefix(),
    ])
}

/// Command-line arguments as owned strings.
pub fn args(list: &[&str]) -> Vec<String> {
    list.iter().map(ToString::to_string).collect()
}

/// Runs the `softarm` command of [`bin_dir`] with `args` to its end; its output.
pub fn softarm<I, S>(args: I) -> Output
where
    I: IntoIterator<Item = S>,
    S: AsRef<OsStr>,
{
    Command::new(bin_dir().join("softarm"))
        .args(args)
        .output()
        .expect("running softarm")
}

/// [`softarm`], which must succeed: panics with its stderr if it fails.
pub fn softarm_ok<I, S>(args: I) -> Output
where
    I: IntoIterator<Item = S>,
    S: AsRef<OsStr>,
{
    let out = softarm(args);
    assert!(
        out.status.success(),
        "softarm failed ({}):\n{}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// Asserts that `text` contains every one of `parts`, naming the first missing one.
pub fn assert_contains_all(text: &str, parts: &[&str]) {
    for part in parts {
        assert!(text.contains(part), "`{part}` missing in:\n{text}");
    }
}

/// `text` without ANSI colour sequences (the processes' log lines are coloured).
pub fn strip_ansi(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    let mut chars = text.chars();
    while let Some(c) = chars.next() {
        if c == '\u{1b}' {
            for d in chars.by_ref() {
                if d.is_ascii_alphabetic() {
                    break;
                }
            }
        } else {
            out.push(c);
        }
    }
    out
}

/// Whether a test needing the iceoryx2 Python package must be skipped: true, with the reason
/// printed, when `python3 -c "import iceoryx2"` fails and the environment variable `CI` is not
/// set. With `CI` set (CI services set it: GitHub Actions, GitLab CI) a missing package is a failure,
/// not a skip: this panics with the import error, so that a CI run cannot pass without the
/// test having run.
pub fn skip_without_python_iceoryx2() -> bool {
    skip_without_python_module(
        "iceoryx2",
        std::env::var_os("CI").is_some_and(|v| !v.is_empty()),
    )
}

/// Whether a test needing the Python module `module` must be skipped: false if python3 imports
/// it; else true outside CI (the reason printed), and a panic with the import error if `ci`.
fn skip_without_python_module(module: &str, ci: bool) -> bool {
    let missing = match Command::new("python3")
        .args(["-c", &format!("import {module}")])
        .output()
    {
        Ok(o) if o.status.success() => return false,
        Ok(o) => String::from_utf8_lossy(&o.stderr).trim().to_string(),
        Err(e) => format!("python3 not runnable: {e}"),
    };
    assert!(
        !ci,
        "CI is set, so this test must not skip, but python3 cannot import {module} ({missing}); install it (`python3 -m pip install iceoryx2==0.10.0`)"
    );
    println!("skipped: python3 cannot import {module} ({missing}); with CI set this fails");
    true
}

/// The CI rule of the Python tests: a module python3 cannot import skips the test outside CI
/// and fails it with `CI` set; an importable one runs it in both.
#[test]
fn python_tests_fail_in_ci_when_the_module_is_missing() {
    let missing = "softarm_no_such_module";
    assert!(skip_without_python_module(missing, false));
    let in_ci = std::panic::catch_unwind(|| skip_without_python_module(missing, true));
    let msg = in_ci.expect_err("CI set: a missing module must fail the test");
    let text = msg.downcast_ref::<String>().cloned().unwrap_or_default();
    assert!(
        text.contains("CI is set") && text.contains(missing),
        "{text}"
    );
    // An importable module runs the test, in CI or not (where python3 itself runs).
    let python = Command::new("python3").args(["-c", "pass"]).output();
    if python.is_ok_and(|o| o.status.success()) {
        assert!(!skip_without_python_module("sys", true));
        assert!(!skip_without_python_module("sys", false));
    }
}
