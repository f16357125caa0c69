//! The one way every reader of the project opens a file it is given (issue 21, item 3):
//! a regular file only — a FIFO, a device (/dev/zero), a folder or a socket is refused
//! by name before a byte is read — of at most a stated size, opened with `O_NONBLOCK`
//! so a FIFO never blocks the `open` (and so never keeps a process from its SIGTERM),
//! and read through [`Limited`] so a file that grows while it is read stays bounded.

use std::io::Read;
use std::path::Path;

/// The cap of a configuration file (`--config`, `--schedule`, `--lab-config`, a run's
/// run.toml), bytes: a 4,990-change schedule is about 0.3 MB.
pub const CONFIG_MAX_BYTES: u64 = 16 << 20;

/// Why a file was not read. Its text is one line without the path (the caller names the
/// flag and the path).
#[derive(Debug, thiserror::Error)]
pub enum FileError {
    /// The open or a read failed (the OS's message, once).
    #[error("{0}")]
    Io(String),
    /// Not a regular file.
    #[error("{kind}; only regular files are read")]
    NotRegular {
        /// "a FIFO", "a character device", "a folder", …
        kind: &'static str,
    },
    /// Larger than the cap.
    #[error("{size} bytes, larger than the limit of {limit} bytes")]
    TooLarge {
        /// Its size (or how far it was read), bytes.
        size: u64,
        /// The cap, bytes.
        limit: u64,
    },
    /// Not UTF-8 text.
    #[error("not UTF-8 text ({0})")]
    NotText(String),
}

/// The OS's message without Rust's " (os error N)" suffix repeated by callers.
fn os_message(e: &std::io::Error) -> String {
    let s = e.to_string().replace('\n', " ");
    match s.find(" (os error") {
        Some(i) => s[..i].to_string(),
        None => s,
    }
}

/// What a non-regular file is, for the refusal.
fn kind_of(t: std::fs::FileType) -> &'static str {
    use std::os::unix::fs::FileTypeExt;
    if t.is_fifo() {
        "a FIFO"
    } else if t.is_char_device() {
        "a character device"
    } else if t.is_block_device() {
        "a block device"
    } else if t.is_dir() {
        "a folder"
    } else if t.is_socket() {
        "a socket"
    } else {
        "not a regular file"
    }
}

/// Opens `path` for reading, bounded before a byte is read: a regular file of at most
/// `max_bytes` (`O_NONBLOCK`: the open of a FIFO returns at once and is then refused).
pub fn open_bounded(path: &Path, max_bytes: u64) -> Result<std::fs::File, FileError> {
    use std::os::unix::fs::OpenOptionsExt;
    let f = std::fs::OpenOptions::new()
        .read(true)
        .custom_flags(libc::O_NONBLOCK)
        .open(path)
        .map_err(|e| FileError::Io(os_message(&e)))?;
    let m = f.metadata().map_err(|e| FileError::Io(os_message(&e)))?;
    if !m.file_type().is_file() {
        return Err(FileError::NotRegular {
            kind: kind_of(m.file_type()),
        });
    }
    if m.len() > max_bytes {
        return Err(FileError::TooLarge {
            size: m.len(),
            limit: max_bytes,
        });
    }
    Ok(f)
}

/// The bytes of `path` ([`open_bounded`], then at most `max_bytes` read).
pub fn read_bounded_bytes(path: &Path, max_bytes: u64) -> Result<Vec<u8>, FileError> {
    let f = open_bounded(path, max_bytes)?;
    let mut out = Vec::new();
    let mut r = Limited::new(f, max_bytes);
    if let Err(e) = r.read_to_end(&mut out) {
        if r.hit() {
            return Err(FileError::TooLarge {
                size: max_bytes + 1,
                limit: max_bytes,
            });
        }
        return Err(FileError::Io(os_message(&e)));
    }
    Ok(out)
}

/// The text of `path` ([`read_bounded_bytes`], UTF-8).
pub fn read_bounded(path: &Path, max_bytes: u64) -> Result<String, FileError> {
    let bytes = read_bounded_bytes(path, max_bytes)?;
    String::from_utf8(bytes).map_err(|e| FileError::NotText(e.utf8_error().to_string()))
}

/// [`read_bounded`] of a configuration file ([`CONFIG_MAX_BYTES`]), the error one line
/// naming `what` (the flag) and the path: `--config /dev/zero: a character device; only
/// regular files are read`.
pub fn read_config_file(what: &str, path: &Path) -> Result<String, String> {
    read_bounded(path, CONFIG_MAX_BYTES).map_err(|e| {
        format!(
            "{what} {}: {e}",
            crate::cli::echo(&path.display().to_string())
        )
    })
}

/// A reader that fails once more than its limit has been read (a file that grows while
/// it is read stays bounded); [`Limited::hit`] tells that error from others.
pub struct Limited<R> {
    inner: R,
    left: u64,
    hit: bool,
}

impl<R> Limited<R> {
    /// `inner`, at most `limit` bytes of it.
    pub fn new(inner: R, limit: u64) -> Self {
        Limited {
            inner,
            left: limit,
            hit: false,
        }
    }

    /// True once the limit was passed.
    pub fn hit(&self) -> bool {
        self.hit
    }
}

impl<R: Read> Read for Limited<R> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let n = self.inner.read(buf)?;
        if n as u64 > self.left {
            self.hit = true;
            return Err(std::io::Error::other("file too large"));
        }
        self.left -= n as u64;
        Ok(n)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn devices_folders_and_fifos_are_refused_by_kind() {
        let e = read_config_file("--config", Path::new("/dev/zero")).unwrap_err();
        assert_eq!(
            e,
            "--config /dev/zero: a character device; only regular files are read"
        );
        let e = read_bounded(Path::new("/"), 10).unwrap_err();
        assert!(e.to_string().starts_with("a folder"), "{e}");
        let dir = std::env::temp_dir().join(format!("seat-files-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let fifo = dir.join("fifo");
        let c = std::ffi::CString::new(fifo.to_str().unwrap()).unwrap();
        // SAFETY: mkfifo(3) on a NUL-terminated path of this test's own folder.
        assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o600) }, 0);
        // Would block forever without O_NONBLOCK: nobody writes.
        let e = read_bounded(&fifo, 10).unwrap_err();
        assert!(e.to_string().starts_with("a FIFO"), "{e}");
        let big = dir.join("big");
        std::fs::write(&big, [b'x'; 11]).unwrap();
        let e = read_bounded(&big, 10).unwrap_err();
        assert_eq!(e.to_string(), "11 bytes, larger than the limit of 10 bytes");
        assert_eq!(read_bounded(&big, 11).unwrap(), "x".repeat(11));
        let e = read_bounded(&dir.join("none"), 10).unwrap_err();
        assert_eq!(e.to_string(), "No such file or directory");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
