//! What the report and processes.json say of the members: the plant's line of the run
//! header, each member's entry (pid, who started it, what its hello said), the config
//! paths as the report names them, the remote members.

use super::{Roster, started_by};
use anyhow::Context;
use seat_protocol::ports::Role;
use seat_protocol::*;
use seat_run::report::ProcessEntry;
use serde_json::{Value, json};
use std::path::Path;

impl Roster {
    /// Each member's role and pid (a remote member's pid is another host's).
    pub fn pids(&self) -> impl Iterator<Item = (Role, u32)> + '_ {
        self.procs.iter().map(|p| (p.role, p.pid))
    }

    /// The plant's backend as the plant announced it ("?" before its hello).
    pub fn plant_backend(&self) -> String {
        self.hellos
            .get(&(Role::Plant as u32))
            .map(|h| get_text(&h.backend))
            .unwrap_or_else(|| "?".into())
    }

    /// The plant as the run header's line says it: backend, device, config and hash, who
    /// started it.
    pub fn plant_line(&self) -> String {
        let Some(p) = self.procs.iter().find(|p| p.role == Role::Plant) else {
            return "?".into();
        };
        match self.hellos.get(&(Role::Plant as u32)) {
            Some(h) => format!(
                "{} (device {}; config {} {}; plant v{}, pid {}, {})",
                get_text(&h.backend),
                get_text(&h.device),
                self.shown_config(h),
                hash_text(h.config_hash),
                get_text(&h.version),
                h.pid,
                started_by(p)
            ),
            None => "?".into(),
        }
    }

    /// Each member's entry of processes.json and report.json `header.processes`.
    pub fn processes(&self, t0_ns: u64) -> Vec<ProcessEntry> {
        self.procs
            .iter()
            .map(|p| {
                let hello = self.hellos.get(&(p.role as u32));
                let via = self.remote.iter().find(|m| m.role == p.role);
                ProcessEntry {
                    config_path: hello.map(|h| self.shown_config(h)),
                    remote: via.map(|m| m.via.clone()),
                    ..p.entry(hello, t0_ns)
                }
            })
            .collect()
    }

    /// From now on the report names the run.toml the members were told — the staging
    /// folder's, or (attached) the live link's — as `fin/run.toml`, where it is once the
    /// run folder `fin` is in place.
    pub fn show_configs_in(&mut self, staging: &Path, fin: &Path) {
        let shown = fin.join("run.toml").display().to_string();
        for told in [staging.to_path_buf(), seat_run::folder::live_dir(fin)] {
            let told = told.join("run.toml").display().to_string();
            self.config_shown.push((told, shown.clone()));
        }
    }

    /// A member's config path as the report names it.
    fn shown_config(&self, h: &Hello) -> String {
        let told = get_text(&h.config_path);
        match self.config_shown.iter().find(|(t, _)| *t == told) {
            Some((_, shown)) => shown.clone(),
            None => told,
        }
    }

    /// Marks members as being on another host (attached without a pidfd).
    pub fn set_remote(&mut self, remote: &[crate::remote::RemoteMember]) {
        self.remote = remote.to_vec();
    }

    /// The run's name.
    pub fn run(&self) -> &str {
        &self.run
    }

    /// The members on another host (empty: all on this host).
    pub fn remote(&self) -> &[crate::remote::RemoteMember] {
        &self.remote
    }

    /// The run header's line of remote members (None: all on this host).
    pub fn remote_line(&self) -> Option<String> {
        (!self.remote.is_empty()).then(|| crate::remote::header_line(&self.remote))
    }

    /// Who is in the run and what each said it is, for people and tools that attach (and
    /// for fault tests).
    pub fn write_processes_json(&self, path: &Path, t0_ns: u64) -> anyhow::Result<()> {
        let v = json!({
            "run": self.run, "t0_ns": t0_ns, "bridge_pid": std::process::id(),
            "processes": self.processes(t0_ns)
        });
        std::fs::write(path, serde_json::to_string_pretty(&v)? + "\n")
            .with_context(|| format!("{}: cannot write", path.display()))
    }

    /// The processes with what they said they are, how they ended and their peak
    /// resident size, for report.json and the final processes.json
    /// (`bridge_peak_rss_mb`: VmHWM of the bridge).
    pub fn summary_json(&self, t0_ns: u64, bridge_peak_rss_mb: Option<f64>) -> Value {
        json!({
            "run": self.run, "t0_ns": t0_ns, "bridge_pid": std::process::id(),
            "bridge_peak_rss_mb": bridge_peak_rss_mb,
            "processes": self.processes(t0_ns),
        })
    }
}
