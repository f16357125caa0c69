//! Service names and per-run namespaces.
//!
//! Every run has a name; all of its services live under `seat-hil/<run>/…`, and its
//! iceoryx2 files use a root path and a prefix of its own ([`run_config`]), so two runs,
//! or two test cases, never see each other's samples and a crashed run's leftovers
//! are confined to that namespace.

use iceoryx2::config::Config;
use iceoryx2::node::NodeCreationFailure;
use iceoryx2::prelude::*;
use iceoryx2_bb_system_types::file_name::FileName;
use iceoryx2_bb_system_types::path::Path;

/// Where a run's namespace lives (`owner`, which checks it there), under their old paths.
pub use crate::owner::{run_root_path, shm_prefix};

/// The streams of a run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stream {
    /// excitation → plant, bridge
    Floor,
    /// plant → controller, bridge
    Sensors,
    /// controller → plant, bridge
    Command,
    /// plant → bridge
    Telemetry,
    /// bridge → all
    Control,
    /// all → bridge
    Hello,
    /// bridge → viewers: the live status (`bridge watch`, [`crate::live::LiveStatus`])
    Status,
    /// clients → controller: live tuning, request–response (`tuning.rs`)
    Tune,
    /// controller → bridge: every change the law made (`tuning.rs`)
    LawEvents,
    /// a remote member's host → bridge: the member alive or dead (`member_state.rs`)
    MemberState,
    /// plant host's tunnel → controller host's tunnel: a tuning request relayed across
    /// the link, which carries no request–response service (`tuning::TuneAsk`, issue 23)
    TuneAsk,
    /// controller host's tunnel → plant host's tunnel: the controller's answer to a
    /// relayed request (`tuning::TuneAnswer`)
    TuneAnswer,
    /// plant host's tunnel → viewers: the link's state (`live::LiveLink`, `bridge watch`)
    Link,
}

impl Stream {
    /// The last element of the service name.
    pub fn as_str(self) -> &'static str {
        match self {
            Stream::Floor => "floor",
            Stream::Sensors => "sensors",
            Stream::Command => "command",
            Stream::Telemetry => "telemetry",
            Stream::Control => "control",
            Stream::Hello => "hello",
            Stream::Status => "status",
            Stream::Tune => "tune",
            Stream::LawEvents => "law-events",
            Stream::MemberState => "member-state",
            Stream::TuneAsk => "tune-ask",
            Stream::TuneAnswer => "tune-answer",
            Stream::Link => "link",
        }
    }
}

/// Error for a run name that cannot name a namespace.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error(
    "run name '{}' is not allowed: use 1 to 32 characters from [A-Za-z0-9-]",
    crate::cli::echo(.0)
)]
pub struct BadRunName(pub String);

/// Creating a process's node in a run's namespace failed.
#[derive(Debug, thiserror::Error)]
pub enum NodeError {
    /// The run name cannot name a namespace.
    #[error(transparent)]
    RunName(#[from] BadRunName),
    /// The role is not a valid node name.
    #[error("node name '{role}': {source}")]
    Name {
        /// The role given as node name.
        role: String,
        /// iceoryx2's reason.
        #[source]
        source: SemanticStringError,
    },
    /// The run's namespace is not this user's alone (issue 15, item 2).
    #[error("run '{run}': {source}")]
    Namespace {
        /// Run name.
        run: String,
        /// What is wrong with it.
        #[source]
        source: crate::owner::OwnerError,
    },
    /// iceoryx2 could not create the node.
    #[error("run '{run}': cannot create the node '{role}': {source}")]
    Create {
        /// Run name.
        run: String,
        /// Role.
        role: String,
        /// iceoryx2's error.
        #[source]
        source: NodeCreationFailure,
    },
}

/// Checks a run name: 1–32 characters of `[A-Za-z0-9-]` (no `_`: it ends the
/// shared-memory prefix, so no run's prefix is the start of another's).
pub fn check_run_name(run: &str) -> Result<(), BadRunName> {
    let ok = !run.is_empty()
        && run.len() <= 32
        && run.chars().all(|c| c.is_ascii_alphanumeric() || c == '-');
    if ok {
        Ok(())
    } else {
        Err(BadRunName(run.to_string()))
    }
}

/// Service name of one stream of a run.
pub fn service_name(run: &str, stream: Stream) -> String {
    format!("seat-hil/{run}/{}", stream.as_str())
}

/// The iceoryx2 config of a run: its own root path and shared-memory prefix.
pub fn run_config(run: &str) -> Result<Config, BadRunName> {
    check_run_name(run)?;
    let mut config = Config::default();
    let prefix = shm_prefix(run);
    config.global.prefix =
        FileName::new(prefix.as_bytes()).map_err(|_| BadRunName(run.to_string()))?;
    config.global.set_root_path(
        &Path::new(run_root_path(run).as_bytes()).map_err(|_| BadRunName(run.to_string()))?,
    );
    Ok(config)
}

/// What a run left behind: files in /dev/shm with its prefix and its root path.
pub fn namespace_leftovers(run: &str) -> Vec<std::path::PathBuf> {
    let mut found = Vec::new();
    let prefix = shm_prefix(run);
    if let Ok(rd) = std::fs::read_dir("/dev/shm") {
        for e in rd.flatten() {
            if e.file_name().to_string_lossy().starts_with(&prefix) {
                found.push(e.path());
            }
        }
    }
    let root = std::path::PathBuf::from(run_root_path(run));
    if root.exists() {
        found.push(root);
    }
    found
}

/// Removes a finished run's namespace: the per-prefix management segment iceoryx2 keeps
/// and the run's root folder. Call only when no process of the run is alive (the
/// bridge does, after reaping them). Returns what it removed.
pub fn remove_namespace(run: &str) -> std::io::Result<Vec<std::path::PathBuf>> {
    let root = std::path::PathBuf::from(run_root_path(run));
    // Refuse while a node of the run is registered.
    if let Ok(mut rd) = std::fs::read_dir(root.join("nodes"))
        && rd.next().is_some()
    {
        return Err(std::io::Error::other(format!(
            "run '{run}' still has live nodes under {}",
            root.display()
        )));
    }
    let leftovers = namespace_leftovers(run);
    for p in &leftovers {
        if p.is_dir() {
            std::fs::remove_dir_all(p)?;
        } else {
            std::fs::remove_file(p)?;
        }
    }
    Ok(leftovers)
}

/// Removes a run's namespace once its processes are gone, waiting up to `wait` for live
/// nodes to leave. Nodes of processes that died (SIGKILL) are cleaned first: creating a
/// node in the namespace makes iceoryx2 remove the stale resources of dead ones.
pub fn clean_up_namespace(run: &str, wait: std::time::Duration) -> std::io::Result<()> {
    let start = std::time::Instant::now();
    loop {
        match remove_namespace(run) {
            Ok(_) => return Ok(()),
            Err(e) if start.elapsed() >= wait => return Err(e),
            Err(_) => {
                clean_dead_nodes(run);
                std::thread::sleep(std::time::Duration::from_millis(20));
            }
        }
    }
}

/// A member that gives up (no bridge, no go) removes the namespace it created, when
/// nothing else uses it: no node registered and no service created.
/// Never touches a namespace that fails [`crate::owner::check_namespace`].
pub fn leave_if_unused(run: &str) {
    if crate::owner::check_namespace(run).is_err() {
        return;
    }
    let root = std::path::PathBuf::from(run_root_path(run));
    let empty =
        |p: std::path::PathBuf| std::fs::read_dir(p).map_or(true, |mut rd| rd.next().is_none());
    if empty(root.join("nodes")) && empty(root.join("services")) {
        let _ = remove_namespace(run);
    }
}

/// Removes the namespaces of this user's dead runs (`owner::dead_runs`: the bridge that
/// made one is gone; another account's are never looked at), as a run of the same name
/// would: dead nodes cleaned, nothing removed while a node lives. Returns the runs
/// removed. Called at every bridge start, so a `kill -9` leaves nothing for long.
pub fn sweep_dead_runs() -> Vec<String> {
    crate::owner::dead_runs()
        .into_iter()
        .filter(|(run, _)| check_run_name(run).is_ok())
        .filter(|(run, _)| sweep_namespace(run).is_ok())
        .map(|(run, _)| run)
        .collect()
}

/// Cleans a dead run's namespace for as long as each pass removes something (a dead
/// node's resources): how long it takes depends on what is there, not on how fast the
/// host is. It stops at the first pass that removes nothing (a node that lives: a
/// member started by hand that outlived its bridge), leaving the namespace whole. (A
/// 300 ms bound gave up half-way beside a CPU hog: the dead nodes' resources were gone,
/// their entries and the root folder were not, and the sweep test failed.)
fn sweep_namespace(run: &str) -> std::io::Result<()> {
    let root = std::path::PathBuf::from(run_root_path(run));
    let count = || {
        let nodes = std::fs::read_dir(root.join("nodes")).map_or(0, |rd| rd.count());
        nodes + namespace_leftovers(run).len()
    };
    let mut before = usize::MAX;
    loop {
        let Err(e) = remove_namespace(run) else {
            return Ok(());
        };
        let now = count();
        if now >= before {
            return Err(e);
        }
        before = now;
        clean_dead_nodes(run);
    }
}

/// One cleaning pass: a node created in the namespace makes iceoryx2 remove the stale
/// resources of the run's dead nodes (the node itself leaves when dropped).
fn clean_dead_nodes(run: &str) {
    if let Ok(sweeper) = run_node(run, "sweeper") {
        let _ = sweeper.try_cleanup_dead_nodes();
    }
}

/// Creates the node of one process of a run, in the run's namespace: refused when the
/// namespace is not this user's alone ([`crate::owner::check_namespace`]); the files the
/// node made are owner-only after it ([`crate::owner::seal_shm`]).
pub fn run_node(run: &str, role: &str) -> Result<Node<ipc::Service>, NodeError> {
    let config = run_config(run)?;
    crate::owner::check_namespace(run).map_err(|source| NodeError::Namespace {
        run: run.to_string(),
        source,
    })?;
    let name = NodeName::new(role).map_err(|source| NodeError::Name {
        role: role.to_string(),
        source,
    })?;
    NodeBuilder::new()
        .name(&name)
        .config(&config)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .map_err(|source| NodeError::Create {
            run: run.to_string(),
            role: role.to_string(),
            source,
        })
        .inspect(|_| {
            crate::owner::seal_shm(run);
        })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn random_names_are_valid_and_differ() {
        let a = crate::owner::random_run_name();
        let b = crate::owner::random_run_name();
        assert_ne!(a, b);
        check_run_name(&a).unwrap();
        assert_eq!(a.len(), 17);
    }
}
