//! The bridge's system calls that `seat_protocol::sys` does not have (statvfs, prctl);
//! wait4/rusage, getrusage and uname are `seat_protocol::sys`'s ([`try_reap`],
//! [`own_cpu_s`], [`own_peak_rss_mb`], [`kernel`] are thin uses of it).

pub use seat_protocol::sys::{Reaped, kernel, try_reap};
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
