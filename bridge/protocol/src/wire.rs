//! Payload types (DESIGN.md, "Wire"). Units are in the field names.

use iceoryx2::prelude::*;

/// Version of the wire protocol; part of every payload's type name.
/// 6: `Telemetry::on_cpu_us` and `CommandSample::on_cpu_us` in what was padding (issue 24).
pub const PROTOCOL_VERSION: u32 = 6;

/// Status flag: the plant holds the valves in the safe state (both closed).
pub const STATUS_SAFE_STATE: u32 = 1 << 0;
/// Status flag: the command for this tick had not arrived by the deadline.
pub const STATUS_DEADLINE_MISS: u32 = 1 << 1;
/// Status flag: the command in use is older than the actuation budget.
pub const STATUS_BUDGET_VIOLATION: u32 = 1 << 2;
/// Status flag: the floor sample for this tick had not arrived; the last one was held.
pub const STATUS_FLOOR_UNDERRUN: u32 = 1 << 3;
/// Status flag: the plant state left its physical range; integration stopped.
pub const STATUS_NUMERIC_FAULT: u32 = 1 << 4;
/// Status flag: the last sample of the run.
pub const STATUS_LAST: u32 = 1 << 5;
/// Status flag: the command due for the step into this tick was refused (not finite or
/// outside [u_min, u_max], Eq 11); the valves were held closed for the step.
pub const STATUS_COMMAND_REFUSED: u32 = 1 << 6;
/// Status flag: since the previous tick the plant refused commands from a publisher that
/// is not the run's controller ([`RunControl::controller_pid`]).
pub const STATUS_FOREIGN_COMMAND: u32 = 1 << 7;
/// Status flag: since the previous tick the plant refused floor samples from a publisher
/// that is not the run's excitation ([`RunControl::excitation_pid`]): not applied.
pub const STATUS_FOREIGN_FLOOR: u32 = 1 << 8;
/// Status flag (on a command): since its previous command the controller refused sensor
/// samples from a publisher that is not the run's plant ([`sensors_rightful`]): not
/// answered.
pub const STATUS_FOREIGN_SENSORS: u32 = 1 << 9;

/// excitation → plant, bridge: the floor (cabin platform) motion of one tick.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("seat-hil/FloorSample/v1")]
#[repr(C)]
pub struct FloorSample {
    /// Tick index k.
    pub seq: u64,
    /// Scheduled time t_k, CLOCK_MONOTONIC ns (0 in lockstep).
    pub scheduled_ns: u64,
    /// When it was published, CLOCK_MONOTONIC ns.
    pub publish_ns: u64,
    /// Floor acceleration, m/s² (also the shaker demand on a rig).
    pub floor_acc_m_s2: f64,
    /// Floor velocity, m/s (integral of the acceleration, for the shaker).
    pub floor_vel_m_s: f64,
    /// Floor displacement, m.
    pub floor_disp_m: f64,
    /// Status flags (`STATUS_*`); `STATUS_LAST` on the final sample.
    pub flags: u32,
    /// [`PROTOCOL_VERSION`] of the sender.
    pub protocol_version: u32,
}

/// plant → controller, bridge: what the seat's sensors read at tick k (y_k = h(s_k)).
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("seat-hil/SensorSample/v1")]
#[repr(C)]
pub struct SensorSample {
    /// Tick index k.
    pub seq: u64,
    /// Scheduled time t_k, CLOCK_MONOTONIC ns (0 in lockstep).
    pub scheduled_ns: u64,
    /// When it was published, CLOCK_MONOTONIC ns.
    pub publish_ns: u64,
    /// Acceleration of the suspended mass, m/s².
    pub seat_acc_m_s2: f64,
    /// Relative velocity of the suspension ẋ − ẋ_s, m/s.
    pub rel_vel_m_s: f64,
    /// Relative displacement of the suspension x − x_s, m (set height 0.135 m).
    pub rel_disp_m: f64,
    /// Air-spring pressure, Pa (absolute).
    pub p_as_pa: f64,
    /// Floor acceleration used for this tick, m/s².
    pub floor_acc_m_s2: f64,
    /// Status flags (`STATUS_*`).
    pub flags: u32,
    /// [`PROTOCOL_VERSION`] of the sender.
    pub protocol_version: u32,
}

/// controller → plant, bridge: the valve command u_k = g(y_k) answering sensors k.
/// v2 (protocol 5): the controller's scheduling stamp ([`crate::sched`], issue 24).
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("seat-hil/CommandSample/v2")]
#[repr(C)]
pub struct CommandSample {
    /// The sensor tick this command answers.
    pub seq: u64,
    /// Echo of the sensor sample's publish time, ns.
    pub sensor_publish_ns: u64,
    /// When the controller had the sensor sample in hand, ns.
    pub receive_ns: u64,
    /// When the controller woke for this tick, ns.
    pub wake_ns: u64,
    /// When the command was published, ns.
    pub publish_ns: u64,
    /// Time spent in the control law, ns.
    pub compute_ns: u64,
    /// The controller thread's cumulative run-delay just before the publish, ns
    /// ([`crate::sched::Stamp`]; 0: unknown).
    pub run_delay_ns: u64,
    /// Overall control voltage u (Eq 10), V.
    pub u_v: f64,
    /// Inflating-valve voltage u_I (Eq 11), V.
    pub u_i_v: f64,
    /// Exhausting-valve voltage u_E (Eq 11), V.
    pub u_e_v: f64,
    /// Status flags.
    pub flags: u32,
    /// [`PROTOCOL_VERSION`] of the sender.
    pub protocol_version: u32,
    /// The CPU the controller published from ([`crate::sched::CPU_UNKNOWN`]: unknown).
    pub cpu: u32,
    /// The controller thread's cumulative time on a CPU at the same stamp, µs modulo 2³²
    /// ([`crate::sched::on_cpu_wire_us`]; meaningful when `run_delay_ns` is not 0;
    /// protocol 6, padding before).
    pub on_cpu_us: u32,
}

/// plant → bridge: the full plant state of one tick, for the recording.
/// v2 (protocol 5): the plant's scheduling stamp ([`crate::sched`], issue 24).
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("seat-hil/Telemetry/v2")]
#[repr(C)]
pub struct Telemetry {
    /// Tick index k.
    pub seq: u64,
    /// Scheduled time t_k, ns (0 in lockstep).
    pub scheduled_ns: u64,
    /// When the plant woke for this tick, ns.
    pub wake_ns: u64,
    /// When the sensors of this tick were published, ns.
    pub publish_ns: u64,
    /// Compute time of the plant step, ns.
    pub step_ns: u64,
    /// Arrival time of the command that answered the previous tick (0 if none), ns.
    pub command_arrival_ns: u64,
    /// Seq of the command applied over the step into this tick (−1: none yet).
    pub command_seq_applied: i64,
    /// The plant thread's cumulative run-delay after it published y_k, ns
    /// ([`crate::sched::Stamp`]; 0: unknown).
    pub run_delay_ns: u64,
    /// Floor acceleration at tick k, m/s².
    pub floor_acc_m_s2: f64,
    /// Suspended-mass acceleration, m/s².
    pub seat_acc_m_s2: f64,
    /// Relative displacement x − x_s, m.
    pub rel_disp_m: f64,
    /// Relative velocity, m/s.
    pub rel_vel_m_s: f64,
    /// Air-spring pressure, Pa.
    pub p_as_pa: f64,
    /// Air-spring temperature (Eq 4), K.
    pub t_as_k: f64,
    /// Air mass in the spring, kg.
    pub m_air_kg: f64,
    /// Air-spring volume (Eq 3), m³.
    pub v_as_m3: f64,
    /// Inflating-valve conductance C_I (Eq 9), m³/(s·Pa).
    pub c_i_m3_s_pa: f64,
    /// Exhausting-valve conductance C_E (Eq 9), m³/(s·Pa).
    pub c_e_m3_s_pa: f64,
    /// Inflow mass rate ṁ_I, kg/s.
    pub mdot_i_kg_s: f64,
    /// Outflow mass rate ṁ_E, kg/s.
    pub mdot_e_kg_s: f64,
    /// Cumulative inflow since the start, kg.
    pub m_in_total_kg: f64,
    /// Cumulative outflow since the start, kg.
    pub m_out_total_kg: f64,
    /// Air-spring force on the mass, N.
    pub f_as_n: f64,
    /// Damper force, N.
    pub f_d_n: f64,
    /// Friction force, N.
    pub f_ff_n: f64,
    /// End-stop buffer force, N.
    pub f_b_n: f64,
    /// The valve command applied over the step into this tick: u, V.
    pub u_v: f64,
    /// u_I applied, V.
    pub u_i_v: f64,
    /// u_E applied, V.
    pub u_e_v: f64,
    /// Status flags (`STATUS_*`).
    pub flags: u32,
    /// [`PROTOCOL_VERSION`] of the sender.
    pub protocol_version: u32,
    /// The CPU the plant published y_k from ([`crate::sched::CPU_UNKNOWN`]: unknown).
    pub cpu: u32,
    /// The plant thread's cumulative time on a CPU at the same stamp, µs modulo 2³²
    /// ([`crate::sched::on_cpu_wire_us`]; meaningful when `run_delay_ns` is not 0;
    /// protocol 6, padding before).
    pub on_cpu_us: u32,
}

/// [`RunControl::controller_pid`] of a run whose controller is remote (issue 13): the
/// sole publisher of the command service (the local tunnel) is the rightful one.
pub const REMOTE_CONTROLLER_PID: u32 = u32::MAX;

/// Whether a sample published by process `pid` comes from the run's member `rightful`
/// (its pid from [`RunControl`]: `controller_pid` for commands and law events,
/// `excitation_pid` for the floor, `plant_pid` for telemetry; [`REMOTE_CONTROLLER_PID`]:
/// the member is remote, its tunnel the one publisher; 0: none, nothing is accepted).
/// The one rule for the plant and the bridge's recorder.
pub fn is_rightful_publisher(rightful: u32, pid: Option<u32>) -> bool {
    rightful == REMOTE_CONTROLLER_PID || (rightful != 0 && pid == Some(rightful))
}

/// The rightful publisher of the sensors stream as the controller sees it: the run's
/// plant (`plant_pid`); where the sensors cross hosts — the controller or the plant is
/// remote ([`REMOTE_CONTROLLER_PID`]) — this host's tunnel relays them, whose pid no
/// member knows, so its relay publisher is accepted as the floor's and the commands' are.
pub fn sensors_rightful(c: &RunControl) -> u32 {
    if c.controller_pid == REMOTE_CONTROLLER_PID || c.plant_pid == REMOTE_CONTROLLER_PID {
        REMOTE_CONTROLLER_PID
    } else {
        c.plant_pid
    }
}

/// Phase of a run, carried by [`RunControl`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum RunPhase {
    /// Processes connect and wait.
    Connect = 0,
    /// Go: run from `t0_ns`.
    Run = 1,
    /// Stop now and exit cleanly.
    Stop = 2,
}

/// bridge → all: run control (start time, stop, who the run's members are).
/// v2 (protocol 3): `controller_pid` replaces a reserved field; v3 (protocol 4):
/// `excitation_pid` and `plant_pid` (issue 21: one rightful publisher per stream),
/// `faults_done` (issue 20: fault injection in loop time); `noted_stray_pid` replaces the
/// padding (the layout is v3's).
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("seat-hil/RunControl/v3")]
#[repr(C)]
pub struct RunControl {
    /// [`RunPhase`] as u32.
    pub phase: u32,
    /// [`PROTOCOL_VERSION`] of the sender.
    pub protocol_version: u32,
    /// t_0 of the run, CLOCK_MONOTONIC ns (real-time mode; 0 in lockstep).
    pub t0_ns: u64,
    /// Number of ticks after tick 0.
    pub n_ticks: u64,
    /// Highest tick the bridge has recorded (−1: none); lockstep flow control.
    pub recorded_seq: i64,
    /// [`RunMode`] as u32.
    pub mode: u32,
    /// Process id of the run's controller: the plant applies (and the bridge records)
    /// only commands whose publisher belongs to this process; 0: none (every command is
    /// refused — the controller was lost and not replaced); [`REMOTE_CONTROLLER_PID`]:
    /// the controller is on another host and its commands come through this host's
    /// tunnel, whose pid the bridge does not know — the one publisher the command service
    /// admits is then the rightful one.
    pub controller_pid: u32,
    /// Process id of the run's excitation: the plant applies (and the bridge counts as
    /// the run's) only floor samples of this process; 0 and [`REMOTE_CONTROLLER_PID`] as
    /// for `controller_pid`.
    pub excitation_pid: u32,
    /// Process id of the run's plant: the bridge records only its telemetry.
    pub plant_pid: u32,
    /// Fault injection: how many of the plan's actions the bridge has done
    /// (`seat_protocol::fault`); in lockstep the plant holds before y_b until every
    /// action at a boundary ≤ b is done.
    pub faults_done: u32,
    /// The pid of the newest process whose hello, for a role the bridge did not start it
    /// in, the bridge has noted as a warning of the report (0: none). A refused member
    /// (a second `excitation --run NAME`) waits until it sees its own pid here before it
    /// leaves, so its refusal is in the report however slow the machine is (issue 21).
    pub noted_stray_pid: u32,
}

/// How the processes keep time.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum RunMode {
    /// The plant waits for u_{k−1−d} before step k; as fast as the machine allows.
    Lockstep = 0,
    /// The plant wakes at each t_k and uses the newest command it holds.
    Realtime = 1,
}

impl RunMode {
    /// From the wire value.
    pub fn from_u32(v: u32) -> Option<RunMode> {
        match v {
            0 => Some(RunMode::Lockstep),
            1 => Some(RunMode::Realtime),
            _ => None,
        }
    }
}

/// Bytes of [`Hello::backend`].
pub const HELLO_BACKEND_LEN: usize = 16;
/// Bytes of [`Hello::device`].
pub const HELLO_DEVICE_LEN: usize = 96;
/// Bytes of [`Hello::config_path`].
pub const HELLO_PATH_LEN: usize = 160;
/// Bytes of [`Hello::version`].
pub const HELLO_VERSION_LEN: usize = 32;

/// any process → bridge: "I am here" with what I am (v2: adds what the member runs —
/// backend, device, the config file it loaded and its hash, its version). The strings are
/// UTF-8, NUL-padded fixed byte arrays; a longer one is cut at a character boundary and
/// ends in `...` (see [`put_text`]).
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("seat-hil/Hello/v2")]
#[repr(C)]
pub struct Hello {
    /// Role: 0 plant, 1 controller, 2 excitation.
    pub role: u32,
    /// [`PROTOCOL_VERSION`] of the sender.
    pub protocol_version: u32,
    /// Process id.
    pub pid: u32,
    /// Real-time settings that took effect (`process::RT_*` bits).
    pub rt_applied: u32,
    /// Sizes of the payload types as the sender sees them: floor, sensors, command, telemetry.
    pub layout: [u32; 4],
    /// FNV-1a 64 of the bytes of the config file the member loaded (0: none, defaults).
    pub config_hash: u64,
    /// What produces the member's output: the plant's backend (`sim`, `sim-daq`,
    /// `replay`, `comedi`), the controller's `[run] control` (`active`, `passive`), the
    /// excitation's signal.
    pub backend: [u8; HELLO_BACKEND_LEN],
    /// The device behind it: the card (`/dev/comedi0`), the replay file, `simulated`;
    /// `-` for members without one.
    pub device: [u8; HELLO_DEVICE_LEN],
    /// The config file the member loaded, as it was given (empty: none, defaults).
    pub config_path: [u8; HELLO_PATH_LEN],
    /// The member binary's package version.
    pub version: [u8; HELLO_VERSION_LEN],
}

impl Default for Hello {
    fn default() -> Self {
        Hello {
            role: 0,
            protocol_version: 0,
            pid: 0,
            rt_applied: 0,
            layout: [0; 4],
            config_hash: 0,
            backend: [0; HELLO_BACKEND_LEN],
            device: [0; HELLO_DEVICE_LEN],
            config_path: [0; HELLO_PATH_LEN],
            version: [0; HELLO_VERSION_LEN],
        }
    }
}

/// `s` as a NUL-padded fixed byte array; longer than `N` bytes: cut at a character
/// boundary to at most `N − 3` bytes and ended with `...`.
pub fn put_text<const N: usize>(s: &str) -> [u8; N] {
    let mut out = [0u8; N];
    if s.len() <= N {
        out[..s.len()].copy_from_slice(s.as_bytes());
        return out;
    }
    let mut cut = N.saturating_sub(3);
    while !s.is_char_boundary(cut) {
        cut -= 1;
    }
    out[..cut].copy_from_slice(&s.as_bytes()[..cut]);
    out[cut..cut + 3.min(N)].copy_from_slice(&b"..."[..3.min(N)]);
    out
}

/// The text of a [`put_text`] array (up to the first NUL; invalid UTF-8 replaced).
pub fn get_text(b: &[u8]) -> String {
    let end = b.iter().position(|&c| c == 0).unwrap_or(b.len());
    String::from_utf8_lossy(&b[..end]).into_owned()
}

/// FNV-1a 64 (offset basis 0xcbf29ce484222325, prime 0x100000001b3) of `bytes`: the
/// hash a member announces of the config file it loaded.
pub fn fnv1a64(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, &b| {
        (h ^ b as u64).wrapping_mul(0x0000_0100_0000_01b3)
    })
}

/// A config hash as it is written in reports: `fnv1a64:` and 16 hex digits.
pub fn hash_text(h: u64) -> String {
    format!("fnv1a64:{h:016x}")
}

/// The payload sizes this build uses, for [`Hello::layout`].
pub fn layout_signature() -> [u32; 4] {
    [
        size_of::<FloorSample>() as u32,
        size_of::<SensorSample>() as u32,
        size_of::<CommandSample>() as u32,
        size_of::<Telemetry>() as u32,
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn text_fits_or_is_cut_with_a_marker() {
        let a: [u8; 8] = put_text("sim-daq");
        assert_eq!(get_text(&a), "sim-daq");
        let b: [u8; 8] = put_text("/dev/comedi10");
        assert_eq!(get_text(&b), "/dev/...");
        // A cut never splits a character: "µ" is 2 bytes, 5 bytes are left before the marker.
        let c: [u8; 8] = put_text("abcdµµµ");
        assert_eq!(get_text(&c), "abcd...");
    }

    #[test]
    fn fnv1a64_matches_the_published_vectors() {
        assert_eq!(fnv1a64(b""), 0xcbf2_9ce4_8422_2325);
        assert_eq!(fnv1a64(b"a"), 0xaf63_dc4c_8601_ec8c);
        assert_eq!(fnv1a64(b"foobar"), 0x8594_4171_f739_67e8);
    }
}
