//! Where the pipeline's process binaries are: their names in the launcher's start order
//! ([`STAGES`]) and the directory they were built into ([`bin_dir`]), for every program that
//! starts them (the launcher, `softarm bench`, the integration tests).

use std::path::{Path, PathBuf};

/// The binaries of the simulated pipeline's stages in the order the launcher starts them:
/// consumers before producers on the critical path, so that nothing is published before its
/// reader is there.
pub const STAGES: [&str; 7] = [
    "recorder",
    "rig-sim",
    "pressure-io",
    "feedforward",
    "smc",
    "estimator",
    "camera-sim",
];

/// Errors of finding the directory of the process binaries.
#[derive(Debug, thiserror::Error)]
pub enum BinDirError {
    /// The operating system did not give the path of the running executable.
    #[error(
        "cannot find the directory of the process binaries: the path of the running executable \
         (they are looked for beside it) is unknown: {0}"
    )]
    NoExecutable(#[source] std::io::Error),
    /// The executable's path has no directory above it.
    #[error(
        "cannot find the directory of the process binaries: the executable {} (they are looked \
         for beside it) has no parent directory",
        .0.display()
    )]
    NoParent(PathBuf),
}

/// The directory of the process binaries as seen from the running executable: see
/// [`bin_dir_of`].
///
/// # Errors
/// [`BinDirError`] when the executable's path is unknown or has no parent.
pub fn bin_dir() -> Result<PathBuf, BinDirError> {
    let exe = std::env::current_exe().map_err(BinDirError::NoExecutable)?;
    bin_dir_of(&exe)
}

/// The directory of the process binaries for the executable `exe`: the directory `exe` is in
/// (cargo builds every binary of the workspace into `target/<profile>/`), or the one above it
/// when that is cargo's `deps` directory, where test and bench executables are
/// (`target/<profile>/deps/<name>-<hash>`).
///
/// ```
/// # use std::path::Path;
/// # use softarm::pipeline::bin_dir_of;
/// let dir = bin_dir_of(Path::new("/w/target/release/softarm-launch")).expect("a directory");
/// assert_eq!(dir, Path::new("/w/target/release"));
/// ```
///
/// # Errors
/// [`BinDirError::NoParent`] when `exe` has no parent directory.
pub fn bin_dir_of(exe: &Path) -> Result<PathBuf, BinDirError> {
    let dir = exe
        .parent()
        .filter(|d| !d.as_os_str().is_empty())
        .ok_or_else(|| BinDirError::NoParent(exe.to_path_buf()))?;
    match dir.parent() {
        Some(up) if dir.file_name().is_some_and(|n| n == "deps") => Ok(up.to_path_buf()),
        _ => Ok(dir.to_path_buf()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn binaries_are_beside_a_process_binary() {
        let dir = bin_dir_of(Path::new("/w/target/release/softarm")).expect("dir");
        assert_eq!(dir, Path::new("/w/target/release"));
        // Only the executable's own directory counts as cargo's `deps`.
        let dir = bin_dir_of(Path::new("/opt/deps/bin/softarm")).expect("dir");
        assert_eq!(dir, Path::new("/opt/deps/bin"));
    }

    #[test]
    fn binaries_are_above_the_deps_directory_of_a_test_executable() {
        let dir = bin_dir_of(Path::new("/w/target/debug/deps/integration-0123abcd")).expect("dir");
        assert_eq!(dir, Path::new("/w/target/debug"));
    }

    #[test]
    fn an_executable_without_a_directory_is_an_error_naming_it() {
        for exe in ["/", "softarm"] {
            let e = bin_dir_of(Path::new(exe)).expect_err("no parent");
            let msg = e.to_string();
            assert!(
                msg.contains("directory of the process binaries") && msg.contains(exe),
                "{msg}"
            );
        }
    }

    #[test]
    fn the_running_executable_has_a_bin_dir_holding_it_or_its_deps_directory() {
        let exe = std::env::current_exe().expect("exe");
        let dir = bin_dir().expect("bin dir");
        assert!(
            exe.starts_with(&dir),
            "{} not under {}",
            exe.display(),
            dir.display()
        );
    }
}
