//! The bridge's system calls that `seat_protocol::sys` does not have (statvfs, prctl);
//! wait4/rusage, getrusage and uname are `seat_protocol::sys`'s ([`try_reap`],
//! [`own_cpu_s`], [`own_peak_rss_mb`], [`kernel`] are thin uses of it).

pub use seat_protocol::sys::{MemberExit, Reaped, kernel, try_reap};
use seat_protocol::sys::{Who, rusage};

/// CPU time (user + system) of this process so far, s.
pub fn own_cpu_s() -> f64 {
    rusage(Who::Process).cpu_s
}

/// Peak resident set size of this process (ru_maxrss), MB (10⁶ bytes).
pub fn own_peak_rss_mb() -> Option<f64> {
    let kib = rusage(Who::Process).max_rss_kib;
    (kib > 0).then(|| kib as f64 * 1024.0 / 1e6)
}

/// Free bytes of the file system holding `path` (statvfs).
pub fn free_bytes(path: &std::ffi::CStr) -> std::io::Result<u64> {
    // SAFETY: statvfs is plain data.
    let mut st: libc::statvfs = unsafe { std::mem::zeroed() };
    // SAFETY: valid C string and pointer.
    let rc = unsafe { libc::statvfs(path.as_ptr(), &mut st) };
    if rc != 0 {
        return Err(std::io::Error::last_os_error());
    }
    Ok(st.f_bavail as u64 * st.f_frsize as u64)
}

/// Names the calling thread (for the main thread: the process's `comm`, what `ps` and
/// `/proc/PID/comm` show); names longer than 15 bytes are cut by the kernel.
pub fn set_thread_name(name: &str) {
    let Ok(c) = std::ffi::CString::new(name) else {
        return;
    };
    // SAFETY: PR_SET_NAME reads a NUL-terminated string of at most 16 bytes from the
    // pointer, which `c` keeps alive for the call.
    unsafe {
        libc::prctl(libc::PR_SET_NAME, c.as_ptr() as libc::c_ulong, 0, 0, 0);
    }
}

/// Makes the calling (forked, not yet exec'd) child get SIGTERM when its parent dies.
/// Meant for `CommandExt::pre_exec`: prctl is async-signal-safe.
pub fn die_with_parent() -> std::io::Result<()> {
    // SAFETY: plain prctl with integer arguments.
    let rc = unsafe {
        libc::prctl(
            libc::PR_SET_PDEATHSIG,
            libc::SIGTERM as libc::c_ulong,
            0,
            0,
            0,
        )
    };
    if rc != 0 {
        return Err(std::io::Error::last_os_error());
    }
    Ok(())
}

/// A pidfd (pidfd_open(2), Linux ≥ 5.3) of process `pid`: readable once the process has
/// ended, whether or not it is the bridge's child. Err: the process is gone (ESRCH) or
/// the kernel has no pidfd.
pub fn pidfd_open(pid: u32) -> std::io::Result<std::os::fd::OwnedFd> {
    use std::os::fd::FromRawFd;
    // SAFETY: pidfd_open takes a pid and flags and returns a new fd or -1.
    let fd = unsafe { libc::syscall(libc::SYS_pidfd_open, pid as libc::pid_t, 0) };
    if fd < 0 {
        return Err(std::io::Error::last_os_error());
    }
    // SAFETY: fd is a fresh descriptor that nothing else owns.
    Ok(unsafe { std::os::fd::OwnedFd::from_raw_fd(fd as i32) })
}

/// Waits up to `timeout` for any of `fds` to become readable (ppoll, ns resolution);
/// returns the indices of those that are (empty: the timeout passed, or a signal).
pub fn wait_readable(fds: &[std::os::fd::BorrowedFd], timeout: std::time::Duration) -> Vec<usize> {
    use std::os::fd::AsRawFd;
    let mut p: Vec<libc::pollfd> = fds
        .iter()
        .map(|f| libc::pollfd {
            fd: f.as_raw_fd(),
            events: libc::POLLIN,
            revents: 0,
        })
        .collect();
    let ts = libc::timespec {
        tv_sec: timeout.as_secs() as libc::time_t,
        tv_nsec: timeout.subsec_nanos() as libc::c_long,
    };
    if p.is_empty() {
        std::thread::sleep(timeout);
        return Vec::new();
    }
    // SAFETY: p is a valid array of p.len() pollfds; ts a valid timespec; no sigmask.
    let n = unsafe { libc::ppoll(p.as_mut_ptr(), p.len() as _, &ts, std::ptr::null()) };
    if n <= 0 {
        return Vec::new();
    }
    (0..p.len()).filter(|&i| p[i].revents != 0).collect()
}

/// How a process that is not the bridge's child ended, from /proc/PID/stat while it is a
/// zombie (field 52, exit_code, in wait(2) encoding); None once its parent reaped it.
pub fn exit_of_non_child(pid: u32) -> Option<MemberExit> {
    let s = seat_run::host::procfs::read_pid_stat(pid)?;
    if s.state != 'Z' {
        return None;
    }
    Some(MemberExit::of_wait_status(s.exit_code?))
}
