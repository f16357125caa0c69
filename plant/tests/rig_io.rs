//! The loop's one plant interface (`seat_plant::rig::PlantIo`): the simulated seat and a
//! DAQ-backed plant keep the same read-at-k / write-for-[t_k, t_{k+1}] order.

use seat_plant::daq::{DaqConfig, DaqPlant, SimDaq};
use seat_plant::model::ValveInput;
use seat_plant::params::PlantParams;
use seat_plant::rig::{PlantIo, RigError, SimSeat};
use seat_plant::seat::Seat;
use seat_plant::tick::{Step, TickPolicy, TickRules};
use seat_protocol::CommandSample;

fn u(k: u64) -> ValveInput {
    ValveInput {
        u_i_v: 0.05 * ((k % 7) as f64),
        u_e_v: 0.03 * ((k % 5) as f64),
    }
}

/// `read(k)` integrates the step into t_k with the input written at k − 1: the same
/// states, bit for bit, as stepping `Seat` directly (the order of `seat simulate`).
#[test]
fn sim_seat_reads_the_step_written_before() {
    let floor: Vec<f64> = (0..200).map(|k| (k as f64 * 0.05).sin()).collect();
    let mut io = SimSeat::new(PlantParams::default());
    let mut seat = Seat::new(PlantParams::default());
    assert!(!io.realtime_only());
    io.activate().unwrap();
    for (k, &f) in floor.iter().enumerate() {
        let k = k as u64;
        if k > 0 {
            seat.step(u(k - 1), floor[k as usize - 1], f).unwrap();
        }
        let y = io.read(k, f).unwrap();
        assert!(y.fault.is_none());
        assert_eq!(y.sensors, seat.sensors(), "tick {k}");
        assert_eq!(y.floor_acc_m_s2, f);
        io.write(k, u(k), 0.0).unwrap();
    }
}

/// A DAQ-backed plant behind the same interface: real time only, and a write without
/// the read of its tick is refused by the DAQ's sequence rule, with the tick named.
#[test]
fn daq_plant_behind_the_same_interface() {
    let cfg = DaqConfig::default();
    let sim = SimDaq::new(PlantParams::default(), &cfg).unwrap();
    let mut io: Box<dyn PlantIo> = Box::new(DaqPlant::new(sim, &cfg).unwrap());
    assert!(io.realtime_only());
    io.activate().unwrap();
    let mut policy = TickPolicy::new(TickRules::with_delay(0));
    for k in 0..20u64 {
        let y = io.read(k, 0.0).unwrap();
        assert!((y.sensors.rel_disp_m - 0.135).abs() < 1e-3, "tick {k}");
        policy.put(
            CommandSample {
                seq: k,
                ..CommandSample::default()
            },
            0,
        );
        let c = policy.choose(Step::after_daq_read(k));
        assert_eq!(
            (c.seq, c.flags),
            (k as i64, 0),
            "u_k is fresh for step k + 1"
        );
        io.write(k, c.input, 0.0).unwrap();
    }
    match io.write(25, ValveInput::default(), 0.0) {
        Err(e @ RigError::Daq { tick: Some(25), .. }) => {
            assert!(e.to_string().starts_with("tick 25: "), "{e}")
        }
        other => panic!("write without read accepted: {other:?}"),
    }
    io.deactivate().unwrap();
}
