//! Cleanup: the resources of dead nodes (processes killed without their own cleanup), each
//! with its flavour's event mechanism, and the files a finished run leaves in `/dev/shm` and
//! under iceoryx2's root directory.

use std::path::{Path, PathBuf};

use iceoryx2::config::Config;
use iceoryx2::prelude::Node;
use iceoryx2::service::Service as IoxService;

use super::{BusError, Ipc, Result, RunConfig, SEM_NODE_SUFFIX, Sem};

/// Directory of POSIX shared memory on Linux, where iceoryx2 keeps its segments.
pub const SHM_DIR: &str = "/dev/shm";

/// Removes the resources of the dead nodes of the run `cfg` (processes killed without their
/// cleanup), each node with its own flavour: [`Sem`] for a node named `...`
/// [`SEM_NODE_SUFFIX`], [`Ipc`] otherwise. Best effort (a node that cannot be cleaned up now is
/// left for the next try, or for [`cleanup_prefix`] at the end of the run). Every
/// [`Bus::create`](super::Bus::create) calls it first, and every [`Bus`](super::Bus) when it is dropped.
pub fn remove_dead_nodes(cfg: &RunConfig) {
    sweep_dead::<Sem>(cfg, true);
    sweep_dead::<Ipc>(cfg, false);
}

fn sweep_dead<T: IoxService>(cfg: &RunConfig, sem: bool) {
    use iceoryx2::node::{NodeState, NodeView as _};
    let listed = Node::<T>::list(cfg.iceoryx(), |state| {
        if let NodeState::Dead(view) = state {
            let tagged = view
                .details()
                .as_ref()
                .is_some_and(|d| d.name().as_str().ends_with(SEM_NODE_SUFFIX));
            if tagged == sem
                && let Err(e) = view.try_remove_stale_resources()
            {
                tracing::debug!(error = ?e, "cannot remove a dead node's resources yet");
            }
        }
        iceoryx2::prelude::CallbackProgression::Continue
    });
    if let Err(e) = listed {
        tracing::debug!(error = ?e, prefix = cfg.prefix(), "cannot list the run's nodes");
    }
}

/// Removes the group and other permission bits of every file of `prefix` in `/dev/shm` that
/// has them. iceoryx2 0.10 creates its shared memory and files with mode 0600 (0400 for
/// static service descriptions) except the per-prefix global management segment
/// `<prefix>iox2_..._node....global_mgmt`, which it creates with global access (0666,
/// `iceoryx2/src/node/global_management_segment.rs`, `.enable_global_access(true)`; no
/// setting of its `Config` changes that). Every process of a run is the same user, so 0600
/// changes nothing for them. Best effort: a file removed meanwhile is skipped.
pub fn restrict_to_owner(prefix: &str) {
    use std::os::unix::fs::PermissionsExt as _;
    let Ok(entries) = std::fs::read_dir(SHM_DIR) else {
        return;
    };
    for e in entries.flatten() {
        if !e.file_name().to_string_lossy().starts_with(prefix) {
            continue;
        }
        if let Ok(m) = e.metadata()
            && m.is_file()
            && m.permissions().mode() & 0o077 != 0
        {
            let mode = m.permissions().mode() & 0o700;
            let _ = std::fs::set_permissions(e.path(), std::fs::Permissions::from_mode(mode));
        }
    }
}

/// The files a run with `prefix` left in `/dev/shm` and under iceoryx2's root directory
/// (`/tmp/iceoryx2`): every file whose name starts with the prefix.
pub fn files_of_prefix(prefix: &str) -> Result<Vec<PathBuf>> {
    let mut found = Vec::new();
    if prefix.is_empty() {
        return Ok(found);
    }
    collect(Path::new(SHM_DIR), prefix, false, &mut found)?;
    collect(&iceoryx_root(), prefix, true, &mut found)?;
    found.sort();
    Ok(found)
}

/// Removes every file a run with `prefix` left behind (see [`files_of_prefix`]), and the
/// per-node directories under `/tmp/iceoryx2/nodes` that this leaves empty (they are named by
/// node id, without the prefix); returns how many files were removed. Call it only when no
/// process of the run is alive any more: it also removes the files of live nodes.
pub fn cleanup_prefix(prefix: &str) -> Result<usize> {
    let files = files_of_prefix(prefix)?;
    let root = iceoryx_root();
    let mut parents: Vec<PathBuf> = Vec::new();
    let mut removed = 0;
    for path in files {
        if let Some(parent) = path.parent()
            && parent.starts_with(&root)
            && parent != root
            && !parents.iter().any(|p| p == parent)
        {
            parents.push(parent.to_path_buf());
        }
        let result = if path.is_dir() {
            std::fs::remove_dir_all(&path)
        } else {
            std::fs::remove_file(&path)
        };
        match result {
            Ok(()) => removed += 1,
            // Removed concurrently (e.g. by iceoryx2's own dead-node cleanup): fine.
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
            Err(source) => {
                return Err(BusError::Cleanup {
                    prefix: prefix.to_string(),
                    path,
                    source,
                });
            }
        }
    }
    // A node's directory, emptied: remove it. `remove_dir` refuses a directory that still
    // holds files (of another run), and iceoryx2's own `nodes` and `services` directories stay.
    let keep = [root.join("nodes"), root.join("services")];
    for dir in parents {
        if !keep.contains(&dir) {
            let _ = std::fs::remove_dir(&dir);
        }
    }
    Ok(removed)
}

/// How many nodes of the run `cfg` are alive (processes that hold a node of its prefix; dead
/// nodes, whose process is gone, are not counted).
pub fn live_nodes(cfg: &RunConfig) -> Result<usize> {
    let mut alive = 0;
    Node::<Ipc>::list(cfg.iceoryx(), |state| {
        if matches!(state, iceoryx2::node::NodeState::Alive(_)) {
            alive += 1;
        }
        iceoryx2::prelude::CallbackProgression::Continue
    })
    .map_err(|e| BusError::Cleanup {
        prefix: cfg.prefix().to_string(),
        path: PathBuf::from(SHM_DIR),
        source: std::io::Error::other(format!("listing the run's nodes: {e:?}")),
    })?;
    Ok(alive)
}

fn iceoryx_root() -> PathBuf {
    let cfg = Config::default();
    PathBuf::from(cfg.global.root_path().to_string())
}

fn collect(dir: &Path, prefix: &str, recurse: bool, out: &mut Vec<PathBuf>) -> Result<()> {
    let entries = match std::fs::read_dir(dir) {
        Ok(e) => e,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(()),
        Err(source) => {
            return Err(BusError::Cleanup {
                prefix: prefix.to_string(),
                path: dir.to_path_buf(),
                source,
            });
        }
    };
    for entry in entries.flatten() {
        let path = entry.path();
        let matches = entry.file_name().to_string_lossy().starts_with(prefix);
        let is_dir = entry.file_type().map(|t| t.is_dir()).unwrap_or(false);
        if matches {
            out.push(path);
        } else if recurse && is_dir {
            collect(&path, prefix, true, out)?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use std::collections::BTreeSet;
    use std::io::BufRead as _;
    use std::time::Duration;

    use iceoryx2::prelude::PortFactory as _;

    use super::*;
    use crate::msg::PressureCommand;
    use crate::services::testing::{ChildGuard, PrefixGuard};
    use crate::services::{Bus, CommandService, PREFIX_ENV};

    const CHILD_READY: &str = "SOFTARM-CHILD-READY";

    /// The child's side of a SIGKILL test: in the run named by [`PREFIX_ENV`], opens what
    /// `open` opens, reports [`CHILD_READY`] and waits, holding it, to be killed. Does nothing
    /// without that variable (the ignored test run on its own).
    fn hold_until_killed<H>(open: impl FnOnce(&RunConfig) -> H) {
        if std::env::var(PREFIX_ENV).is_err() {
            return;
        }
        let cfg = RunConfig::from_env().expect("prefix");
        let _held = open(&cfg);
        println!("{CHILD_READY}");
        use std::io::Write as _;
        std::io::stdout().flush().expect("flush");
        std::thread::sleep(Duration::from_secs(60));
    }

    /// The parent's side: runs the ignored test `child` of this module as a child process in
    /// the run `cfg`, waits for its [`CHILD_READY`] line, calls `before_kill` (the child alive
    /// and holding its ports), SIGKILLs and reaps it.
    fn kill_child_after(child: &str, cfg: &RunConfig, before_kill: impl FnOnce()) {
        let exe = std::env::current_exe().expect("test binary");
        // libtest names a test by its path without the crate's name.
        let module = module_path!()
            .split_once("::")
            .map_or(module_path!(), |(_, m)| m);
        let spawned = std::process::Command::new(exe)
            .args([
                "--exact",
                &format!("{module}::{child}"),
                "--ignored",
                "--nocapture",
                "--test-threads=1",
            ])
            .env(PREFIX_ENV, cfg.prefix())
            .stdout(std::process::Stdio::piped())
            .spawn()
            .expect("spawn child");
        let mut guard = ChildGuard(spawned);
        let stdout = guard.0.stdout.take().expect("child stdout");
        let ready = std::io::BufReader::new(stdout)
            .lines()
            .map_while(std::result::Result::ok)
            // libtest prints `test <name> ... ` before the output, on the same line.
            .any(|l| l.contains(CHILD_READY));
        assert!(ready, "the child {child} never reported {CHILD_READY}");
        before_kill();
        guard.0.kill().expect("SIGKILL");
        guard.0.wait().expect("reap child");
    }

    /// Run as a child process by [`cleanup_removes_what_a_killed_process_left`]: holds a
    /// sender and a receiver until killed ([`hold_until_killed`]).
    #[test]
    #[ignore = "child process of cleanup_removes_what_a_killed_process_left"]
    fn child_holds_ports_until_killed() {
        hold_until_killed(|cfg| {
            let bus = Bus::new("victim", cfg).expect("node");
            let tx = bus.open_sender::<CommandService>().expect("sender");
            let rx = bus.open_receiver::<CommandService>().expect("receiver");
            (tx, rx, bus)
        });
    }

    /// After SIGKILL a process's files stay in /dev/shm and /tmp/iceoryx2; the cleanup of its
    /// prefix removes all of them, its node directory included.
    #[test]
    fn cleanup_removes_what_a_killed_process_left() {
        let cfg = RunConfig::unique("kill");
        // Declared before the child's guard, so dropped after it: cleanup after the kill.
        let _guard = PrefixGuard(cfg.prefix().to_string());
        kill_child_after("child_holds_ports_until_killed", &cfg, || {});

        let left = files_of_prefix(cfg.prefix()).expect("list");
        assert!(
            left.iter()
                .any(|p| p.to_string_lossy().contains("node_monitor")),
            "a killed node leaves its files: {left:?}"
        );
        let node_dirs: Vec<PathBuf> = left
            .iter()
            .filter_map(|p| p.parent().map(Path::to_path_buf))
            .filter(|d| d.parent() == Some(&iceoryx_root().join("nodes")))
            .collect();
        assert!(!node_dirs.is_empty(), "no node directory in {left:?}");
        cleanup_prefix(cfg.prefix()).expect("cleanup");
        let after = files_of_prefix(cfg.prefix()).expect("list");
        assert!(after.is_empty(), "left behind: {after:?}");
        for d in node_dirs {
            assert!(!d.exists(), "node directory {} not removed", d.display());
        }
    }

    /// Run as a child process by [`a_killed_semaphore_listener_is_cleaned_up_and_replaced`]:
    /// holds a semaphore-event receiver until killed ([`hold_until_killed`]).
    #[test]
    #[ignore = "child process of a_killed_semaphore_listener_is_cleaned_up_and_replaced"]
    fn child_holds_a_semaphore_listener_until_killed() {
        hold_until_killed(|cfg| {
            let bus = Bus::<Sem>::create("victim", cfg).expect("node");
            let rx = bus.open_receiver::<CommandService>().expect("receiver");
            (rx, bus)
        });
    }

    /// A stage on semaphore events killed with SIGKILL: the next node of the run removes every
    /// file the dead one left (its node, its subscriber's connection, its listener's semaphore
    /// state), also when that node is of the other flavour (a recorder or a Python client on
    /// `ipc::Service`), the event service counts no dead listener, and the restarted stage's
    /// listener is woken by the notifier that was there all along.
    #[test]
    fn a_killed_semaphore_listener_is_cleaned_up_and_replaced() {
        killed_semaphore_listener::<Sem>("semkill");
    }

    #[test]
    fn a_killed_semaphore_listener_is_cleaned_up_by_a_socket_node() {
        killed_semaphore_listener::<Ipc>("semkill-ipc");
    }

    fn killed_semaphore_listener<Cleaner: IoxService>(tag: &str) {
        let cfg = RunConfig::unique(tag);
        let _guard = PrefixGuard(cfg.prefix().to_string());
        let upstream = Bus::<Sem>::create("upstream", &cfg).expect("node");
        let tx = upstream.open_sender::<CommandService>().expect("sender");
        let files = || -> BTreeSet<PathBuf> {
            files_of_prefix(cfg.prefix())
                .expect("list")
                .into_iter()
                .collect()
        };
        let listeners = |bus: &Bus<Sem>| {
            bus.open_event::<CommandService>()
                .expect("event service")
                .dynamic_config()
                .number_of_listeners()
        };
        let before = files();
        let mut childs = BTreeSet::new();
        kill_child_after(
            "child_holds_a_semaphore_listener_until_killed",
            &cfg,
            || {
                assert_eq!(listeners(&upstream), 1, "the child's listener");
                childs = files().difference(&before).cloned().collect();
                assert!(
                    childs
                        .iter()
                        .any(|p| p.to_string_lossy().contains("node_monitor")),
                    "the child's files: {childs:?}"
                );
            },
        );
        assert!(
            childs.iter().all(|p| p.exists()),
            "SIGKILL leaves the files: {childs:?}"
        );

        // The next node of the run cleans up the dead one when it is created.
        let _cleaner = Bus::<Cleaner>::create("cleaner", &cfg).expect("node");
        let left: Vec<&PathBuf> = childs.iter().filter(|p| p.exists()).collect();
        assert!(left.is_empty(), "the dead stage left: {left:?}");
        assert_eq!(listeners(&upstream), 0, "a dead listener is still counted");
        let restarted = Bus::<Sem>::create("victim", &cfg).expect("node");
        let rx = restarted
            .open_receiver::<CommandService>()
            .expect("receiver");
        tx.send(PressureCommand {
            seq: 9,
            ..PressureCommand::default()
        })
        .expect("send");
        assert!(rx.drain_notifications().expect("wait") > 0, "not woken");
        assert_eq!(rx.try_receive().expect("receive").map(|c| c.seq), Some(9));
    }
}
