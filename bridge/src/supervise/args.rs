//! `bridge run`'s flags: each `[run]` key it can set over `--config`, the members started
//! by hand or on another host, and the hidden fault-injection flags of the tests.

use anyhow::bail;
use seat_protocol::config::{Backend, Mode, RawRunSection, Wake};
use seat_protocol::ports::Role;
use seat_run::inputs::CommonArgs;
use std::path::PathBuf;

/// `bridge run`. A `[run]` flag given overrides the same key of `--config`.
#[derive(Debug, Clone, clap::Args)]
pub struct RunArgs {
    #[command(flatten)]
    /// Shared run flags.
    pub common: CommonArgs,
    /// Real time (wake at each 1 ms deadline) or lockstep (bit-identical to `seat
    /// simulate`) [default: realtime].
    #[arg(long, value_enum)]
    pub mode: Option<Mode>,
    /// How the controller waits for each sensor sample [default: event].
    #[arg(long, value_enum)]
    pub controller_wake: Option<Wake>,
    /// SCHED_FIFO 80 + mlockall + timer slack 1 ns, plant pinned to CPU 0, controller to CPU 1.
    #[arg(long)]
    pub rt: bool,
    /// Output folder.
    #[arg(long)]
    pub out: PathBuf,
    /// The run folder once moved into place, when `out` is its staging folder (the
    /// report names `final_out/run.toml`, never a path that is gone).
    #[arg(skip)]
    pub final_out: Option<PathBuf>,
    /// Run name (namespace); default `r` + 16 random hex digits (not guessable).
    /// Processes started by hand join with `--run`.
    #[arg(long)]
    pub run: Option<String>,
    /// Roles started by hand that the bridge attaches to instead of starting
    /// (comma list of plant, controller, excitation).
    #[arg(long, value_delimiter = ',')]
    pub attach: Vec<String>,
    /// Ticks without a fresh command before the plant makes the valves safe [default: 5].
    #[arg(long, allow_hyphen_values = true)]
    pub watchdog_ticks: Option<u32>,
    /// Spin tail before each deadline of the plant and the controller, µs [default: 30].
    #[arg(long, allow_hyphen_values = true)]
    pub spin_us: Option<u64>,
    /// How long to wait for the processes to connect, s [default: 20].
    #[arg(long, allow_negative_numbers = true)]
    pub connect_timeout_s: Option<f64>,
    /// The plant's backend when the bridge starts it: sim (bit-identical to `seat
    /// simulate`), sim-daq (the simulated seat behind the DAQ boundary), replay (recorded
    /// rig data, [daq.replay] path in --config), comedi (a real card) [default: sim].
    #[arg(long, value_enum)]
    pub plant_backend: Option<Backend>,
    /// Restart the controller if it dies (fault recovery).
    #[arg(long)]
    pub restart_controller: bool,
    /// At most this many controller restarts per run [default: 10].
    #[arg(long, allow_hyphen_values = true)]
    pub max_controller_restarts: Option<u32>,
    /// No live progress line.
    #[arg(long)]
    pub quiet: bool,
    /// End the run when the floor input has been missing for this many consecutive
    /// ticks [default: 1000].
    #[arg(long, allow_hyphen_values = true)]
    pub underrun_limit_ticks: Option<u64>,
    /// Run the host probe (the host's floor on the plant's 1 ms grid) [default: on].
    #[arg(long, value_enum)]
    pub host_probe: Option<OnOff>,
    /// With --rt: pin the plant and the controller (and the probe) to their CPUs
    /// [default: on].
    #[arg(long, value_enum)]
    pub pin: Option<OnOff>,
    /// Any safe-state tick makes the run degraded (exit 4), also those the host's stalls
    /// caused (default: only the rig's own; `[run] strict_safe_state`).
    #[arg(long)]
    pub strict_safe_state: bool,
    /// Lockstep no faster than this many times real time, 0.01–1000 (`[run]
    /// lockstep_pace`; default: as fast as the machine allows). The samples are the same
    /// at any pace; a paced run can be watched and tuned live.
    #[arg(long, allow_negative_numbers = true)]
    pub pace: Option<f64>,
    /// Fault injection (tests): the excitation stops publishing after this tick.
    #[arg(long, hide = true)]
    pub inject_excitation_stall_after: Option<u64>,
    /// Fault injection (tests, issue 24): a thread of the bridge pinned to CPU spins
    /// from tick START for TICKS ticks, `CPU@START+TICKS`.
    #[arg(long, hide = true, value_parser = crate::busy::BusyThread::parse)]
    pub inject_busy_thread: Option<crate::busy::BusyThread>,
    /// The live view in this terminal (as `bridge watch`); the progress line is off.
    #[arg(long)]
    pub tui: bool,
    /// Replace a non-empty --out (moved aside, removed once the new run is in place).
    #[arg(long)]
    pub force: bool,
    /// Also write samples.parquet (needs a build with `--features parquet`) [default: on
    /// when built with it].
    #[arg(long, value_enum)]
    pub parquet: Option<OnOff>,
    /// Members on another host, reached through `seat-tunnel` (attached, no pidfd; their
    /// death is seen by the watchdog): `controller` or `controller=VIA` (VIA: what the
    /// run header says carries it) [default: none].
    #[arg(long, value_delimiter = ',')]
    pub remote: Vec<String>,
}

/// A setting that is on or off (`--host-probe on|off`, `--pin on|off`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum OnOff {
    /// On.
    On,
    /// Off.
    Off,
}

impl OnOff {
    pub(super) fn is_on(self) -> bool {
        self == OnOff::On
    }
}

impl RunArgs {
    /// The `[run]` keys these flags set (a bool flag only when given).
    pub(super) fn raw_run(&self) -> RawRunSection {
        RawRunSection {
            mode: self.mode,
            controller_wake: self.controller_wake,
            rt: self.rt.then_some(true),
            watchdog_ticks: self.watchdog_ticks,
            spin_us: self.spin_us,
            connect_timeout_s: self.connect_timeout_s,
            plant_backend: self.plant_backend,
            restart_controller: self.restart_controller.then_some(true),
            max_controller_restarts: self.max_controller_restarts,
            underrun_limit_ticks: self.underrun_limit_ticks,
            host_probe: self.host_probe.map(OnOff::is_on),
            pin: self.pin.map(OnOff::is_on),
            strict_safe_state: self.strict_safe_state.then_some(true),
            lockstep_pace: self.pace,
            ..RawRunSection::default()
        }
    }

    /// The roles to attach to (started by hand or remote) and the remote members.
    pub(super) fn members(&self) -> anyhow::Result<(Vec<Role>, Vec<crate::remote::RemoteMember>)> {
        let remote = crate::remote::parse(&self.remote)?;
        let mut attach = self.attach()?;
        attach.extend(remote.iter().map(|m| m.role));
        Ok((attach, remote))
    }

    fn attach(&self) -> anyhow::Result<Vec<Role>> {
        self.attach
            .iter()
            .map(|r| match Role::from_name(r) {
                Some(role) => Ok(role),
                None => bail!("--attach {r}: allowed: plant, controller, excitation"),
            })
            .collect()
    }
}
