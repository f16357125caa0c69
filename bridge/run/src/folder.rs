//! A run folder that never lies (issue 15, item 3).
//!
//! A run claims its `--out` folder OUT before it writes anything:
//!
//! - a lock: an exclusive `flock` on `PARENT/.NAME.lock` (the holder's pid written in
//!   it), taken without waiting, so a second run into the same OUT fails at once with the
//!   path and the holder's pid;
//! - OUT must be absent or empty, unless `--force` (then it is replaced at the end);
//! - the run writes into a staging folder beside OUT on the same filesystem,
//!   `PARENT/.NAME.staging-<pid>`, which [`RunFolder::commit`] renames into place (with
//!   `--force` the old OUT is first moved aside to `.NAME.old-<pid>` and removed after
//!   the rename).
//!
//! While the run goes, `PARENT/.NAME.live` is a symbolic link to the staging folder: a
//! member started by hand takes `--config PARENT/.NAME.live/run.toml` ([`live_dir`]).
//!
//! So OUT is either a complete run, a run whose report says it was cut short and why, or
//! absent. A bridge killed with SIGKILL leaves its staging folder and no OUT; a run that
//! fails before it recorded anything removes its staging folder. A staging folder holds
//! [`RESERVE_FILE`], a few MiB of zeros removed just before the report is written, so a
//! run whose disk filled up while recording still has room to say so.

use std::fs::{File, OpenOptions};
use std::io::{Read, Seek, Write};
use std::os::unix::fs::{DirBuilderExt, MetadataExt, OpenOptionsExt};
use std::path::{Path, PathBuf};

/// The space held back in the staging folder for the report, bytes.
pub const RESERVE_BYTES: usize = 4 << 20;

/// The file in the staging folder that holds [`RESERVE_BYTES`] back.
pub const RESERVE_FILE: &str = ".reserve";

/// Claiming, writing or committing a run folder failed; every variant names its path.
#[derive(Debug, thiserror::Error)]
pub enum FolderError {
    /// OUT exists and holds files, and `--force` was not given.
    #[error(
        "--out {path}: not empty ({entries} entries); pass --force to replace it, or choose another folder"
    )]
    NotEmpty {
        /// OUT.
        path: String,
        /// How many entries it holds.
        entries: usize,
    },
    /// OUT exists and is not a folder.
    #[error("--out {path}: exists and is not a folder")]
    NotAFolder {
        /// OUT.
        path: String,
    },
    /// OUT does not end in a name (`.`, `..`, `/`): there is no folder beside which to
    /// stage it.
    #[error(
        "--out {path}: give a folder's name (a new or empty folder such as out/run1), not {path}"
    )]
    NoName {
        /// OUT.
        path: String,
    },
    /// The run was recorded whole but its staging folder could not be renamed into place
    /// (exit `seat_protocol::cli::RunExit::NotMoved`).
    #[error(
        "the run was recorded, but its folder could not be moved into place as --out {out} ({source}); the complete run is in {staging}"
    )]
    NotMoved {
        /// OUT.
        out: String,
        /// The staging folder that holds the run.
        staging: String,
        /// The operating system's error.
        #[source]
        source: std::io::Error,
    },
    /// Another run holds the lock of OUT.
    #[error("--out {path}: in use by another run (pid {holder}, lock {lock})")]
    Locked {
        /// OUT.
        path: String,
        /// The pid written in the lock file (`?` when unreadable).
        holder: String,
        /// The lock file.
        lock: String,
    },
    /// A file-system operation failed.
    #[error("{path}: {what}: {source}")]
    Io {
        /// The path concerned.
        path: String,
        /// What was being done.
        what: &'static str,
        /// The operating system's error.
        #[source]
        source: std::io::Error,
    },
}

fn io_err(path: &Path, what: &'static str) -> impl FnOnce(std::io::Error) -> FolderError {
    let path = path.display().to_string();
    move |source| FolderError::Io { path, what, source }
}

/// A claimed run folder: the lock held, the staging folder made.
#[derive(Debug)]
pub struct RunFolder {
    out: PathBuf,
    staging: PathBuf,
    lock_path: PathBuf,
    lock: Option<File>,
    committed: bool,
}

impl RunFolder {
    /// Claims `out`: checks it is absent or empty (or `force`) before anything is made
    /// (a refused OUT leaves nothing, not even a lock file), takes its lock, checks again
    /// under the lock, makes the staging folder with its reserve. Any failure after the
    /// lock removes what was made (the lock file too).
    pub fn claim(out: &Path, force: bool) -> Result<RunFolder, FolderError> {
        let name = out
            .file_name()
            .filter(|n| !n.is_empty() && *n != "." && *n != "..")
            .ok_or_else(|| FolderError::NoName {
                path: seat_protocol::cli::echo(&out.display().to_string()),
            })?
            .to_string_lossy()
            .into_owned();
        let parent = match out.parent() {
            Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
            _ => PathBuf::from("."),
        };
        check_target(out, force)?;
        std::fs::create_dir_all(&parent).map_err(io_err(&parent, "cannot create"))?;
        let lock_path = parent.join(format!(".{name}.lock"));
        let pid = std::process::id();
        let mut folder = RunFolder {
            out: out.to_path_buf(),
            staging: parent.join(format!(".{name}.staging-{pid}")),
            lock: Some(take_lock(&lock_path, out)?),
            lock_path,
            committed: false,
        };
        // From here on a failure drops `folder`: the lock file goes with it.
        check_target(out, force)?;
        note_killed_runs(&parent, &name);
        folder.make_staging()?;
        let reserve = folder.staging.join(RESERVE_FILE);
        std::fs::write(&reserve, vec![0u8; RESERVE_BYTES])
            .map_err(io_err(&reserve, "cannot write (is the disk full?)"))?;
        Ok(folder)
    }

    /// Makes the (fresh) staging folder and the `.NAME.live` link to it.
    fn make_staging(&mut self) -> Result<(), FolderError> {
        let staging = &self.staging;
        if staging.exists() {
            std::fs::remove_dir_all(staging).map_err(io_err(staging, "cannot remove"))?;
        }
        std::fs::DirBuilder::new()
            .mode(0o700)
            .create(staging)
            .map_err(io_err(staging, "cannot create"))?;
        let live = live_dir(&self.out);
        let _ = std::fs::remove_file(&live);
        std::os::unix::fs::symlink(staging.file_name().unwrap_or_default(), &live)
            .map_err(io_err(&live, "cannot create the link"))
    }

    /// Where the run writes until [`RunFolder::commit`].
    pub fn staging(&self) -> &Path {
        &self.staging
    }

    /// The folder the run ends in.
    pub fn out(&self) -> &Path {
        &self.out
    }

    /// Frees the reserve (before the report is written).
    pub fn release_reserve(dir: &Path) {
        let _ = std::fs::remove_file(dir.join(RESERVE_FILE));
    }

    /// Moves the staging folder into place (replacing an old OUT), then releases the lock.
    pub fn commit(mut self) -> Result<PathBuf, FolderError> {
        RunFolder::release_reserve(&self.staging);
        let aside = self.staging.with_file_name(
            self.staging
                .file_name()
                .unwrap_or_default()
                .to_string_lossy()
                .replace(".staging-", ".old-"),
        );
        let mut moved_aside = false;
        if let Ok(m) = std::fs::symlink_metadata(&self.out) {
            if m.is_dir() && dir_entries(&self.out)? == 0 {
                std::fs::remove_dir(&self.out).map_err(io_err(&self.out, "cannot remove"))?;
            } else {
                std::fs::rename(&self.out, &aside)
                    .map_err(io_err(&self.out, "cannot move aside"))?;
                moved_aside = true;
            }
        }
        if let Err(source) = std::fs::rename(&self.staging, &self.out) {
            // The run is whole in the staging folder: kept, named in the error, not
            // reported again as partial data when this drops.
            self.committed = true;
            return Err(FolderError::NotMoved {
                out: self.out.display().to_string(),
                staging: self.staging.display().to_string(),
                source,
            });
        }
        self.committed = true;
        if moved_aside {
            std::fs::remove_dir_all(&aside).map_err(io_err(&aside, "cannot remove"))?;
        }
        Ok(self.out.clone())
    }
}

impl Drop for RunFolder {
    /// Not committed: a staging folder with no recorded rows is removed (the run left
    /// nothing); one with rows is kept and named (partial data is never thrown away, and
    /// never looks like OUT). The lock file is removed while still held.
    fn drop(&mut self) {
        if !self.committed && self.staging.exists() {
            if self.staging.join("samples.csv").exists() {
                RunFolder::release_reserve(&self.staging);
                eprintln!(
                    "run folder: the partial data of this run is in {} (not a complete run; {} was not written)",
                    self.staging.display(),
                    self.out.display()
                );
            } else {
                let _ = std::fs::remove_dir_all(&self.staging);
            }
        }
        let _ = std::fs::remove_file(live_dir(&self.out));
        if let Some(lock) = self.lock.take() {
            let _ = std::fs::remove_file(&self.lock_path);
            drop(lock);
        }
    }
}

/// `PARENT/.NAME.live`: the link to the staging folder of the run writing OUT, while it
/// runs (a member started by hand reads `run.toml` there).
pub fn live_dir(out: &Path) -> PathBuf {
    let name = out.file_name().unwrap_or_default().to_string_lossy();
    out.with_file_name(format!(".{name}.live"))
}

/// Takes the lock without waiting; writes our pid into it. The lock file must still be
/// the one at `path` once locked (a run that just ended removes it): else the lock is
/// worthless and the claim is retried once.
fn take_lock(path: &Path, out: &Path) -> Result<File, FolderError> {
    for _ in 0..2 {
        let mut f = OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .mode(0o600)
            .open(path)
            .map_err(io_err(path, "cannot open the lock file"))?;
        if let Err(e) = f.try_lock() {
            return Err(match e {
                std::fs::TryLockError::WouldBlock => {
                    let mut holder = String::new();
                    let _ = f.read_to_string(&mut holder);
                    let holder = holder.trim();
                    FolderError::Locked {
                        path: out.display().to_string(),
                        holder: if holder.is_empty() { "?" } else { holder }.to_string(),
                        lock: path.display().to_string(),
                    }
                }
                std::fs::TryLockError::Error(source) => FolderError::Io {
                    path: path.display().to_string(),
                    what: "cannot lock",
                    source,
                },
            });
        }
        let held = f.metadata().map_err(io_err(path, "cannot stat"))?;
        let same = std::fs::metadata(path)
            .is_ok_and(|now| now.ino() == held.ino() && now.dev() == held.dev());
        if !same {
            continue;
        }
        f.set_len(0).map_err(io_err(path, "cannot write"))?;
        f.rewind().map_err(io_err(path, "cannot write"))?;
        writeln!(f, "{}", std::process::id()).map_err(io_err(path, "cannot write"))?;
        return Ok(f);
    }
    Err(FolderError::Locked {
        path: out.display().to_string(),
        holder: "?".into(),
        lock: path.display().to_string(),
    })
}

/// Names the staging folders of OUT that a killed run left (their pid is gone): the
/// partial data of a run that could not finish, kept, never taken for OUT.
fn note_killed_runs(parent: &Path, name: &str) {
    let prefix = format!(".{name}.staging-");
    let Ok(entries) = std::fs::read_dir(parent) else {
        return;
    };
    for e in entries.flatten() {
        let file = e.file_name().to_string_lossy().into_owned();
        let Some(pid) = file
            .strip_prefix(&prefix)
            .and_then(|p| p.parse::<i32>().ok())
        else {
            continue;
        };
        // SAFETY: kill with signal 0 only checks whether the process exists.
        if unsafe { libc::kill(pid, 0) } != 0 {
            eprintln!(
                "run folder: note: {} holds the partial data of a killed run (pid {pid}); remove it when done",
                parent.join(&file).display()
            );
        }
    }
}

/// OUT absent, an empty folder, or (with `force`) any folder.
fn check_target(out: &Path, force: bool) -> Result<(), FolderError> {
    match std::fs::symlink_metadata(out) {
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(()),
        Err(e) => Err(io_err(out, "cannot stat")(e)),
        Ok(m) if !m.is_dir() => Err(FolderError::NotAFolder {
            path: out.display().to_string(),
        }),
        Ok(_) => {
            let entries = dir_entries(out)?;
            if entries > 0 && !force {
                return Err(FolderError::NotEmpty {
                    path: out.display().to_string(),
                    entries,
                });
            }
            Ok(())
        }
    }
}

fn dir_entries(dir: &Path) -> Result<usize, FolderError> {
    Ok(std::fs::read_dir(dir)
        .map_err(io_err(dir, "cannot list"))?
        .count())
}

/// Writes a file of a run folder, naming the path on failure.
pub fn write_file(path: &Path, bytes: impl AsRef<[u8]>) -> Result<(), FolderError> {
    std::fs::write(path, bytes).map_err(io_err(path, "cannot write"))
}

/// How much of samples.csv is gathered before one write, bytes.
const BATCH_BYTES: usize = 256 << 10;

/// The header line and every row sent on `rx`, streamed to `path` on a thread of its own
/// in whole lines: rows gather in a batch that is written at once every 200 ms (or at
/// [`BATCH_BYTES`]); a failed write truncates the file to the last whole batch, puts the
/// error (with the path) into `failed` and ends the thread, which drops `rx` so the
/// supervisor's next send fails and it stops the run. Returns the rows in the file.
pub fn spawn_recorder(
    path: PathBuf,
    header: String,
    rx: crossbeam::channel::Receiver<crate::record::Row>,
    failed: std::sync::Arc<std::sync::OnceLock<String>>,
) -> std::thread::JoinHandle<u64> {
    std::thread::spawn(move || {
        let mut w = match File::create(&path) {
            Ok(f) => Lines {
                f,
                batch: Vec::with_capacity(BATCH_BYTES + 4096),
                written: 0,
                rows: 0,
                pending: 0,
            },
            Err(e) => {
                let _ = failed.set(format!("{}: cannot create: {e}", path.display()));
                return 0;
            }
        };
        w.batch.extend_from_slice(header.as_bytes());
        w.batch.push(b'\n');
        let mut last_flush = std::time::Instant::now();
        let timeout = std::time::Duration::from_millis(100);
        // Its CPU time per CPU, for the attribution's count of the rig's time.
        let mut meter = crate::host::rig_cpu::CpuMeter::new();
        loop {
            meter.turn();
            let end = match rx.recv_timeout(timeout) {
                Ok(row) => {
                    // Writing into a Vec cannot fail.
                    let _ = row.write_csv(&mut w.batch);
                    w.pending += 1;
                    false
                }
                Err(crossbeam::channel::RecvTimeoutError::Timeout) => false,
                Err(crossbeam::channel::RecvTimeoutError::Disconnected) => true,
            };
            let due = last_flush.elapsed() > std::time::Duration::from_millis(200);
            if end || due || w.batch.len() >= BATCH_BYTES {
                if let Err(e) = w.flush() {
                    let _ = failed.set(format!("{}: cannot write: {e}", path.display()));
                    return w.rows;
                }
                last_flush = std::time::Instant::now();
            }
            if end {
                return w.rows;
            }
        }
    })
}

/// samples.csv as it is written: whole batches of whole lines.
struct Lines {
    f: File,
    batch: Vec<u8>,
    /// Bytes in the file, every one of them in a whole line.
    written: u64,
    /// Rows in the file.
    rows: u64,
    /// Rows in `batch`.
    pending: u64,
}

impl Lines {
    fn flush(&mut self) -> std::io::Result<()> {
        if self.batch.is_empty() {
            return Ok(());
        }
        if let Err(e) = self.f.write_all(&self.batch) {
            // Cut what part of the batch went out back to the last whole line.
            let _ = self.f.set_len(self.written);
            return Err(e);
        }
        self.written += self.batch.len() as u64;
        self.rows += self.pending;
        self.batch.clear();
        self.pending = 0;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("seat-folder-{}-{tag}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn claim_commit_lock_and_force() {
        let d = scratch("a");
        let out = d.join("run");
        let f = RunFolder::claim(&out, false).unwrap();
        assert!(!out.exists(), "OUT appears only at the commit");
        assert!(live_dir(&out).join(RESERVE_FILE).exists());
        // A second claim fails at once, naming the holder.
        let e = RunFolder::claim(&out, true).unwrap_err().to_string();
        assert!(e.contains(&format!("pid {}", std::process::id())), "{e}");
        write_file(&f.staging().join("report.json"), "{}").unwrap();
        f.commit().unwrap();
        assert!(out.join("report.json").exists());
        assert!(!out.join(RESERVE_FILE).exists());
        assert!(!d.join(".run.lock").exists());
        // Reuse without --force is refused; with it the old content goes.
        let e = RunFolder::claim(&out, false).unwrap_err().to_string();
        assert!(e.contains("not empty") && e.contains("--force"), "{e}");
        let f = RunFolder::claim(&out, true).unwrap();
        write_file(&f.staging().join("samples.csv"), "t\n").unwrap();
        f.commit().unwrap();
        assert!(out.join("samples.csv").exists() && !out.join("report.json").exists());
        let left: Vec<_> = std::fs::read_dir(&d).unwrap().collect();
        assert_eq!(left.len(), 1, "only OUT is left: {left:?}");
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn an_uncommitted_claim_leaves_no_out() {
        let d = scratch("b");
        let out = d.join("run");
        drop(RunFolder::claim(&out, false).unwrap());
        assert_eq!(std::fs::read_dir(&d).unwrap().count(), 0);
        std::fs::write(d.join("file"), "x").unwrap();
        let e = RunFolder::claim(&d.join("file"), true)
            .unwrap_err()
            .to_string();
        assert!(e.contains("not a folder"), "{e}");
        std::fs::remove_dir_all(&d).unwrap();
    }
}
