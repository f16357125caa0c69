//! The causes of a late tick and their counts (report.json's `*_by_cause`).

use schemars::JsonSchema;
use serde::Serialize;

/// Who made a tick late (see the parent module's docs for the rules).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum Cause {
    /// The member was late without waiting for a CPU while the host probe was late in
    /// the same tick: the machine woke both late (timer, interrupt latency).
    Host,
    /// The plant was late and the kernel shows no reason (not waiting for a CPU, its step
    /// short, no steal, the probe on time): it was stopped or did not wake in time.
    Plant,
    /// The controller woke or answered late for no reason the kernel shows, or never
    /// answered.
    Controller,
    /// Both ends on time and the command still late: the loop itself.
    Loop,
    /// The data needed to tell was not recorded.
    Unattributed,
    /// A remote controller's command late or missing while it was on time itself: the
    /// link between the hosts (cut, slow, or the remote side gone).
    Link,
    /// The hypervisor ran something else on the member's vCPU (steal on that CPU).
    HostSteal,
    /// The member waited for its CPU while a process that is not the rig's held it.
    HostOtherProcess,
    /// The member waited for its CPU while another of the rig's processes or threads
    /// held it, or one the scan could not name while the probe was on time.
    RigContention,
    /// The plant's own step (its compute) took most of the delay.
    PlantCompute,
    /// The control law's own compute took most of the delay.
    ControllerCompute,
    /// A remote controller's command missing while its process was dead: its host's
    /// tunnel saw its node die (`seat_protocol::member_state`), from its last answer
    /// to its restart's first.
    RemoteMemberDied,
}

/// Every cause, in report order.
pub const CAUSES: [Cause; 12] = [
    Cause::Host,
    Cause::HostSteal,
    Cause::HostOtherProcess,
    Cause::RigContention,
    Cause::Plant,
    Cause::PlantCompute,
    Cause::Controller,
    Cause::ControllerCompute,
    Cause::Loop,
    Cause::Link,
    Cause::RemoteMemberDied,
    Cause::Unattributed,
];

impl Cause {
    /// True for the causes that are the rig's own.
    pub fn is_rig(self) -> bool {
        matches!(
            self,
            Cause::Plant
                | Cause::Controller
                | Cause::Loop
                | Cause::Link
                | Cause::RemoteMemberDied
                | Cause::RigContention
                | Cause::PlantCompute
                | Cause::ControllerCompute
        )
    }

    /// True for the causes that are the machine's (the host, its hypervisor, its other
    /// processes).
    pub fn is_machine(self) -> bool {
        matches!(
            self,
            Cause::Host | Cause::HostSteal | Cause::HostOtherProcess
        )
    }

    /// The JSON key and misses.csv word: "host", "host_steal", ….
    pub fn as_str(self) -> &'static str {
        match self {
            Cause::Host => "host",
            Cause::Plant => "plant",
            Cause::Controller => "controller",
            Cause::Loop => "loop",
            Cause::Unattributed => "unattributed",
            Cause::Link => "link",
            Cause::HostSteal => "host_steal",
            Cause::HostOtherProcess => "host_other_process",
            Cause::RigContention => "rig_contention",
            Cause::PlantCompute => "plant_compute",
            Cause::ControllerCompute => "controller_compute",
            Cause::RemoteMemberDied => "remote_member_died",
        }
    }

    /// What it means, in a user's words (report.md).
    pub fn words(self) -> &'static str {
        match self {
            Cause::Host => {
                "the machine waking the loop late: its CPU ran no timer in time for anyone \
                 (a vCPU the hypervisor did not run, interrupt work)"
            }
            Cause::HostSteal => "the hypervisor taking the vCPU (steal)",
            Cause::HostOtherProcess => "another process of the machine holding the CPU",
            Cause::RigContention => "another of the rig's threads holding the CPU",
            Cause::Plant => {
                "the plant not running while its CPU was free (its CPU's witness on time: \
                 stopped?)"
            }
            Cause::PlantCompute => "the plant's own step taking long",
            Cause::Controller => {
                "the controller waking or answering late while its CPU was free, or not at all"
            }
            Cause::ControllerCompute => "the control law's own compute taking long",
            Cause::Loop => "the loop itself (both ends on time, the command still late)",
            Cause::Link => "the link to the remote controller (cut, slow, or the far side gone)",
            Cause::RemoteMemberDied => {
                "the remote controller's process dead (its host's tunnel saw it die), until \
                 its restart answered"
            }
            Cause::Unattributed => "not attributable (the tick it depends on was not recorded)",
        }
    }
}

/// Counts per cause; serialises every cause's key (`link` and `remote_member_died` only
/// when nonzero).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, JsonSchema)]
pub struct ByCause {
    /// The machine's: timer or interrupt latency.
    pub host: u64,
    /// The machine's: steal.
    pub host_steal: u64,
    /// The machine's: another process held the CPU.
    pub host_other_process: u64,
    /// The rig's: another rig thread held the CPU.
    pub rig_contention: u64,
    /// The rig's: the plant, no kernel-visible reason.
    pub plant: u64,
    /// The rig's: the plant's step.
    pub plant_compute: u64,
    /// The rig's: the controller.
    pub controller: u64,
    /// The rig's: the control law's compute.
    pub controller_compute: u64,
    /// The rig's: the loop.
    #[serde(rename = "loop")]
    pub loop_: u64,
    /// Not attributable.
    pub unattributed: u64,
    /// The link's (remote controller only; absent from the JSON when 0).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub link: u64,
    /// The rig's: a remote controller's process dead (absent from the JSON when 0).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub remote_member_died: u64,
}

fn is_zero(n: &u64) -> bool {
    *n == 0
}

impl ByCause {
    fn slot(&mut self, c: Cause) -> &mut u64 {
        match c {
            Cause::Host => &mut self.host,
            Cause::HostSteal => &mut self.host_steal,
            Cause::HostOtherProcess => &mut self.host_other_process,
            Cause::RigContention => &mut self.rig_contention,
            Cause::Plant => &mut self.plant,
            Cause::PlantCompute => &mut self.plant_compute,
            Cause::Controller => &mut self.controller,
            Cause::ControllerCompute => &mut self.controller_compute,
            Cause::Loop => &mut self.loop_,
            Cause::Unattributed => &mut self.unattributed,
            Cause::Link => &mut self.link,
            Cause::RemoteMemberDied => &mut self.remote_member_died,
        }
    }

    /// Adds `n` to cause `c`.
    pub fn add(&mut self, c: Cause, n: u64) {
        *self.slot(c) += n;
    }

    /// The count of cause `c`.
    pub fn get(&self, c: Cause) -> u64 {
        let mut copy = *self;
        *copy.slot(c)
    }

    /// All causes together.
    pub fn total(&self) -> u64 {
        CAUSES.iter().map(|&c| self.get(c)).sum()
    }

    /// The rig's own share ([`Cause::is_rig`]).
    pub fn rig(&self) -> u64 {
        CAUSES
            .iter()
            .filter(|c| c.is_rig())
            .map(|&c| self.get(c))
            .sum()
    }

    /// The machine's share ([`Cause::is_machine`]).
    pub fn machine(&self) -> u64 {
        CAUSES
            .iter()
            .filter(|c| c.is_machine())
            .map(|&c| self.get(c))
            .sum()
    }
}
