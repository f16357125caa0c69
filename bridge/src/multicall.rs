//! One executable for the whole run (issue 20): the `bridge` binary is also the plant,
//! the controller and the excitation. The roster starts each member as this same
//! executable with `argv[0]` set to the member's name, and [`dispatch`], the first thing
//! `bridge`'s `main` does, runs that member's own `main` (`seat_plant::member::plant`,
//! `seat_plant::member::excitation`, `seat_controller::member`) — busybox-style.
//!
//! Why: `cargo run --release --bin bridge -- run …` builds the bridge binary only, and a
//! run needs all four. With one executable the README's first command works from a clean
//! clone, and a run's members are always the build of the bridge that started them (a
//! stale `plant` beside a rebuilt `bridge` cannot be started by mistake). The separate
//! `plant`, `controller` and `excitation` binaries stay for members started by hand: a
//! DAQ-backed plant the bridge attaches to, a controller on another host.

use seat_protocol::ports::Role;
use std::ffi::OsStr;
use std::path::Path;
use std::process::Command;

/// The member `argv[0]` names (its file name: `plant`, `controller`, `excitation`).
fn member_of(argv0: &OsStr) -> Option<Role> {
    let name = Path::new(argv0).file_name()?.to_str()?;
    Role::from_name(name)
}

/// Runs the member's `main` (it does not return) when this process was started as one;
/// returns when it is the bridge. The process takes the member's name (`ps`, `top` and
/// `/proc/PID/comm` show `plant`, not `bridge`).
pub fn dispatch() {
    let Some(role) = std::env::args_os().next().as_deref().and_then(member_of) else {
        return;
    };
    crate::sys::set_thread_name(role.as_str());
    match role {
        Role::Plant => seat_plant::member::plant::main(),
        Role::Excitation => seat_plant::member::excitation::main(),
        Role::Controller => seat_controller::member::main(),
    }
}

/// The command that starts `role` as a member: this executable, `argv[0]` = the role.
pub fn member_command(role: Role) -> anyhow::Result<Command> {
    use anyhow::Context;
    use std::os::unix::process::CommandExt;
    let me = std::env::current_exe().context("locating the bridge's own executable")?;
    let mut c = Command::new(me);
    c.arg0(role.as_str());
    Ok(c)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn argv0_names_the_member() {
        assert_eq!(member_of(OsStr::new("plant")), Some(Role::Plant));
        assert_eq!(
            member_of(OsStr::new("/x/y/controller")),
            Some(Role::Controller)
        );
        assert_eq!(member_of(OsStr::new("excitation")), Some(Role::Excitation));
        assert_eq!(member_of(OsStr::new("target/release/bridge")), None);
        assert_eq!(member_of(OsStr::new("plant2")), None);
    }
}
