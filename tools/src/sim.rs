//! The in-process run (DESIGN.md, "One discrete-time semantics"): one loop calls
//! Φ (plant step), h (sensors) and g (control law). The reference that the lockstep and
//! real-time runs of the bridge must equal.
//!
//! ```text
//! s_k = Φ(s_{k−1}, u_{k−1−d}, floor_{k−1..k})
//! y_k = h(s_k, floor_k)
//! u_k = g(y_k)
//! ```

use seat_controller::tuning::{Applied, Schedule, TunedLaw};
use seat_controller::{Command, ControlLaw, LawParams, Measurement};
use seat_plant::params::PlantParams;
use seat_plant::seat::{NumericFault, Seat, Sensors};
use seat_plant::tick::{Choice, CommandLimits, Step, TickPolicy, TickRules};
use seat_protocol::config::Control;
use seat_protocol::fault::{FaultKind, FaultPlan};
use seat_protocol::{CommandSample, PROTOCOL_VERSION};
use seat_run::record::Row;

/// What the law reads from the sensors.
pub fn measurement(y: &Sensors) -> Measurement {
    Measurement {
        seat_acc_m_s2: y.seat_acc_m_s2,
        rel_vel_m_s: y.rel_vel_m_s,
        rel_disp_m: y.rel_disp_m,
        p_as_pa: y.p_as_pa,
    }
}

/// The command payload for tick `k` (timing fields 0, as in-process has no wire).
pub fn command_sample(k: u64, c: &Command) -> CommandSample {
    CommandSample {
        seq: k,
        u_v: c.u_v,
        u_i_v: c.u_i_v,
        u_e_v: c.u_e_v,
        protocol_version: PROTOCOL_VERSION,
        ..CommandSample::default()
    }
}

/// One tick as the loop sees it, handed to the sink.
pub struct TickView<'a> {
    /// Tick k.
    pub k: u64,
    /// The seat after the step into tick k.
    pub seat: &'a Seat,
    /// floor_k, m/s².
    pub floor_m_s2: f64,
    /// The tick policy's choice for the step into tick k (the command applied, its seq,
    /// −1 before the first is due, and its flags).
    pub applied: Choice,
    /// u_k answering y_k (zero when no controller answered y_k: `answered`).
    pub command: Command,
    /// False while the controller is absent for y_k (an injected fault): no u_k.
    pub answered: bool,
    /// The changes of the law that took effect at this tick (the schedule's).
    pub changes: &'a [Applied],
}

/// Runs ticks 0..=N over `floor` (N + 1 samples) with an extra transport delay of
/// `rules.delay_ticks`; calls `sink` at every tick. Stops at a numerical fault.
///
/// The command is chosen by the plant's own [`TickPolicy`] with the run's `rules`
/// (delay, watchdog, budget) over the schedule where every command is in hand as soon as it is
/// computed: no miss, no safe state, and a budget violation exactly when the plant has
/// one (1 + d > budget), so the rows equal a lockstep run's column for column.
pub fn run_loop(
    plant: &PlantParams,
    law: &LawParams,
    floor: &[f64],
    rules: TickRules,
    sink: impl FnMut(&TickView<'_>),
) -> Result<(), NumericFault> {
    let tuned = TunedLaw::new(*law, Control::Active);
    run_loop_tuned(plant, tuned, &Schedule::default(), floor, rules, sink)
}

/// [`run_loop`] with the law's tunable state and a schedule of changes: the changes due at
/// tick k are applied before u_k is computed (`Schedule::due`, `TunedLaw::apply`,
/// `ControlLaw::set_params` — what the `controller` binary does), so a lockstep run with
/// the same schedule is bit-identical.
pub fn run_loop_tuned(
    plant: &PlantParams,
    tuned: TunedLaw,
    schedule: &Schedule,
    floor: &[f64],
    rules: TickRules,
    sink: impl FnMut(&TickView<'_>),
) -> Result<(), NumericFault> {
    let none = &FaultPlan::default();
    run_loop_faulted(plant, tuned, schedule, floor, (rules, none), sink)
}

/// [`run_loop_tuned`] with injected controller faults, in loop time as
/// `seat_protocol::fault` defines them and a lockstep run does them: while the
/// controller is absent for y_k no u_k is computed or put (the policy steps on: misses,
/// then the safe state); a killed controller's replacement starts with the initial law
/// and the schedule from its start (as a new `controller` process does) and answers
/// first y_{K+N}. The plant's and the excitation's faults are not modelled in process.
pub fn run_loop_faulted(
    plant: &PlantParams,
    mut tuned: TunedLaw,
    schedule: &Schedule,
    floor: &[f64],
    (rules, faults): (TickRules, &FaultPlan),
    mut sink: impl FnMut(&TickView<'_>),
) -> Result<(), NumericFault> {
    let absent = faults.loop_faults();
    let restarts: Vec<u64> = faults
        .faults
        .iter()
        .filter(|f| f.kind == FaultKind::ControllerKill)
        .map(|f| f.end())
        .collect();
    let fresh = tuned;
    let mut seat = Seat::new(*plant);
    let initial = tuned.effective();
    // The plant's limits are the run's [controller] u_min / u_max, as the plant reads them.
    let limits = CommandLimits {
        u_min_v: initial.u_min_v,
        u_max_v: initial.u_max_v,
    };
    let mut law = ControlLaw::new(initial);
    let mut policy = TickPolicy::new(rules).limited(limits).absent(absent);
    let mut cursor = 0;
    for (k, &floor_k) in floor.iter().enumerate() {
        let k = k as u64;
        let applied = policy.choose(Step::into_tick(k));
        if k > 0 {
            seat.step(applied.input, floor[k as usize - 1], floor_k)?;
        }
        if restarts.contains(&k) {
            // A new controller process: the initial law, the schedule from its start.
            tuned = fresh;
            law = ControlLaw::new(tuned.effective());
            cursor = 0;
        }
        let due = schedule.due(&mut cursor, k);
        let changes = if due.is_empty() {
            Vec::new()
        } else {
            // Validated when the schedule was read.
            let done = tuned.apply(&due).unwrap_or_default();
            law.set_params(tuned.effective());
            done
        };
        let answered = !absent.controller_absent(k);
        let c = match answered {
            true => law.compute(&measurement(&seat.sensors())),
            false => Command::default(),
        };
        if answered {
            policy.put(command_sample(k, &c), 0);
        }
        sink(&TickView {
            k,
            seat: &seat,
            floor_m_s2: floor_k,
            applied,
            command: c,
            answered,
            changes: &changes,
        });
    }
    Ok(())
}

/// The row of `samples.csv` for one tick — the same function the bridge's recorder
/// output must match.
pub fn row_of(v: &TickView<'_>) -> Row {
    let mut telemetry = v.seat.telemetry(v.floor_m_s2, v.applied.u_v, v.applied.seq);
    telemetry.flags = v.applied.flags;
    Row {
        telemetry,
        command: match v.answered {
            true => command_sample(v.k, &v.command),
            // The recorder's row of a tick without a command.
            false => CommandSample::default(),
        },
    }
}

/// Runs and records every tick. On a numerical fault, returns the rows so far and the fault.
pub fn simulate(
    plant: &PlantParams,
    law: &LawParams,
    floor: &[f64],
    rules: TickRules,
) -> (Vec<Row>, Option<NumericFault>) {
    let mut rows = Vec::with_capacity(floor.len());
    let r = run_loop(plant, law, floor, rules, |v| rows.push(row_of(v)));
    (rows, r.err())
}

/// Only the three columns the metrics need (fast path for sweeps and calibration).
#[derive(Debug, Clone, Default)]
pub struct Traces {
    /// Floor acceleration, m/s².
    pub floor_acc_m_s2: Vec<f64>,
    /// Seat acceleration, m/s².
    pub seat_acc_m_s2: Vec<f64>,
    /// Relative displacement, m.
    pub rel_disp_m: Vec<f64>,
    /// Cumulative inflow at each tick, kg.
    pub m_in_total_kg: Vec<f64>,
}

/// Runs and keeps only [`Traces`].
pub fn simulate_traces(
    plant: &PlantParams,
    law: &LawParams,
    floor: &[f64],
    delay_ticks: usize,
) -> Result<Traces, NumericFault> {
    let n = floor.len();
    let mut t = Traces {
        floor_acc_m_s2: Vec::with_capacity(n),
        seat_acc_m_s2: Vec::with_capacity(n),
        rel_disp_m: Vec::with_capacity(n),
        m_in_total_kg: Vec::with_capacity(n),
    };
    let delay = u32::try_from(delay_ticks).unwrap_or(u32::MAX);
    run_loop(plant, law, floor, TickRules::with_delay(delay), |v| {
        let y = v.seat.sensors();
        t.floor_acc_m_s2.push(v.floor_m_s2);
        t.seat_acc_m_s2.push(y.seat_acc_m_s2);
        t.rel_disp_m.push(y.rel_disp_m);
        t.m_in_total_kg
            .push(v.seat.state()[seat_plant::model::I_MIN]);
    })?;
    Ok(t)
}

/// SEAT and peak-to-peak travel (mm) of traces, dropping `settle` samples.
pub fn seat_and_travel(t: &Traces, settle: usize) -> (f64, f64) {
    let fs = seat_run::report::FS_HZ;
    let s = seat_metrics::seat_factor(&t.seat_acc_m_s2, &t.floor_acc_m_s2, fs, settle);
    let d = seat_metrics::peak_to_peak(&t.rel_disp_m[settle.min(t.rel_disp_m.len())..]) * 1e3;
    (s, d)
}
