//! A terminal for the viewer's tests (`bridge watch` in tmux, issue 11; across the link,
//! issue 23): a tmux session on a server socket of its own, 80×24, read with
//! capture-pane and typed into with send-keys.

use std::process::Command;
use std::time::{Duration, Instant};

/// Whether tmux is installed.
pub fn tmux_present() -> bool {
    Command::new("tmux").arg("-V").output().is_ok()
}

/// For a test that drives a terminal: true when tmux is here; else it says the test is
/// skipped and returns false — on CI (`CI` set) a missing tmux fails instead
/// (.ci/run installs it).
pub fn tmux_or_skip() -> bool {
    if tmux_present() {
        return true;
    }
    assert!(
        std::env::var_os("CI").is_none(),
        "tmux is missing on CI (.ci/run installs it)"
    );
    eprintln!("SKIPPED: tmux is not installed (.ci/run installs it)");
    false
}

/// A tmux session of its own (own server socket too), killed when dropped.
pub struct Tmux {
    socket: String,
    name: String,
}

impl Tmux {
    /// Starts `cmd` in a new 80×24 session `name` on server socket `socket`.
    pub fn start(socket: &str, name: &str, cmd: &str) -> Tmux {
        let ok = Command::new("tmux")
            .args(["-L", socket, "new-session", "-d", "-s", name])
            .args(["-x", "80", "-y", "24", cmd])
            .status()
            .expect("tmux new-session")
            .success();
        assert!(ok, "tmux new-session {name} failed");
        Tmux {
            socket: socket.into(),
            name: name.into(),
        }
    }

    /// The screen now.
    pub fn capture(&self) -> String {
        let o = Command::new("tmux")
            .args(["-L", &self.socket, "capture-pane", "-p", "-t", &self.name])
            .output()
            .expect("tmux capture-pane");
        String::from_utf8_lossy(&o.stdout).into_owned()
    }

    /// Types `keys` (tmux send-keys words: `t`, `K1=0.6`, `Enter`).
    pub fn keys(&self, keys: &[&str]) {
        let ok = Command::new("tmux")
            .args(["-L", &self.socket, "send-keys", "-t", &self.name])
            .args(keys)
            .status()
            .expect("tmux send-keys")
            .success();
        assert!(ok, "send-keys to {}", self.name);
    }

    /// Whether the session is still there.
    pub fn alive(&self) -> bool {
        Command::new("tmux")
            .args(["-L", &self.socket, "has-session", "-t", &self.name])
            .stderr(std::process::Stdio::null())
            .status()
            .map(|s| s.success())
            .unwrap_or(false)
    }

    /// Captures until `pred` holds (or `limit` passes); returns the last screen.
    pub fn wait_for(&self, limit: Duration, pred: impl Fn(&str) -> bool) -> (bool, String) {
        let start = Instant::now();
        loop {
            let s = self.capture();
            if pred(&s) {
                return (true, s);
            }
            if start.elapsed() > limit {
                return (false, s);
            }
            std::thread::sleep(Duration::from_millis(100));
        }
    }
}

impl Drop for Tmux {
    fn drop(&mut self) {
        let _ = Command::new("tmux")
            .args(["-L", &self.socket, "kill-session", "-t", &self.name])
            .stderr(std::process::Stdio::null())
            .status();
    }
}
