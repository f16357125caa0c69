//! Who owns a run's namespace (issue 15, item 2): every file and directory a run creates
//! is its user's alone, a namespace another user prepared is refused before anything
//! starts, and default run names cannot be guessed.
//!
//! Where the modes come from, measured on iceoryx2 0.10: its directories are created
//! 0750 and its files 0400 / 0600 (explicit modes, not the umask), except the per-prefix
//! management segment `/dev/shm/<prefix>.<version>.global_mgmt`, which iceoryx2 makes
//! 0666 on purpose (`enable_global_access(true)`). [`seal_shm`] sets it to 0600 right
//! after the node that created it exists (called by `names::run_node`); [`owner_only`]
//! sets the umask to 077 at the start of every binary, so what the run writes itself
//! (the run folder) is owner-only too.
//!
//! The iceoryx2 root of every run is below [`ipc_base`] (`/tmp/iceoryx2`, or
//! `$SEAT_HIL_IPC_ROOT`, which a test points at a folder of its own). [`check_namespace`]
//! walks that base, `seat-hil/` and the run's folder (and its `services/`, `nodes/`),
//! plus the run's files in /dev/shm: each must be owned by the effective user and not
//! writable by group or others, a directory must not be a symbolic link; the run's
//! /dev/shm files must be the user's, and are then sealed (a member started at the same
//! moment may not have sealed its management segment yet).

use std::os::unix::fs::{DirBuilderExt, MetadataExt, PermissionsExt};
use std::path::{Path, PathBuf};

/// The environment variable that moves the iceoryx2 base folder (tests, or a rig that
/// keeps its namespaces elsewhere). Every member of a run must see the same value.
pub const IPC_ROOT_ENV: &str = "SEAT_HIL_IPC_ROOT";

/// The iceoryx2 base folder: `$SEAT_HIL_IPC_ROOT`, or `/tmp/iceoryx2`.
pub fn ipc_base() -> PathBuf {
    match std::env::var_os(IPC_ROOT_ENV) {
        Some(v) if !v.is_empty() => {
            let s = v.to_string_lossy();
            PathBuf::from(s.trim_end_matches('/'))
        }
        _ => PathBuf::from("/tmp/iceoryx2"),
    }
}

/// A namespace that is not the running user's alone.
#[derive(Debug, thiserror::Error)]
pub enum OwnerError {
    /// Owned by another user.
    #[error(
        "{path} is owned by uid {uid}, not by this user (uid {euid}): another account prepared this namespace; refusing to use it (remove it as its owner, or set {IPC_ROOT_ENV} / --run to another place)"
    )]
    NotOwned {
        /// The path.
        path: PathBuf,
        /// Its owner.
        uid: u32,
        /// The effective user.
        euid: u32,
    },
    /// Writable by group or others.
    #[error(
        "{path} has mode {mode:04o}: writable by group or others, so another account could swap or rewrite the run's namespace; refusing to use it (chmod go-w it, or remove it)"
    )]
    Writable {
        /// The path.
        path: PathBuf,
        /// Its permission bits.
        mode: u32,
    },
    /// Not a real directory (a symbolic link or a file).
    #[error("{path}: expected a directory (not a symbolic link); refusing to use it")]
    NotADirectory {
        /// The path.
        path: PathBuf,
    },
    /// The run's socket paths would not fit a Unix socket address.
    #[error(
        "the run's event sockets would be {len} bytes long under {root} (a Unix socket path holds at most 107): use a shorter --run or {IPC_ROOT_ENV}"
    )]
    PathTooLong {
        /// The run's root path.
        root: String,
        /// The longest socket path, bytes.
        len: usize,
    },
    /// A system call failed.
    #[error("{path}: {source}")]
    Io {
        /// The path.
        path: PathBuf,
        /// The error.
        #[source]
        source: std::io::Error,
    },
}

fn euid() -> u32 {
    // SAFETY: geteuid has no preconditions.
    unsafe { libc::geteuid() }
}

/// Sets the process umask to 077: every file and folder this process creates without an
/// explicit mode is owner-only. Call first thing in every binary.
pub fn owner_only() {
    // SAFETY: umask has no preconditions and cannot fail.
    unsafe {
        libc::umask(0o077);
    }
}

/// Checks that an existing path is owned by us (no symbolic link followed).
/// A file that is gone meanwhile (removed by its owner) passes.
fn check_owner(path: &Path) -> Result<(), OwnerError> {
    let m = match std::fs::symlink_metadata(path) {
        Ok(m) => m,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(()),
        Err(source) => {
            return Err(OwnerError::Io {
                path: path.to_path_buf(),
                source,
            });
        }
    };
    let me = euid();
    if m.uid() != me {
        return Err(OwnerError::NotOwned {
            path: path.to_path_buf(),
            uid: m.uid(),
            euid: me,
        });
    }
    Ok(())
}

/// Checks one existing path: owned by us, not writable by group or others (a directory:
/// not a symbolic link).
fn check_path(path: &Path, dir: bool) -> Result<(), OwnerError> {
    let m = std::fs::symlink_metadata(path).map_err(|source| OwnerError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    if dir && !m.file_type().is_dir() {
        return Err(OwnerError::NotADirectory {
            path: path.to_path_buf(),
        });
    }
    let me = euid();
    if m.uid() != me {
        return Err(OwnerError::NotOwned {
            path: path.to_path_buf(),
            uid: m.uid(),
            euid: me,
        });
    }
    let mode = m.permissions().mode() & 0o7777;
    if mode & 0o022 != 0 {
        return Err(OwnerError::Writable {
            path: path.to_path_buf(),
            mode,
        });
    }
    Ok(())
}

/// Creates `dir` owner-only if it is missing (so nobody else can create it first between
/// the check and iceoryx2's use), then checks it.
fn ensure_dir(dir: &Path) -> Result<(), OwnerError> {
    match std::fs::DirBuilder::new().mode(0o700).create(dir) {
        Ok(()) => {}
        Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {}
        Err(source) => {
            return Err(OwnerError::Io {
                path: dir.to_path_buf(),
                source,
            });
        }
    }
    check_path(dir, true)
}

/// Root directory for a run's iceoryx2 files (below [`ipc_base`],
/// `/tmp/iceoryx2` by default).
pub fn run_root_path(run: &str) -> String {
    format!("{}/seat-hil/{run}/", ipc_base().display())
}

/// Shared-memory file prefix of a run (in /dev/shm).
pub fn shm_prefix(run: &str) -> String {
    format!("sh_{run}_")
}

/// The run's files in /dev/shm (prefix `sh_<run>_`).
fn shm_files(run: &str) -> Vec<PathBuf> {
    let prefix = shm_prefix(run);
    std::fs::read_dir("/dev/shm")
        .map(|rd| {
            rd.flatten()
                .filter(|e| e.file_name().to_string_lossy().starts_with(&prefix))
                .map(|e| e.path())
                .collect()
        })
        .unwrap_or_default()
}

/// Refuses a namespace of run `run` that is not this user's alone (see the module doc).
/// Creates the base and `seat-hil/` owner-only when missing.
pub fn check_namespace(run: &str) -> Result<(), OwnerError> {
    // iceoryx2's event sockets: <root><prefix><30 digits>.event (as measured: the ids
    // seen had 29–30 digits); a longer path fails later as ResourceCreationFailed.
    let root_path = run_root_path(run);
    let len = root_path.len() + shm_prefix(run).len() + 36;
    if len > 107 {
        return Err(OwnerError::PathTooLong {
            root: root_path,
            len,
        });
    }
    let base = ipc_base();
    ensure_dir(&base)?;
    let hil = base.join("seat-hil");
    ensure_dir(&hil)?;
    let root = hil.join(run);
    if std::fs::symlink_metadata(&root).is_ok() {
        check_path(&root, true)?;
        for sub in ["services", "nodes"] {
            let p = root.join(sub);
            if std::fs::symlink_metadata(&p).is_ok() {
                check_path(&p, true)?;
            }
        }
    }
    // A management segment this user's member is making this moment is 0666 until that
    // member seals it (iceoryx2 makes it so): the run's /dev/shm files must be ours, and
    // ours are sealed here; another user's are refused.
    for f in shm_files(run) {
        check_owner(&f)?;
    }
    seal_shm(run);
    Ok(())
}

/// Makes the run's own files in /dev/shm owner-only (iceoryx2 creates the management
/// segment 0666) and the folders of its root path (iceoryx2 makes them 0750). Returns
/// what it changed. Called after every node is created and after the bridge made the
/// services (the folders they add).
pub fn seal_shm(run: &str) -> Vec<PathBuf> {
    let me = euid();
    let mut sealed = Vec::new();
    let mut dirs = vec![PathBuf::from(run_root_path(run))];
    while let Some(d) = dirs.pop() {
        let Ok(m) = std::fs::symlink_metadata(&d) else {
            continue;
        };
        if !m.file_type().is_dir() || m.uid() != me {
            continue;
        }
        if m.permissions().mode() & 0o077 != 0
            && std::fs::set_permissions(&d, std::fs::Permissions::from_mode(0o700)).is_ok()
        {
            sealed.push(d.clone());
        }
        if let Ok(rd) = std::fs::read_dir(&d) {
            dirs.extend(
                rd.flatten()
                    .filter(|e| e.file_type().is_ok_and(|t| t.is_dir()))
                    .map(|e| e.path()),
            );
        }
    }
    for f in shm_files(run) {
        let Ok(m) = std::fs::symlink_metadata(&f) else {
            continue;
        };
        if m.uid() == me && m.permissions().mode() & 0o077 != 0 {
            let ok = std::fs::set_permissions(&f, std::fs::Permissions::from_mode(0o600));
            if ok.is_ok() {
                sealed.push(f);
            }
        }
    }
    sealed
}

/// Another account's live run: "not yours", not "no run" (`bridge set`, `bridge watch`).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error(
    "run '{run}' is not yours: its namespace belongs to uid {uid}, not to this user (uid {me}); only its owner can set or watch it"
)]
pub struct NotYours {
    /// Run name.
    pub run: String,
    /// The namespace's owner.
    pub uid: u32,
    /// This user.
    pub me: u32,
}

/// Refuses `run` when its namespace is another account's ([`run_owner`]).
pub fn not_yours(run: &str) -> Result<(), NotYours> {
    match run_owner(run) {
        RunOwner::Other(uid) => Err(NotYours {
            run: run.into(),
            uid,
            me: euid(),
        }),
        _ => Ok(()),
    }
}

/// Whose run `run` is, as this user can tell without joining it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RunOwner {
    /// No namespace of that name this user can see (no run, or only this user's leftovers).
    Absent,
    /// The namespace is this user's.
    Mine,
    /// The namespace exists and another account owns it: its root folder, a folder above
    /// it this user may not enter, or its /dev/shm files are that uid's.
    Other(u32),
}

/// The owner of run `run`'s namespace ([`RunOwner`]): `bridge set` and `bridge watch`
/// say "not yours" rather than "no run" for another account's live run.
pub fn run_owner(run: &str) -> RunOwner {
    owner_of(Path::new(&run_root_path(run)), &shm_files(run), euid())
}

/// [`run_owner`] for a root path, the run's /dev/shm files and the effective uid. A live
/// run always has files in /dev/shm (its management segment at least), which every
/// account can see: where the root folder is closed to us (another account's base
/// folder), those files say whose the run is.
fn owner_of(root: &Path, shm: &[PathBuf], me: u32) -> RunOwner {
    let uid = |p: &Path| std::fs::symlink_metadata(p).ok().map(|m| m.uid());
    let foreign_shm = shm.iter().filter_map(|f| uid(f)).find(|&u| u != me);
    match std::fs::symlink_metadata(root) {
        Ok(m) if m.uid() != me => RunOwner::Other(m.uid()),
        Ok(_) => RunOwner::Mine,
        Err(_) => foreign_shm.map_or(RunOwner::Absent, RunOwner::Other),
    }
}

/// The file in a run's root folder holding the pid of the bridge that made it
/// ([`mark_owner_pid`]): a later start sweeps the namespace once that process is dead
/// (`names::sweep_dead_runs`).
pub const OWNER_PID_FILE: &str = "bridge.pid";

/// Writes this process's pid into the run's root folder (the bridge, once its node
/// exists). Best effort: without it the namespace is only never swept.
pub fn mark_owner_pid(run: &str) {
    let p = Path::new(&run_root_path(run)).join(OWNER_PID_FILE);
    let _ = std::fs::write(p, format!("{}\n", std::process::id()));
}

/// The pid in a root folder's [`OWNER_PID_FILE`] when that process is gone (ESRCH);
/// None while it lives, or when there is no readable pid (nothing is known: keep it).
pub fn dead_owner_pid(root: &Path) -> Option<i32> {
    let text = std::fs::read_to_string(root.join(OWNER_PID_FILE)).ok()?;
    let pid: i32 = text.trim().parse().ok().filter(|&p| p > 0)?;
    // SAFETY: kill with signal 0 only checks that the process exists.
    let gone = unsafe { libc::kill(pid, 0) } != 0
        && std::io::Error::last_os_error().raw_os_error() == Some(libc::ESRCH);
    gone.then_some(pid)
}

/// The runs under this user's `seat-hil/` folder whose root folder is this user's (never
/// another account's) and whose bridge is dead ([`dead_owner_pid`]).
pub fn dead_runs() -> Vec<(String, i32)> {
    let me = euid();
    let Ok(rd) = std::fs::read_dir(ipc_base().join("seat-hil")) else {
        return Vec::new();
    };
    rd.flatten()
        .filter(|e| std::fs::symlink_metadata(e.path()).is_ok_and(|m| m.is_dir() && m.uid() == me))
        .filter_map(|e| {
            let run = e.file_name().to_str()?.to_string();
            Some((run, dead_owner_pid(&e.path())?))
        })
        .collect()
}

/// A run name nobody can guess: `r` and 16 hex digits from getrandom(2) (valid for
/// `check_run_name`).
pub fn random_run_name() -> String {
    let mut b = [0u8; 8];
    // SAFETY: getrandom writes at most b.len() bytes into b.
    let n = unsafe { libc::getrandom(b.as_mut_ptr().cast(), b.len(), 0) };
    if n != b.len() as isize {
        // Not expected on Linux ≥ 3.17; still unguessable enough from the clock's low bits.
        b = (crate::clock::now_ns() ^ ((std::process::id() as u64) << 40)).to_le_bytes();
    }
    format!("r{:016x}", u64::from_le_bytes(b))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_namespace_of_another_uid_is_not_ours() {
        let dir = std::env::temp_dir().join(format!("owner-of-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let me = euid();
        let other = me.wrapping_add(1);
        assert_eq!(owner_of(&dir.join("none"), &[], me), RunOwner::Absent);
        assert_eq!(owner_of(&dir, &[], me), RunOwner::Mine);
        assert_eq!(owner_of(&dir, &[], other), RunOwner::Other(me));
        let shm = dir.join("seg");
        std::fs::write(&shm, b"").unwrap();
        assert_eq!(
            owner_of(&dir.join("none"), std::slice::from_ref(&shm), other),
            RunOwner::Other(me)
        );
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn only_a_dead_owner_pid_is_dead() {
        let dir = std::env::temp_dir().join(format!("owner-pid-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        assert_eq!(dead_owner_pid(&dir), None, "no file: nothing known");
        std::fs::write(
            dir.join(OWNER_PID_FILE),
            format!("{}\n", std::process::id()),
        )
        .unwrap();
        assert_eq!(dead_owner_pid(&dir), None, "this process lives");
        let mut child = std::process::Command::new("true").spawn().unwrap();
        let pid = child.id() as i32;
        child.wait().unwrap();
        std::fs::write(dir.join(OWNER_PID_FILE), format!("{pid}\n")).unwrap();
        assert_eq!(dead_owner_pid(&dir), Some(pid), "reaped");
        std::fs::write(dir.join(OWNER_PID_FILE), "x").unwrap();
        assert_eq!(dead_owner_pid(&dir), None);
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_folder_writable_by_others_is_refused() {
        let dir = std::env::temp_dir().join(format!("owner-test-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        ensure_dir(&dir).unwrap();
        std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o777)).unwrap();
        let e = check_path(&dir, true).unwrap_err();
        assert!(matches!(e, OwnerError::Writable { mode: 0o777, .. }), "{e}");
        assert!(e.to_string().contains("0777"), "{e}");
        std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o700)).unwrap();
        check_path(&dir, true).unwrap();
        let link = dir.with_extension("link");
        let _ = std::fs::remove_file(&link);
        std::os::unix::fs::symlink(&dir, &link).unwrap();
        assert!(matches!(
            check_path(&link, true),
            Err(OwnerError::NotADirectory { .. })
        ));
        let _ = std::fs::remove_file(&link);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
