//! The roster of a run's processes: spawn (or wait for a process started by hand),
//! collect the hellos, reap, restart the controller, stop everyone at the end. A child
//! is started as `ROLE --run NAME --config OUT/run.toml`: the resolved configuration is
//! the only thing it is told.
//!
//! Every member announces what it is in its hello ([`Hello`]: backend, device, the config
//! file it loaded and its FNV-1a 64, version); the roster checks it against what the
//! bridge was told: a plant of another backend than `[run] plant_backend` is refused
//! before the go (the run header must not call a real seat a simulation, and the run's
//! settings were validated for that backend); a member that loaded another config file
//! than this run's `run.toml` is a warning at the top of the report (a rig engineer may
//! start the plant with the rig file the bridge's run.toml was resolved from).
//!
//! Death: the roster holds a pidfd (pidfd_open(2)) of every member, spawned or started
//! by hand; [`Roster::wait`] sleeps in ppoll on them, so a member's end wakes the bridge
//! at once, whoever its parent is.

use crate::services::RunServices;
mod describe;

use crate::sys::{
    MemberExit, Reaped, die_with_parent, exit_of_non_child, pidfd_open, try_reap, wait_readable,
};
use anyhow::{Context, bail};
use seat_protocol::config::{Backend, RunSection};
use seat_protocol::ports::Role;
use seat_protocol::signals::stop_requested;
use seat_protocol::*;
use seat_run::report::{ProcessEntry, StartedBy};
use std::collections::BTreeMap;
use std::os::fd::{AsFd, OwnedFd};
use std::path::{Path, PathBuf};
use std::process::{Child, Stdio};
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
    /// Readable once the process has ended (None: not yet known, or already reaped).
    pidfd: Option<OwnedFd>,
    /// When the bridge saw it end, CLOCK_MONOTONIC ns.
    pub ended_seen_ns: Option<u64>,
}

/// A member that ended, as the roster saw it.
#[derive(Debug, Clone, PartialEq)]
pub struct Exit {
    /// Its role.
    pub role: Role,
    /// Its process id.
    pub pid: u32,
    /// True when it was started by hand (the bridge attached to it).
    pub attached: bool,
    /// How it ended.
    pub status: MemberExit,
    /// When the bridge saw it end, CLOCK_MONOTONIC ns.
    pub seen_ns: u64,
}

impl Proc {
    fn take(&mut self, r: Reaped) -> MemberExit {
        self.exit = Some(r.exit.to_string());
        self.cpu_s += r.usage.cpu_s;
        let peak_mb = r.usage.max_rss_kib as f64 * 1024.0 / 1e6;
        self.peak_rss_mb = Some(self.peak_rss_mb.unwrap_or(0.0).max(peak_mb));
        r.exit
    }

    /// Reaps it if the bridge started it and it has ended; returns how it ended.
    fn reap(&mut self) -> Option<MemberExit> {
        if self.exit.is_some() {
            return None;
        }
        let r = try_reap(self.child.as_ref()?)?;
        Some(self.take(r))
    }

    /// A process started by hand whose pidfd says it ended: how (from /proc while it is a
    /// zombie of its own parent).
    fn reap_attached(&mut self) -> Option<MemberExit> {
        if self.exit.is_some() || self.child.is_some() {
            return None;
        }
        let fd = self.pidfd.as_ref()?;
        wait_readable(&[fd.as_fd()], Duration::ZERO).first()?;
        let status = exit_of_non_child(self.pid).unwrap_or(MemberExit::Unknown);
        self.exit = Some(status.to_string());
        Some(status)
    }

    /// Reaps it if it ended (spawned or attached), noting when that was seen.
    fn ended(&mut self) -> Option<Exit> {
        let status = self.reap().or_else(|| self.reap_attached())?;
        let seen_ns = now_ns();
        self.ended_seen_ns = Some(seen_ns);
        self.pidfd = None;
        Some(Exit {
            role: self.role,
            pid: self.pid,
            attached: self.child.is_none(),
            status,
            seen_ns,
        })
    }

    /// Its entry of processes.json / report.json: pid, who started it, and what it said
    /// it is in its hello (`remote`: none; the roster knows which members are remote).
    fn entry(&self, hello: Option<&Hello>, t0_ns: u64) -> ProcessEntry {
        let h = hello.copied().unwrap_or_default();
        let known = hello.is_some();
        let text = |b: &[u8]| known.then(|| get_text(b));
        ProcessEntry {
            role: self.role.as_str().into(),
            pid: self.pid,
            started_by: match self.child {
                Some(_) => StartedBy::Bridge,
                None => StartedBy::Hand,
            },
            backend: text(&h.backend),
            device: text(&h.device),
            config_path: text(&h.config_path),
            config_hash: known.then(|| hash_text(h.config_hash)),
            version: text(&h.version),
            exit: self.exit.clone(),
            ended_seen_ns: self.ended_seen_ns,
            ended_seen_tick: self
                .ended_seen_ns
                .filter(|_| t0_ns > 0)
                .map(|ns| (ns as i64 - t0_ns as i64).div_euclid(TICK_NS as i64)),
            peak_rss_mb: self.peak_rss_mb,
            remote: None,
        }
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
    /// The plant backend the bridge was told (`[run] plant_backend` of run.toml).
    expect_backend: Backend,
    /// FNV-1a 64 of run.toml's bytes.
    config_hash: u64,
    /// Mismatches worth a warning at the top of the report, one line each.
    pub warnings: Vec<String>,
    /// The pid of the newest foreign hello noted in `warnings` (0: none): published as
    /// [`RunControl::noted_stray_pid`], the refused process's sign that it may leave.
    pub noted_stray_pid: u32,
    /// Members on another host (no pidfd: see [`crate::remote`]).
    remote: Vec<crate::remote::RemoteMember>,
    /// Config paths as the report names them: (what a member said, what to show).
    config_shown: Vec<(String, String)>,
}

fn spawn(role: Role, run: &str, config: &Path) -> anyhow::Result<Child> {
    let mut c = crate::multicall::member_command(role)?;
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
        .with_context(|| format!("starting the {}", role.as_str()))
}

impl Roster {
    /// Starts every role not in `attach` with `--run run --config config`.
    pub fn start(run: &str, config: &Path, attach: &[Role]) -> anyhow::Result<Roster> {
        let all = [Role::Excitation, Role::Controller, Role::Plant];
        Roster::start_roles(run, config, &all, attach)
    }

    /// Starts `roles` (those not in `attach`) with `--run run --config config`; the
    /// roster then waits for the hellos of these roles only (`bridge replay`: the
    /// controller alone, the bridge plays the plant).
    pub fn start_roles(
        run: &str,
        config: &Path,
        roles: &[Role],
        attach: &[Role],
    ) -> anyhow::Result<Roster> {
        let text = seat_protocol::files::read_config_file("run.toml", config)
            .map_err(anyhow::Error::msg)?;
        let expect_backend = RunSection::from_toml_str(&text)
            .with_context(|| format!("{}", config.display()))?
            .plant_backend;
        let mut procs = Vec::new();
        for &role in roles {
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
            let pid = child.as_ref().map(|c| c.id()).unwrap_or(0);
            procs.push(Proc {
                role,
                pid,
                pidfd: child.as_ref().and_then(|_| pidfd_open(pid).ok()),
                child,
                exit: None,
                cpu_s: 0.0,
                peak_rss_mb: None,
                ended_seen_ns: None,
            });
        }
        Ok(Roster {
            procs,
            run: run.to_string(),
            config: config.to_path_buf(),
            hellos: BTreeMap::new(),
            controller_restarts: 0,
            expect_backend,
            config_hash: fnv1a64(text.as_bytes()),
            warnings: Vec::new(),
            noted_stray_pid: 0,
            remote: Vec::new(),
            config_shown: Vec::new(),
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
        let r = self
            .await_hellos(svc, timeout_s)
            .and_then(|_| self.check_identities())
            .and_then(|_| self.watch_attached());
        if r.is_err() {
            self.stop_all(svc, control);
        }
        r
    }

    /// Checks what each member said it is against what the bridge was told (see the
    /// module doc): another plant backend is refused, another config file a warning.
    fn check_identities(&mut self) -> anyhow::Result<()> {
        let told = self.expect_backend.as_str();
        for p in &self.procs {
            let Some(h) = self.hellos.get(&(p.role as u32)) else {
                continue;
            };
            let (by, path) = (started_by(p), get_text(&h.config_path));
            if p.role == Role::Plant && get_text(&h.backend) != told {
                bail!(
                    "the plant (pid {}, {by}) runs backend {} (device {}, config {}), but this run was told plant_backend {told} ({}): start the bridge with --plant-backend {} or the plant with --config {}",
                    h.pid,
                    get_text(&h.backend),
                    get_text(&h.device),
                    if path.is_empty() { "none" } else { &path },
                    self.config.display(),
                    get_text(&h.backend),
                    self.config.display()
                );
            }
            if h.config_hash != self.config_hash {
                self.warnings.push(format!(
                    "the {} (pid {}, {by}) loaded config {} ({}), not this run's {} ({}): its settings may differ from the inputs below",
                    p.role.as_str(),
                    h.pid,
                    if path.is_empty() { "none (every default)".to_string() } else { path },
                    hash_text(h.config_hash),
                    self.config.display(),
                    hash_text(self.config_hash)
                ));
            }
        }
        Ok(())
    }

    /// Takes each attached member's pid from its hello and opens its pidfd.
    fn watch_attached(&mut self) -> anyhow::Result<()> {
        for p in self.procs.iter_mut().filter(|p| p.child.is_none()) {
            let Some(h) = self.hellos.get(&(p.role as u32)) else {
                continue;
            };
            p.pid = h.pid;
            if self.remote.iter().any(|m| m.role == p.role) {
                continue; // its pid is another host's: no pidfd (crate::remote)
            }
            p.pidfd = Some(pidfd_open(h.pid).with_context(|| {
                format!(
                    "the {} (pid {}) said hello but cannot be watched (pidfd_open)",
                    p.role.as_str(),
                    h.pid
                )
            })?);
        }
        Ok(())
    }

    /// Sleeps up to `timeout`, waking at once when a member (spawned or attached) ends.
    pub fn wait(&self, timeout: Duration) {
        let fds: Vec<_> = self
            .procs
            .iter()
            .filter(|p| p.exit.is_none())
            .filter_map(|p| p.pidfd.as_ref().map(|f| f.as_fd()))
            .collect();
        wait_readable(&fds, timeout);
    }

    fn await_hellos(&mut self, svc: &RunServices, timeout_s: f64) -> anyhow::Result<()> {
        let start = Instant::now();
        let ours = layout_signature();
        while self.hellos.len() < self.procs.len() {
            let mut foreign = Vec::new();
            svc.drain_hellos(|h| {
                // A role the bridge started speaks only through that process: a hello
                // from another pid (a second `controller --run NAME`) is not the member.
                let started = self.procs.iter().find(|p| p.role as u32 == h.role);
                match started.and_then(|p| p.child.as_ref()).map(|c| c.id()) {
                    Some(pid) if pid != h.pid => foreign.push((h, pid)),
                    _ => {
                        self.hellos.insert(h.role, h);
                    }
                }
            })?;
            for (h, pid) in foreign {
                self.note_foreign_hello(&h, pid);
            }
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
            if let Some(x) = self.reap_any() {
                bail!(
                    "the {} process ended before the run started ({}); see its message above",
                    x.role.as_str(),
                    x.status
                );
            }
            if stop_requested() {
                bail!("interrupted while connecting");
            }
            if start.elapsed().as_secs_f64() > timeout_s {
                let missing: Vec<&str> = [Role::Plant, Role::Controller, Role::Excitation]
                    .iter()
                    .filter(|r| self.procs.iter().any(|p| p.role == **r))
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

    /// Notes (once per pid) a hello for a role the bridge started, from another process.
    fn note_foreign_hello(&mut self, h: &Hello, started_pid: u32) {
        let role = Role::from_u32(h.role).map_or("unknown", |r| r.as_str());
        let line = format!(
            "a {role} hello from pid {} was ignored: the run's {role} is pid {started_pid}",
            h.pid
        );
        if !self.warnings.contains(&line) {
            eprintln!("bridge: {line}");
            self.warnings.push(line);
        }
        self.noted_stray_pid = h.pid;
    }

    /// The run's controller: the process whose commands the plant applies (0: none —
    /// it ended and was not replaced).
    pub fn controller_pid(&self) -> u32 {
        self.member_pid(Role::Controller)
    }

    /// The process of the run's `role` (0: none alive; [`REMOTE_CONTROLLER_PID`]: it is
    /// on another host, its tunnel publishes for it).
    pub fn member_pid(&self, role: Role) -> u32 {
        let alive = self
            .procs
            .iter()
            .find(|p| p.role == role && p.exit.is_none());
        match alive {
            Some(_) if self.remote.iter().any(|m| m.role == role) => {
                seat_protocol::REMOTE_CONTROLLER_PID
            }
            Some(p) => p.pid,
            None => 0,
        }
    }

    /// Names the run's members in `control` (the one rightful publisher of each stream,
    /// issue 21) and tells the bridge's own subscribers.
    pub fn set_rightful(&self, svc: &RunServices, control: &mut RunControl) {
        control.controller_pid = self.member_pid(Role::Controller);
        control.excitation_pid = self.member_pid(Role::Excitation);
        control.plant_pid = self.member_pid(Role::Plant);
        control.noted_stray_pid = self.noted_stray_pid;
        svc.set_rightful(control);
    }

    /// During the run: counts floor samples not from the run's excitation
    /// ([`RunServices::watch_floor`]), and a hello from a process that is not the run's
    /// member of that role (a second `excitation --run NAME` refused its publisher)
    /// becomes a warning in the report, once per pid; `control` then names the pid
    /// ([`RunControl::noted_stray_pid`]) so the refused process may leave.
    pub fn watch_strays(
        &mut self,
        svc: &RunServices,
        control: &mut RunControl,
    ) -> anyhow::Result<()> {
        svc.watch_floor()?;
        let mut foreign = Vec::new();
        svc.drain_hellos(|h| {
            let member = Role::from_u32(h.role).map_or(0, |r| self.member_pid(r));
            if member != h.pid && member != seat_protocol::REMOTE_CONTROLLER_PID {
                foreign.push((h, member));
            }
        })?;
        for (h, pid) in foreign {
            self.note_foreign_hello(&h, pid);
        }
        control.noted_stray_pid = self.noted_stray_pid;
        Ok(())
    }

    /// Reaps whichever member has ended, spawned or attached (one per call).
    pub fn reap_any(&mut self) -> Option<Exit> {
        self.procs.iter_mut().find_map(|p| p.ended())
    }

    /// Starts a new controller in place of the one that ended; returns its pid. The dead
    /// one's resources go first: the command service admits one publisher, and a killed
    /// controller's holds the slot until iceoryx2's dead-node cleanup removes it.
    pub fn restart_controller(&mut self, svc: &RunServices) -> anyhow::Result<u32> {
        svc.reclaim_dead_nodes();
        let child = spawn(Role::Controller, &self.run, &self.config)?;
        let pid = child.id();
        self.controller_restarts += 1;
        if let Some(p) = self.procs.iter_mut().find(|p| p.role == Role::Controller) {
            p.child = Some(child);
            p.exit = None;
            p.pid = pid;
            p.pidfd = pidfd_open(pid).ok();
            p.ended_seen_ns = None;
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
}

fn started_by(p: &Proc) -> &'static str {
    if p.child.is_some() {
        "started by the bridge"
    } else {
        "started by hand"
    }
}
