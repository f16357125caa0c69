//! The roster of a run's processes: spawn (or wait for a process started by hand),
//! collect the hellos, reap, restart the controller, stop everyone at the end. A child
//! is started as `ROLE --run NAME --config OUT/run.toml`: the resolved configuration is
//! the only thing it is told.

use crate::services::RunServices;
use crate::sys::{Reaped, die_with_parent, try_reap};
use anyhow::{Context, bail};
use seat_protocol::ports::Role;
use seat_protocol::signals::stop_requested;
use seat_protocol::*;
use serde_json::{Value, json};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// One process of the run.
pub struct Proc {
    /// Its role.
    pub role: Role,
    /// The child, when the bridge started it.
    pub child: Option<Child>,
    /// How it ended, once reaped.
    pub exit: Option<String>,
    /// CPU time of the reaped incarnations, s.
    pub cpu_s: f64,
    /// Highest peak resident size of its reaped incarnations, MB (None: not reaped or
    /// started by hand).
    pub peak_rss_mb: Option<f64>,
    /// Process id (from its hello for processes started by hand).
    pub pid: u32,
}

impl Proc {
    fn take(&mut self, r: Reaped) -> String {
        self.exit = Some(r.status.clone());
        self.cpu_s += r.usage.cpu_s;
        let peak_mb = r.usage.max_rss_kib as f64 * 1024.0 / 1e6;
        self.peak_rss_mb = Some(self.peak_rss_mb.unwrap_or(0.0).max(peak_mb));
        r.status
    }

    /// Reaps it if the bridge started it and it has ended; returns how it ended.
    fn reap(&mut self) -> Option<String> {
        if self.exit.is_some() {
            return None;
        }
        let r = try_reap(self.child.as_ref()?)?;
        Some(self.take(r))
    }
}

/// The processes of a run.
pub struct Roster {
    /// Plant, controller, excitation, in start order.
    pub procs: Vec<Proc>,
    run: String,
    config: PathBuf,
    /// The hellos received, by role.
    pub hellos: BTreeMap<u32, Hello>,
    /// Controller restarts so far.
    pub controller_restarts: u32,
}

fn sibling_exe(name: &str) -> anyhow::Result<PathBuf> {
    let me = std::env::current_exe().context("current_exe")?;
    let dir = me.parent().context("exe dir")?;
    let p = dir.join(name);
    if p.exists() {
        Ok(p)
    } else {
        bail!(
            "cannot find the `{name}` binary beside {} (build the workspace: cargo build --release)",
            me.display()
        )
    }
}

fn spawn(role: Role, run: &str, config: &Path) -> anyhow::Result<Child> {
    let exe = sibling_exe(role.as_str())?;
    let mut c = Command::new(&exe);
    c.arg("--run").arg(run).arg("--config").arg(config);
    c.stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::inherit());
    // A child must not outlive a bridge that was killed: SIGTERM it (it then stops
    // cleanly and removes its node), so the next run starts without a manual step.
    // SAFETY: die_with_parent only calls prctl, which is async-signal-safe; nothing else
    // runs between fork and exec.
    unsafe {
        use std::os::unix::process::CommandExt;
        c.pre_exec(die_with_parent);
    }
    c.spawn()
        .with_context(|| format!("starting {}", exe.display()))
}

impl Roster {
    /// Starts every role not in `attach` with `--run run --config config`.
    pub fn start(run: &str, config: &Path, attach: &[Role]) -> anyhow::Result<Roster> {
        let mut procs = Vec::new();
        for role in [Role::Excitation, Role::Controller, Role::Plant] {
            let child = if attach.contains(&role) {
                eprintln!(
                    "bridge: waiting for a {} started by hand with `--run {run} --config {}`",
                    role.as_str(),
                    config.display()
                );
                None
            } else {
                Some(spawn(role, run, config)?)
            };
            procs.push(Proc {
                role,
                pid: child.as_ref().map(|c| c.id()).unwrap_or(0),
                child,
                exit: None,
                cpu_s: 0.0,
                peak_rss_mb: None,
            });
        }
        Ok(Roster {
            procs,
            run: run.to_string(),
            config: config.to_path_buf(),
            hellos: BTreeMap::new(),
            controller_restarts: 0,
        })
    }

    /// Waits until all three processes said hello (checking their protocol), or fails
    /// (a process ended, a signal, the timeout) after stopping everyone.
    pub fn connect(
        &mut self,
        svc: &RunServices,
        control: &mut RunControl,
        timeout_s: f64,
    ) -> anyhow::Result<()> {
        let r = self.await_hellos(svc, timeout_s);
        if r.is_err() {
            self.stop_all(svc, control);
        }
        r?;
        for p in self.procs.iter_mut() {
            if let Some(h) = self.hellos.get(&(p.role as u32)) {
                p.pid = h.pid;
            }
        }
        Ok(())
    }

    fn await_hellos(&mut self, svc: &RunServices, timeout_s: f64) -> anyhow::Result<()> {
        let start = Instant::now();
        let ours = layout_signature();
        while self.hellos.len() < 3 {
            svc.drain_hellos(|h| {
                self.hellos.insert(h.role, h);
            })?;
            for h in self.hellos.values() {
                let role = Role::from_u32(h.role)
                    .map(|r| r.as_str())
                    .unwrap_or("unknown");
                if h.protocol_version != PROTOCOL_VERSION || h.layout != ours {
                    bail!(
                        "the {role} (pid {}) speaks protocol v{} with payload sizes {:?}; this bridge speaks v{PROTOCOL_VERSION} with {:?}: rebuild both from one version",
                        h.pid,
                        h.protocol_version,
                        h.layout,
                        ours
                    );
                }
            }
            if let Some((role, text)) = self.reap_any() {
                bail!(
                    "the {} process ended before the run started ({text}); see its message above",
                    role.as_str()
                );
            }
            if stop_requested() {
                bail!("interrupted while connecting");
            }
            if start.elapsed().as_secs_f64() > timeout_s {
                let missing: Vec<&str> = [Role::Plant, Role::Controller, Role::Excitation]
                    .iter()
                    .filter(|r| !self.hellos.contains_key(&(**r as u32)))
                    .map(|r| r.as_str())
                    .collect();
                bail!(
                    "no {} joined run '{}' within {timeout_s} s",
                    missing.join(", "),
                    self.run
                );
            }
            std::thread::sleep(Duration::from_millis(2));
        }
        Ok(())
    }

    /// Reaps whichever child has ended (one per call).
    pub fn reap_any(&mut self) -> Option<(Role, String)> {
        self.procs
            .iter_mut()
            .find_map(|p| p.reap().map(|t| (p.role, t)))
    }

    /// Starts a new controller in place of the one that ended; returns its pid.
    pub fn restart_controller(&mut self) -> anyhow::Result<u32> {
        let child = spawn(Role::Controller, &self.run, &self.config)?;
        let pid = child.id();
        self.controller_restarts += 1;
        if let Some(p) = self.procs.iter_mut().find(|p| p.role == Role::Controller) {
            p.child = Some(child);
            p.exit = None;
            p.pid = pid;
        }
        Ok(pid)
    }

    /// Tells everyone to stop, reaps the children (SIGKILL after 3 s).
    pub fn stop_all(&mut self, svc: &RunServices, control: &mut RunControl) {
        control.phase = RunPhase::Stop as u32;
        let deadline = Instant::now() + Duration::from_secs(3);
        loop {
            let _ = svc.publish_control(*control);
            while self.reap_any().is_some() {}
            let alive = self
                .procs
                .iter()
                .filter(|p| p.child.is_some() && p.exit.is_none())
                .count();
            if alive == 0 {
                break;
            }
            if Instant::now() > deadline {
                for p in self.procs.iter_mut() {
                    if let (Some(c), None) = (p.child.as_mut(), &p.exit) {
                        let _ = c.kill();
                        std::thread::sleep(Duration::from_millis(20));
                        if let Some(t) = p.reap() {
                            p.exit = Some(format!("{t} (killed after the stop timeout)"));
                        }
                    }
                }
                break;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    /// Who is in the run, for people and tools that attach (and for fault tests).
    pub fn write_processes_json(&self, path: &Path, t0_ns: u64) -> anyhow::Result<()> {
        let processes: Vec<Value> = self
            .procs
            .iter()
            .map(|p| json!({"role": p.role.as_str(), "pid": p.pid}))
            .collect();
        let v = json!({
            "run": self.run, "t0_ns": t0_ns, "bridge_pid": std::process::id(),
            "processes": processes
        });
        std::fs::write(path, serde_json::to_string_pretty(&v)? + "\n")
            .with_context(|| format!("{}: cannot write", path.display()))
    }

    /// The processes with how they ended and their peak resident size, for report.json
    /// and the final processes.json (`bridge_peak_rss_mb`: VmHWM of the bridge).
    pub fn summary_json(&self, t0_ns: u64, bridge_peak_rss_mb: Option<f64>) -> Value {
        json!({
            "run": self.run, "t0_ns": t0_ns, "bridge_pid": std::process::id(),
            "bridge_peak_rss_mb": bridge_peak_rss_mb,
            "processes": self.procs.iter().map(|p| json!({
                "role": p.role.as_str(),
                "pid": p.pid,
                "started_by": if p.child.is_some() { "bridge" } else { "hand" },
                "exit": p.exit,
                "peak_rss_mb": p.peak_rss_mb,
            })).collect::<Vec<_>>(),
        })
    }
}
