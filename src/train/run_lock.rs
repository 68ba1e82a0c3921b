//! One process per run folder. `focusflow train`, `study` and `demo` hold their output folder
//! with a [`RunLock`] for as long as they write into it: a second process asking for the same
//! folder is refused at once, naming the folder and the holder's process id, instead of both
//! writing checkpoints and `metrics.jsonl` rows into it.
//!
//! The lock is the kernel's: an exclusive `flock(2)` on `<folder>/run.lock`
//! ([`std::fs::File::try_lock`]), which the kernel drops when the holder exits in any way,
//! SIGKILL included. The file records the holder's pid for the refusal message. A file left
//! behind by a killed process therefore holds no kernel lock: it is stale, and the next process
//! takes it over (says so, with the dead pid), so `--resume` after a SIGKILL works as before.
//! On a file system without `flock` (some network mounts) the recorded pid decides instead: a
//! lock whose pid is not a running process (`/proc/<pid>` absent) is stale.
//!
//! Folders nest without conflict: the study holds `OUT` and each of its training runs holds
//! `OUT/runs/<name>`; the demo holds `OUT` and its runs `OUT/<name>`. A lock is per folder, so
//! the inner runs never meet the outer lock.

use std::fs::{File, OpenOptions, TryLockError};
use std::io::{Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};
use std::time::Duration;

/// The lock file's name inside a run folder.
pub const LOCK_FILE: &str = "run.lock";

/// Why a run folder could not be taken.
#[derive(Debug, thiserror::Error)]
pub enum RunLockError {
    /// Another live process holds the folder.
    #[error(
        "{} is in use by process {holder} (lock file {LOCK_FILE}); wait for it to end or choose \
         another --out",
        .folder.display()
    )]
    Held {
        folder: PathBuf,
        /// The holder's pid, or `unknown` when it has not written it yet.
        holder: String,
    },
    /// The lock file could not be opened, read or written.
    /// (The cause is part of the message, not a `source`: printed once.)
    #[error("{}: {error}", .path.display())]
    Io {
        path: PathBuf,
        error: std::io::Error,
    },
}

/// A held run folder; dropping it releases the folder and removes the lock file.
#[derive(Debug)]
pub struct RunLock {
    file: File,
    path: PathBuf,
    /// The pid of a process whose stale lock this one took over.
    taken_from: Option<u32>,
}

impl RunLock {
    /// Takes `folder` (which must exist) for this process, or fails at once if another
    /// running process holds it. A stale lock (its holder died) is taken over.
    pub fn acquire(folder: &Path) -> Result<RunLock, RunLockError> {
        let path = folder.join(LOCK_FILE);
        let io = |error| RunLockError::Io {
            path: path.clone(),
            error,
        };
        // A holder that ends between our open and our lock removes the file it locked; the
        // lock we then get is on a file no longer in the folder. Retry on the new file (a few
        // rounds suffice: each retry needs another holder to end in that window).
        for _ in 0..8 {
            let mut file = OpenOptions::new()
                .read(true)
                .write(true)
                .create(true)
                .truncate(false)
                .open(&path)
                .map_err(io)?;
            let previous = match file.try_lock() {
                Ok(()) => read_pid(&mut file).map_err(io)?,
                Err(TryLockError::WouldBlock) => {
                    return Err(RunLockError::Held {
                        folder: folder.to_path_buf(),
                        holder: holder_pid(&mut file),
                    })
                }
                // no flock on this file system (ENOLCK, ENOTSUP): the recorded pid decides
                Err(TryLockError::Error(_)) => {
                    let pid = read_pid(&mut file).map_err(io)?;
                    if let Some(p) = pid.filter(|&p| p != std::process::id() && pid_alive(p)) {
                        return Err(RunLockError::Held {
                            folder: folder.to_path_buf(),
                            holder: p.to_string(),
                        });
                    }
                    pid
                }
            };
            if !same_file(&file, &path) {
                continue;
            }
            file.set_len(0).map_err(io)?;
            file.seek(SeekFrom::Start(0)).map_err(io)?;
            writeln!(file, "{}", std::process::id()).map_err(io)?;
            file.sync_data().map_err(io)?;
            return Ok(RunLock {
                file,
                path,
                taken_from: previous,
            });
        }
        Err(RunLockError::Held {
            folder: folder.to_path_buf(),
            holder: "unknown (the lock changed hands 8 times while being taken)".into(),
        })
    }

    /// [`RunLock::acquire`], telling on stderr when a stale lock was taken over.
    pub fn acquire_verbose(folder: &Path) -> Result<RunLock, RunLockError> {
        let lock = Self::acquire(folder)?;
        if let Some(pid) = lock.taken_from {
            eprintln!(
                "{}: taking over the stale lock of process {pid}, which has ended",
                folder.display()
            );
        }
        Ok(lock)
    }

    /// The pid recorded in a stale lock this one replaced.
    pub fn taken_from(&self) -> Option<u32> {
        self.taken_from
    }

    /// The lock file.
    pub fn path(&self) -> &Path {
        &self.path
    }
}

impl Drop for RunLock {
    fn drop(&mut self) {
        // Remove first, unlock after (closing the file unlocks): a process that opens the old
        // file in between gets a lock on an unlinked file, sees it (`same_file`) and retries.
        let _ = std::fs::remove_file(&self.path);
        let _ = self.file.unlock();
    }
}

/// The pid written in the lock file, if any.
fn read_pid(file: &mut File) -> std::io::Result<Option<u32>> {
    let mut text = String::new();
    file.seek(SeekFrom::Start(0))?;
    file.read_to_string(&mut text)?;
    Ok(text.trim().parse().ok())
}

/// The holder's pid for the refusal message. The holder writes it right after locking, so an
/// empty file is read again a few times.
fn holder_pid(file: &mut File) -> String {
    for _ in 0..20 {
        if let Ok(Some(pid)) = read_pid(file) {
            return pid.to_string();
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    "unknown".into()
}

/// Whether `file` is still the file at `path` (not removed or replaced since it was opened).
#[cfg(unix)]
fn same_file(file: &File, path: &Path) -> bool {
    use std::os::unix::fs::MetadataExt;
    match (file.metadata(), std::fs::metadata(path)) {
        (Ok(a), Ok(b)) => a.dev() == b.dev() && a.ino() == b.ino(),
        _ => false,
    }
}

#[cfg(not(unix))]
fn same_file(_: &File, path: &Path) -> bool {
    path.exists()
}

/// Whether a process with this pid runs (Linux: `/proc/<pid>` exists). Elsewhere every pid
/// counts as running, so a lock is never taken from a live process by mistake.
pub fn pid_alive(pid: u32) -> bool {
    let proc = Path::new("/proc");
    if proc.join("self").exists() {
        proc.join(pid.to_string()).exists()
    } else {
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_second_holder_is_refused_and_the_folder_frees_on_drop() {
        let dir = tempfile::tempdir().unwrap();
        let lock = RunLock::acquire(dir.path()).unwrap();
        assert_eq!(lock.taken_from(), None);
        let text = std::fs::read_to_string(dir.path().join(LOCK_FILE)).unwrap();
        assert_eq!(text.trim(), std::process::id().to_string());
        // flock locks belong to open files: a second open in this process conflicts too
        let err = RunLock::acquire(dir.path()).unwrap_err().to_string();
        assert!(
            err.contains(&dir.path().display().to_string())
                && err.contains(&format!("process {}", std::process::id()))
                && !err.contains('\n'),
            "{err}"
        );
        drop(lock);
        assert!(
            !dir.path().join(LOCK_FILE).exists(),
            "dropping removes the file"
        );
        let again = RunLock::acquire(dir.path()).unwrap();
        assert_eq!(again.taken_from(), None);
    }

    #[test]
    fn a_lock_file_nobody_holds_is_stale_and_taken_over() {
        let dir = tempfile::tempdir().unwrap();
        // the pid of a process that has ended (reaped, so not running)
        let mut child = std::process::Command::new("true").spawn().unwrap();
        let dead = child.id();
        child.wait().unwrap();
        assert!(!pid_alive(dead));
        std::fs::write(dir.path().join(LOCK_FILE), format!("{dead}\n")).unwrap();
        let lock = RunLock::acquire(dir.path()).unwrap();
        assert_eq!(lock.taken_from(), Some(dead));
        let text = std::fs::read_to_string(lock.path()).unwrap();
        assert_eq!(text, format!("{}\n", std::process::id()));
        assert!(pid_alive(std::process::id()));
    }

    #[test]
    fn a_missing_folder_is_named() {
        let dir = tempfile::tempdir().unwrap();
        let gone = dir.path().join("nope");
        let err = RunLock::acquire(&gone).unwrap_err().to_string();
        assert!(
            err.starts_with(&gone.join(LOCK_FILE).display().to_string()),
            "{err}"
        );
    }
}
