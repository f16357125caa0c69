//! Payload types (DESIGN.md, "Wire"). Units are in the field names.

use iceoryx2::prelude::*;

/// Version of the wire protocol; part of every payload's type name.
pub const PROTOCOL_VERSION: u32 = 1;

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

/// Which backend produces the plant's samples (run header field).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum BackendKind {
    /// The simulated seat of the paper.
    Sim = 0,
    /// Replay of recorded rig data.
    Replay = 1,
    /// A real DAQ card.
    Daq = 2,
}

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
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("seat-hil/CommandSample/v1")]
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
}

/// plant → bridge: the full plant state of one tick, for the recording.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("seat-hil/Telemetry/v1")]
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

/// bridge → all: run control (start time, stop).
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("seat-hil/RunControl/v1")]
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
    /// Reserved, 0.
    pub reserved: u32,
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

/// any process → bridge: "I am here" with what I am.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("seat-hil/Hello/v1")]
#[repr(C)]
pub struct Hello {
    /// Role: 0 plant, 1 controller, 2 excitation.
    pub role: u32,
    /// [`PROTOCOL_VERSION`] of the sender.
    pub protocol_version: u32,
    /// Process id.
    pub pid: u32,
    /// [`BackendKind`] (plant only).
    pub backend: u32,
    /// Sizes of the payload types as the sender sees them: floor, sensors, command, telemetry.
    pub layout: [u32; 4],
    /// Real-time settings that took effect (`process::RT_*` bits).
    pub rt_applied: u32,
    /// Reserved, 0.
    pub reserved: u32,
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
