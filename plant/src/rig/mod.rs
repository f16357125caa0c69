//! The plant process loop, one for every backend (issue 9, item 2): the simulated seat
//! ([`SimSeat`]) and the DAQ-backed plants ([`crate::daq::DaqPlant`]) sit behind
//! [`PlantIo`], and [`run_plant`] drives either through the same per-tick sequence with
//! the one [`TickPolicy`]. Lockstep and real time differ only in how the loop waits.
//!
//! ```text
//! tick k:  wait   real time: until t_k (sleep, then spin the tail); lockstep: floor_k
//!                 in hand and the bridge's recording within the window
//!          read   y_k = io.read(k, floor_k)   (the simulated seat steps into t_k here)
//!          publish y_k (sensors + event), then tick k's telemetry (the command that
//!                 acted over [t_{k−1}, t_k] and its flags)
//!          wait   real time: for u_k until t_{k+1} − tail − 20 µs; lockstep: for the
//!                 command due for Step::after_daq_read(k) (u_{k−d})
//!          choose TickPolicy::choose(Step::after_daq_read(k))
//!          write  io.write(k, input, floor_{k+1}) — held over [t_k, t_{k+1}]
//! ```
//!
//! Telemetry of tick k carries scheduled_ns (t_k; 0 in lockstep), wake_ns, publish_ns,
//! step_ns (the time in `io.read`), command_arrival_ns (when u_{k−1} was in hand), and
//! the loop thread's run-delay and CPU right after y_k was published
//! ([`seat_protocol::sched`], one `pread` per tick).

mod io;
mod ports;

pub use io::{PlantIo, Reading, SimSeat};
pub use ports::{COMMAND_BUFFER, Ports};

use crate::daq::DaqError;
use crate::seat::Sensors;
use crate::tick::{Choice, CommandLimits, FloorRing, Step, TickPolicy, TickRules};
use seat_protocol::ports::{DrainError, OpenError, PublishError, publish};
use seat_protocol::process::Member;
use seat_protocol::*;
use std::time::Duration;

/// Everything the loop needs besides the ports, the plant and the go.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LoopSettings {
    /// Lockstep or real time.
    pub mode: RunMode,
    /// Extra transport delay d, ticks.
    pub delay_ticks: u32,
    /// Ticks without a fresh command before the safe state.
    pub watchdog_ticks: u32,
    /// The largest command age that is not a budget violation, ticks.
    pub budget_ticks: u32,
    /// Spin tail before each deadline, µs.
    pub spin_us: u64,
    /// After publishing, spin this long for the command before blocking, µs.
    pub wait_spin_us: u64,
    /// The commands the valves accept (the run's `[controller]` u_min / u_max, Eq 11).
    pub limits: CommandLimits,
    /// The run's injected faults; in lockstep the loop holds at their boundaries and
    /// steps on without the controller while it is absent (`seat_protocol::fault`).
    pub faults: seat_protocol::fault::LoopFaults,
}

impl LoopSettings {
    /// The tick policy's rules.
    pub fn rules(&self) -> TickRules {
        TickRules {
            delay_ticks: self.delay_ticks,
            watchdog_ticks: self.watchdog_ticks,
            budget_ticks: self.budget_ticks,
        }
    }
}

/// Why the loop stopped with an error.
#[derive(Debug, thiserror::Error)]
pub enum RigError {
    /// A service of the run could not be opened.
    #[error(transparent)]
    Open(#[from] OpenError),
    /// A port on an opened service could not be created (iceoryx2's error, as text:
    /// its builder errors have no common type).
    #[error("{what}: {message}")]
    PortCreate {
        /// Which port.
        what: &'static str,
        /// iceoryx2's error.
        message: String,
    },
    /// A sample could not be published.
    #[error(transparent)]
    Publish(#[from] PublishError),
    /// Samples could not be received.
    #[error(transparent)]
    Drain(#[from] DrainError),
    /// The DAQ plant failed (at a tick, or in activate/deactivate).
    #[error("{}{source}", tick.map(|t| format!("tick {t}: ")).unwrap_or_default())]
    Daq {
        /// The tick, if any.
        tick: Option<u64>,
        /// The backend's error.
        source: DaqError,
    },
    /// Recorded data ended (replay); the loop ends normally.
    #[error("end of the recorded data at tick {tick}")]
    EndOfData {
        /// The tick that could not be read.
        tick: u64,
    },
    /// A real-time-only plant asked to run in lockstep.
    #[error("--backend {backend}: runs in real time only (bridge run --mode realtime)")]
    LockstepRefused {
        /// The backend's name.
        backend: String,
    },
}

/// The loop's state between ticks.
struct Tick {
    policy: TickPolicy,
    floors: FloorRing,
    last_floor: f64,
    /// The choice for the step into the current tick (made at the previous tick).
    applied: Choice,
    /// Foreign commands already flagged in a telemetry sample.
    foreign_flagged: u64,
    foreign_floor_flagged: u64,
    /// Refusals printed so far (the first few are).
    refusals_printed: u64,
    /// The loop thread's schedstat, stamped into every telemetry (issue 24).
    sched: seat_protocol::sched::SchedStamp,
}

/// The plant's exit code at the end of the recorded data (replay): the run is degraded
/// (shorter than asked), not failed — the bridge's table, code 4.
pub const EXIT_END_OF_DATA: i32 = 4;
/// The plant's exit code after a numerical fault.
pub const EXIT_NUMERIC_FAULT: i32 = 3;

/// Runs ticks 0..=N of the go `go` (tick 0 at `go.t0_ns`); returns the exit code
/// (0, [`EXIT_NUMERIC_FAULT`] after a numerical fault, [`EXIT_END_OF_DATA`] when
/// recorded data ended first). The outputs go to the safe state on every way out.
/// `backend` names the plant in the lockstep refusal.
pub fn run_plant(
    s: &LoopSettings,
    member: &mut Member,
    io: &mut dyn PlantIo,
    ports: &Ports,
    go: RunControl,
    backend: &str,
) -> Result<i32, RigError> {
    if io.realtime_only() && s.mode != RunMode::Realtime {
        return Err(RigError::LockstepRefused {
            backend: backend.to_string(),
        });
    }
    io.activate()?;
    let result = ticks(s, member, io, ports, go);
    // Whatever happened: valves closed, shaker drive zero.
    if let Err(e) = io.deactivate() {
        eprintln!("plant: safe state on exit failed: {e}");
    }
    let code = match result {
        Err(RigError::EndOfData { tick }) => {
            eprintln!("plant: end of the recorded data at tick {tick}");
            EXIT_END_OF_DATA
        }
        r => r?,
    };
    member.linger(Duration::from_secs(10));
    Ok(code)
}

fn ticks(
    s: &LoopSettings,
    member: &mut Member,
    io: &mut dyn PlantIo,
    ports: &Ports,
    go: RunControl,
) -> Result<i32, RigError> {
    let (n, t0) = (go.n_ticks, go.t0_ns);
    let rt = s.mode == RunMode::Realtime;
    let spin_ns = s.spin_us * 1000;
    let mut policy = TickPolicy::new(s.rules()).limited(s.limits);
    if !rt {
        policy = policy.absent(s.faults);
    }
    let mut st = Tick {
        policy,
        floors: FloorRing::new(),
        last_floor: 0.0,
        applied: Choice::NONE,
        foreign_flagged: 0,
        foreign_floor_flagged: 0,
        refusals_printed: 0,
        sched: seat_protocol::sched::SchedStamp::open(),
    };
    for k in 0..=n {
        let scheduled = if rt { tick_time_ns(t0, k) } else { 0 };
        let Some(wake) = wait_tick(s, member, ports, &mut st, k, scheduled)? else {
            return Ok(0);
        };
        let published = read_and_publish(io, ports, &mut st, k, n, [scheduled, wake])?;
        let Some(publish_ns) = published else {
            // numerical fault: flagged, published, integration stopped
            return Ok(EXIT_NUMERIC_FAULT);
        };
        if k == n {
            break;
        }
        if rt {
            let block_until = tick_time_ns(t0, k + 1).saturating_sub(spin_ns + 20_000);
            let spin_until = publish_ns + s.wait_spin_us * 1000;
            let pid = member.last_control.controller_pid;
            ports.await_command(&mut st.policy, k, spin_until, block_until, pid)?;
        } else {
            // The command due, unless the controller is absent for it (then a miss).
            let step = Step::after_daq_read(k);
            let ready = |_: &FloorRing, p: &TickPolicy, _: &Member| {
                (p.due_in_hand(step) || p.due_absent(step), false)
            };
            if !ports.wait_lockstep(member, &mut st.floors, &mut st.policy, ready)? {
                return Ok(0);
            }
        }
        st.applied = st.policy.choose(Step::after_daq_read(k));
        report_refusals(&mut st);
        let shaker = match st.floors.get(k + 1) {
            Some(f) => f,
            None => st.last_floor,
        };
        io.write(k, st.applied.input, shaker)?;
    }
    Ok(0)
}

/// Prints the first refused commands (each refusal is flagged in the telemetry of the
/// step it was due for).
fn report_refusals(st: &mut Tick) {
    for (seq, why) in st.policy.take_refusals() {
        st.refusals_printed += 1;
        if st.refusals_printed <= 5 {
            eprintln!("plant: command seq {seq} refused: {why}; valves safe for its step");
        }
    }
}

/// Waits for tick k's inputs; `None` when the run was stopped meanwhile. Returns wake_ns.
fn wait_tick(
    s: &LoopSettings,
    member: &mut Member,
    ports: &Ports,
    st: &mut Tick,
    k: u64,
    scheduled: u64,
) -> Result<Option<u64>, RigError> {
    if s.mode == RunMode::Realtime {
        let wake = wait_until_ns(scheduled, s.spin_us * 1000);
        ports.take(&mut st.floors, &mut st.policy, &member.last_control)?;
        return Ok((!member.should_stop()).then_some(wake));
    }
    // Lockstep: floor_k here (unless the excitation stalled by the plan), the bridge's
    // recording within the window, and every fault action up to tick k done.
    let faults = s.faults;
    let ready = |f: &FloorRing, _: &TickPolicy, m: &Member| {
        let c = &m.last_control;
        let in_window = (k as i64) <= c.recorded_seq + seat_protocol::ports::LOCKSTEP_WINDOW as i64;
        let faults_done = c.faults_done >= faults.actions_before(k);
        let floor = f.get(k).is_some() || faults.floor_stalled(k);
        (
            floor && in_window && faults_done,
            !(in_window && faults_done),
        )
    };
    let ok = ports.wait_lockstep(member, &mut st.floors, &mut st.policy, ready)?;
    Ok(ok.then(now_ns))
}

/// Reads y_k, publishes it and tick k's telemetry. Returns publish_ns, or `None` after a
/// numerical fault (the tick is published with the fault, safe and last flags).
fn read_and_publish(
    io: &mut dyn PlantIo,
    ports: &Ports,
    st: &mut Tick,
    k: u64,
    n: u64,
    [scheduled, wake]: [u64; 2],
) -> Result<Option<u64>, RigError> {
    let mut flags = st.applied.flags;
    if ports.foreign() > st.foreign_flagged {
        flags |= STATUS_FOREIGN_COMMAND;
        st.foreign_flagged = ports.foreign();
    }
    if ports.foreign_floor() > st.foreign_floor_flagged {
        flags |= STATUS_FOREIGN_FLOOR;
        st.foreign_floor_flagged = ports.foreign_floor();
    }
    let floor_now = match st.floors.get(k) {
        Some(f) => f,
        None => {
            flags |= STATUS_FLOOR_UNDERRUN;
            st.last_floor
        }
    };
    st.last_floor = floor_now;
    let step_start = now_ns();
    let y = io.read(k, floor_now)?;
    let step_ns = now_ns() - step_start;
    if let Some(fault) = &y.fault {
        eprintln!("plant: {fault}; valves safe, integration stopped");
        flags |= STATUS_NUMERIC_FAULT | STATUS_SAFE_STATE | STATUS_LAST;
    }
    if k == n {
        flags |= STATUS_LAST;
    }
    let publish_ns = now_ns();
    let sample = sensor_sample(
        k,
        [scheduled, publish_ns],
        &y.sensors,
        y.floor_acc_m_s2,
        flags,
    );
    publish(&ports.sensors_pub, sample)?;
    let _ = ports.sensors_evt.notify();
    // One pread after y_k is out: what the wait for a CPU cost up to here.
    let stamp = st.sched.read();
    let arrival = k.checked_sub(1).and_then(|j| st.policy.commands().get(j));
    let a = st.applied;
    let t = Telemetry {
        seq: k,
        scheduled_ns: scheduled,
        wake_ns: wake,
        publish_ns,
        step_ns,
        command_arrival_ns: arrival.map_or(0, |h| h.arrival_ns),
        command_seq_applied: a.seq,
        run_delay_ns: stamp.run_delay_ns,
        cpu: stamp.cpu,
        on_cpu_us: seat_protocol::sched::on_cpu_wire_us(&stamp),
        u_v: a.u_v,
        u_i_v: a.input.u_i_v,
        u_e_v: a.input.u_e_v,
        flags,
        ..y.telemetry
    };
    publish(&ports.tele_pub, t)?;
    Ok(y.fault.is_none().then_some(publish_ns))
}

/// The sensors payload of tick `k` (y_k), for every kind of plant.
pub fn sensor_sample(
    k: u64,
    [scheduled_ns, publish_ns]: [u64; 2],
    y: &Sensors,
    floor_acc_m_s2: f64,
    flags: u32,
) -> SensorSample {
    SensorSample {
        seq: k,
        scheduled_ns,
        publish_ns,
        seat_acc_m_s2: y.seat_acc_m_s2,
        rel_vel_m_s: y.rel_vel_m_s,
        rel_disp_m: y.rel_disp_m,
        p_as_pa: y.p_as_pa,
        floor_acc_m_s2,
        flags,
        protocol_version: PROTOCOL_VERSION,
    }
}
