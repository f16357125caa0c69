//! One conformance suite for every DAQ backend (`conformance!` below, instantiated for the
//! simulated card with two configurations, the replay of a volts file and of an SI file,
//! and — ignored unless a card is attached — a Comedi card), then what is particular to
//! each backend: the simulated card against `Seat` within ADC quantisation, noise
//! seeding, saturation; the replay's values, end and file errors (with a proptest over
//! the CSV parser); the `[daq]` config (field names in errors, unknown keys); the
//! relative-velocity filter's lag; and, with `--features comedi`, libcomedi at the
//! boundary that runs without a card (a missing device, the range-table conversions).
//!
//! The allocation check counts heap allocations of the test's own thread with a counting
//! global allocator, so tests running in parallel do not disturb each other.

use proptest::prelude::*;
use seat_plant::daq::*;
use seat_plant::model::ValveInput;
use seat_plant::params::PlantParams;
use seat_plant::seat::Seat;
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

// ---------------------------------------------------------------------------------------
// Allocation counter (per thread).

struct Counting;

thread_local! {
    static ALLOCS: Cell<u64> = const { Cell::new(0) };
}

// SAFETY: forwards to the system allocator; the counter is a const-initialised
// thread-local Cell (no allocation, no destructor).
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        let _ = ALLOCS.try_with(|c| c.set(c.get() + 1));
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        let _ = ALLOCS.try_with(|c| c.set(c.get() + 1));
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn allocations() -> u64 {
    ALLOCS.with(|c| c.get())
}

// ---------------------------------------------------------------------------------------
// The harness: a backend with what the suite needs to know about it.

/// A backend under test.
struct Harness<D> {
    daq: D,
    cfg: DaqConfig,
    cal: Calibration,
    /// One ADC step per input, V (the tolerance of a raw round trip).
    adc_lsb_v: [f64; N_INPUTS],
    /// One DAC step per output, V.
    dac_lsb_v: [f64; N_OUTPUTS],
    /// Legal commands the suite may drive the outputs with (safe ones on real hardware).
    exercise: SiOutputs,
    /// Ticks the backend can read.
    ticks: u64,
}

impl<D: Daq<Error = DaqError>> Harness<D> {
    fn exercise_raw(&self) -> RawOutputs {
        self.cal.outputs_to_raw(&self.exercise).unwrap()
    }
}

fn assert_outputs_near(got: &RawOutputs, want: &RawOutputs, lsb: &[f64; N_OUTPUTS], what: &str) {
    for ch in OutputChannel::ALL {
        let (g, w) = (got[ch], want[ch]);
        assert!(
            (g - w).abs() <= lsb[ch.index()] * (1.0 + 1e-9) + 1e-12,
            "{what}: {} holds {g} V, expected {w} V within one DAC step {} V",
            ch.name(),
            lsb[ch.index()]
        );
    }
}

fn check_new_backend_is_safe<D: Daq<Error = DaqError>>(h: Harness<D>) {
    let safe = h.cal.safe_outputs();
    assert_outputs_near(h.daq.outputs(), &safe, &h.dac_lsb_v, "new backend");
}

fn check_safe_state<D: Daq<Error = DaqError>>(mut h: Harness<D>) {
    let mut raw = RawInputs::default();
    h.daq.read_inputs(0, &mut raw).unwrap();
    h.daq.write_outputs(0, &h.exercise_raw()).unwrap();
    h.daq.safe_state().unwrap();
    let safe = h.cal.safe_outputs();
    assert_outputs_near(h.daq.outputs(), &safe, &h.dac_lsb_v, "after safe_state");
    // In SI: valves closed, shaker at zero, to within one DAC step.
    let si = h.cal.raw_to_outputs(h.daq.outputs());
    for (ch, u) in [
        (OutputChannel::InletValve, si.u_i_v),
        (OutputChannel::ExhaustValve, si.u_e_v),
        (OutputChannel::Shaker, si.shaker_m_s2),
    ] {
        let step = h.dac_lsb_v[ch.index()] / h.cal.output_map(ch).gain.abs();
        assert!(
            u.abs() <= step + 1e-12,
            "{}: {u} {} after safe_state",
            ch.name(),
            ch.unit()
        );
    }
    // safe_state needs no tick and may be repeated.
    h.daq.safe_state().unwrap();
}

fn check_reads_finite_inside_range<D: Daq<Error = DaqError>>(mut h: Harness<D>) {
    let mut raw = RawInputs::default();
    let n = h.ticks.min(300);
    let drive = h.exercise_raw();
    for k in 0..n {
        h.daq.read_inputs(k, &mut raw).unwrap();
        for ch in InputChannel::ALL {
            let v = raw[ch];
            match h.cal.input_range_v(ch) {
                Some([lo, hi]) => assert!(
                    v.is_finite() && v >= lo && v <= hi,
                    "tick {k}: {} reads {v} V outside [{lo}, {hi}] V",
                    ch.name()
                ),
                None => {
                    assert_eq!(v, 0.0, "tick {k}: absent {} reads {v} V", ch.name());
                    assert!(!raw.railed[ch.index()]);
                }
            }
        }
        h.daq.write_outputs(k, &drive).unwrap();
    }
}

fn check_round_trip<D: Daq<Error = DaqError>>(mut h: Harness<D>) {
    let tol = |lsb: f64| lsb * (1.0 + 1e-9) + 1e-12;
    let mut raw = RawInputs::default();
    for k in 0..h.ticks.min(50) {
        h.daq.read_inputs(k, &mut raw).unwrap();
        let back = h.cal.si_to_inputs(&h.cal.inputs_to_si(&raw));
        for ch in InputChannel::ALL
            .into_iter()
            .filter(|&c| h.cal.has_input(c))
        {
            let d = (back[ch] - raw[ch]).abs();
            assert!(
                d <= tol(h.adc_lsb_v[ch.index()]),
                "{}: raw→SI→raw moved {d} V",
                ch.name()
            );
        }
    }
    // Over each channel's whole range, not only the values met.
    for ch in InputChannel::ALL
        .into_iter()
        .filter(|&c| h.cal.has_input(c))
    {
        let [lo, hi] = h.cal.input_range_v(ch).unwrap();
        for i in 0..=100 {
            let mut r = RawInputs::default();
            r[ch] = lo + (hi - lo) * f64::from(i) / 100.0;
            let back = h.cal.si_to_inputs(&h.cal.inputs_to_si(&r));
            assert!((back[ch] - r[ch]).abs() <= tol(h.adc_lsb_v[ch.index()]));
        }
    }
    // Outputs: the volts held → SI → volts, through each channel's map.
    h.daq
        .write_outputs(h.ticks.min(50) - 1, &h.exercise_raw())
        .unwrap();
    let held = *h.daq.outputs();
    for ch in OutputChannel::ALL {
        let m = h.cal.output_map(ch);
        let d = (m.to_volts(m.to_si(held[ch])) - held[ch]).abs();
        assert!(
            d <= tol(h.dac_lsb_v[ch.index()]),
            "{}: raw→SI→raw moved {d} V",
            ch.name()
        );
    }
    let si = h.cal.raw_to_outputs(&h.exercise_raw());
    let back = h.cal.outputs_to_raw(&si).unwrap();
    assert_outputs_near(&back, &h.exercise_raw(), &h.dac_lsb_v, "outputs raw→SI→raw");
}

fn check_out_of_range_rejected<D: Daq<Error = DaqError>>(mut h: Harness<D>) {
    let mut raw = RawInputs::default();
    h.daq.read_inputs(0, &mut raw).unwrap();
    let before = *h.daq.outputs();
    for ch in OutputChannel::ALL {
        let [lo, hi] = h.cal.output_range_v(ch);
        for bad in [
            hi + 0.01,
            lo - 0.01,
            hi + 1e3,
            f64::NAN,
            f64::INFINITY,
            f64::NEG_INFINITY,
        ] {
            let mut outs = h.cal.safe_outputs();
            outs[ch] = bad;
            let e = h.daq.write_outputs(0, &outs).unwrap_err();
            assert_eq!(
                e.kind(),
                ErrorKind::OutOfRange,
                "{}: {bad} V gave {e}",
                ch.name()
            );
            let msg = e.to_string();
            assert!(msg.contains(ch.name()) && !msg.contains('\n'), "{msg}");
            assert_eq!(
                *h.daq.outputs(),
                before,
                "{}: a rejected write changed the outputs",
                ch.name()
            );
        }
    }
    // At the SI side: a valve command above command_max_v or below 0, a shaker demand the
    // drive cannot produce.
    let max = h.cal.command_range(OutputChannel::InletValve)[1];
    for si in [
        SiOutputs {
            u_i_v: max * 1.01,
            ..SiOutputs::default()
        },
        SiOutputs {
            u_e_v: -0.01,
            ..SiOutputs::default()
        },
        SiOutputs {
            shaker_m_s2: h.cal.command_range(OutputChannel::Shaker)[1] + 1.0,
            ..SiOutputs::default()
        },
        SiOutputs {
            u_i_v: f64::NAN,
            ..SiOutputs::default()
        },
    ] {
        let e = h.cal.outputs_to_raw(&si).unwrap_err();
        assert_eq!(e.kind(), ErrorKind::OutOfRange, "{si:?}");
    }
}

fn check_tick_order<D: Daq<Error = DaqError>>(mut h: Harness<D>) {
    let mut raw = RawInputs::default();
    let safe = h.cal.safe_outputs();
    let e = h.daq.write_outputs(0, &safe).unwrap_err();
    assert_eq!(e.kind(), ErrorKind::Sequence, "write before any read: {e}");
    h.daq.read_inputs(5, &mut raw).unwrap();
    for bad in [5, 4, 0] {
        let e = h.daq.read_inputs(bad, &mut raw).unwrap_err();
        assert_eq!(e.kind(), ErrorKind::Sequence, "read {bad} after 5: {e}");
        assert!(e.to_string().contains("tick 5"), "{e}");
    }
    let e = h.daq.write_outputs(4, &safe).unwrap_err();
    assert_eq!(e.kind(), ErrorKind::Sequence);
    h.daq.write_outputs(5, &safe).unwrap();
    h.daq.write_outputs(5, &safe).unwrap(); // a second write of the same tick replaces it
    h.daq.read_inputs(8, &mut raw).unwrap(); // gaps are allowed
    let e = h.daq.write_outputs(6, &safe).unwrap_err();
    assert_eq!(e.kind(), ErrorKind::Sequence);
    h.daq.write_outputs(8, &safe).unwrap();
}

fn check_outputs_hold_writes<D: Daq<Error = DaqError>>(mut h: Harness<D>) {
    let mut raw = RawInputs::default();
    h.daq.read_inputs(0, &mut raw).unwrap();
    let w = h.exercise_raw();
    h.daq.write_outputs(0, &w).unwrap();
    assert_outputs_near(h.daq.outputs(), &w, &h.dac_lsb_v, "after a write");
    h.daq.read_inputs(1, &mut raw).unwrap();
    assert_outputs_near(h.daq.outputs(), &w, &h.dac_lsb_v, "held over the next read");
}

fn check_lifecycle<D: Daq<Error = DaqError>>(h: Harness<D>) {
    let safe = h.cal.safe_outputs();
    let (lsb, ex, ex_raw) = (h.dac_lsb_v, h.exercise, h.exercise_raw());
    let mut p = DaqPlant::new(h.daq, &h.cfg).unwrap();
    assert_eq!(p.mode(), Mode::Inactive);
    assert_outputs_near(p.backend().outputs(), &safe, &lsb, "new DaqPlant");
    // Inactive: sensors are read, the outputs stay safe whatever is asked.
    let y = p.read(0).unwrap();
    assert!(y.seat_acc_m_s2.is_finite() && y.rel_disp_m.is_finite());
    p.write(0, ex.valves(), ex.shaker_m_s2).unwrap();
    assert_outputs_near(p.backend().outputs(), &safe, &lsb, "inactive write");
    // Active: energised as commanded.
    p.activate().unwrap();
    p.read(1).unwrap();
    p.write(1, ex.valves(), ex.shaker_m_s2).unwrap();
    assert_outputs_near(p.backend().outputs(), &ex_raw, &lsb, "active write");
    p.deactivate().unwrap();
    assert_eq!(p.mode(), Mode::Inactive);
    assert_outputs_near(p.backend().outputs(), &safe, &lsb, "after deactivate");
    // Fail-safe: an out-of-range command while active → error, safe state, inactive.
    p.activate().unwrap();
    p.read(2).unwrap();
    p.write(2, ex.valves(), ex.shaker_m_s2).unwrap();
    let too_much = ValveInput {
        u_i_v: p.calibration().valve_command_max_v() * 2.0,
        u_e_v: 0.0,
    };
    p.read(3).unwrap();
    let e = p.write(3, too_much, 0.0).unwrap_err();
    assert_eq!(e.kind(), ErrorKind::OutOfRange);
    assert!(e.to_string().contains("inlet_valve"), "{e}");
    assert_eq!(p.mode(), Mode::Inactive);
    assert_outputs_near(
        p.backend().outputs(),
        &safe,
        &lsb,
        "after a rejected command",
    );
    // A sequence error while active is fail-safe too.
    p.activate().unwrap();
    let e = p.read(3).unwrap_err();
    assert_eq!(e.kind(), ErrorKind::Sequence);
    assert_eq!(p.mode(), Mode::Inactive);
}

fn check_hot_path_allocation_free<D: Daq<Error = DaqError>>(h: Harness<D>) {
    let ex = h.exercise;
    let n = h.ticks.min(1000);
    let mut p = DaqPlant::new(h.daq, &h.cfg).unwrap();
    p.activate().unwrap();
    p.read(0).unwrap();
    p.write(0, ex.valves(), ex.shaker_m_s2).unwrap();
    let before = allocations();
    let mut sum = 0.0;
    for k in 1..n {
        let y = p.read(k).unwrap();
        sum += y.rel_vel_m_s;
        p.write(k, ex.valves(), ex.shaker_m_s2).unwrap();
    }
    // Errors on the hot path do not allocate either (their message is built on display).
    let e = p.read(n - 1).unwrap_err();
    let after = allocations();
    assert!(sum.is_finite());
    assert_eq!(e.kind(), ErrorKind::Sequence);
    assert_eq!(
        after - before,
        0,
        "{} allocations in {} ticks",
        after - before,
        n - 1
    );
}

/// Instantiates the suite for one backend: `conformance!(name, constructor)`.
macro_rules! conformance {
    ($(#[$attr:meta])* $name:ident, $make:expr) => {
        mod $name {
            use super::*;
            $(#[$attr])* #[test]
            fn new_backend_holds_the_safe_state() { check_new_backend_is_safe($make()) }
            $(#[$attr])* #[test]
            fn safe_state_closes_valves_and_zeroes_shaker() { check_safe_state($make()) }
            $(#[$attr])* #[test]
            fn reads_are_finite_and_inside_the_channel_range() { check_reads_finite_inside_range($make()) }
            $(#[$attr])* #[test]
            fn calibration_round_trip_within_one_lsb() { check_round_trip($make()) }
            $(#[$attr])* #[test]
            fn out_of_range_writes_are_rejected_not_clamped() { check_out_of_range_rejected($make()) }
            $(#[$attr])* #[test]
            fn ticks_strictly_increase_and_writes_follow_their_read() { check_tick_order($make()) }
            $(#[$attr])* #[test]
            fn outputs_hold_what_was_written() { check_outputs_hold_writes($make()) }
            $(#[$attr])* #[test]
            fn lifecycle_inactive_holds_safe_active_energises() { check_lifecycle($make()) }
            $(#[$attr])* #[test]
            fn hot_path_does_not_allocate() { check_hot_path_allocation_free($make()) }
        }
    };
}

// ---------------------------------------------------------------------------------------
// Constructors.

fn sim_harness(cfg: DaqConfig) -> Harness<SimDaq> {
    let daq = SimDaq::new(PlantParams::default(), &cfg).unwrap();
    let cal = Calibration::new(&cfg).unwrap();
    Harness {
        adc_lsb_v: InputChannel::ALL.map(|ch| daq.adc(ch).map_or(0.0, |q| q.lsb_v())),
        dac_lsb_v: OutputChannel::ALL.map(|ch| daq.dac(ch).lsb_v()),
        daq,
        cal,
        cfg,
        exercise: SiOutputs {
            u_i_v: 0.4,
            u_e_v: 0.05,
            shaker_m_s2: 1.5,
        },
        ticks: u64::MAX,
    }
}

/// The default channel map with the pressure transducer fitted.
fn with_pressure() -> DaqConfig {
    DaqConfig {
        pressure: Some(PressureChannel::default()),
        ..DaqConfig::default()
    }
}

fn make_sim() -> Harness<SimDaq> {
    sim_harness(DaqConfig::default())
}

/// A card unlike the default: pressure fitted, 12-bit ADC, 14-bit DAC, noise, offsets,
/// an inverted accelerometer and an inverted valve, other channel numbers.
fn odd_config() -> DaqConfig {
    let mut cfg = with_pressure();
    cfg.sim = SimConfig {
        adc_bits: 12,
        dac_bits: 14,
        noise_v_rms: 0.01,
        seed: 42,
    };
    cfg.seat_acc.gain_v_per_m_s2 = -0.2;
    cfg.seat_acc.offset_v = 1.0;
    cfg.seat_acc.channel = 7;
    cfg.position.offset_v = -1.0;
    cfg.position.range_v = [-5.0, 10.0];
    cfg.exhaust_valve.closed_v = 10.0;
    cfg.exhaust_valve.full_v = 2.0;
    cfg.exhaust_valve.command_max_v = 2.0;
    cfg.shaker.offset_v = 0.5;
    cfg.shaker.gain_v_per_m_s2 = -0.25;
    cfg
}

fn make_sim_odd() -> Harness<SimDaq> {
    sim_harness(odd_config())
}

const REPLAY_ROWS: u64 = 1500;

/// A recording in volts (seat and platform accelerometer, position) from a noiseless
/// simulation with a moving platform.
fn volts_recording(cfg: &DaqConfig) -> String {
    let mut p = DaqPlant::new(SimDaq::new(PlantParams::default(), cfg).unwrap(), cfg).unwrap();
    p.activate().unwrap();
    let mut s = String::from("t_s,seat_acc_v,platform_acc_v,position_v,note\n");
    for k in 0..REPLAY_ROWS {
        p.read(k).unwrap();
        let r = p.raw_inputs();
        s += &format!(
            "{},{},{},{},x\n",
            k as f64 * 1e-3,
            r.volts[0],
            r.volts[1],
            r.volts[2]
        );
        let floor = 1.2 * (2.0 * std::f64::consts::PI * 2.0 * (k + 1) as f64 * 1e-3).sin();
        p.write(k, ValveInput::default(), floor).unwrap();
    }
    s
}

fn replay_harness(text: &str, cfg: DaqConfig) -> Harness<ReplayDaq> {
    let daq = ReplayDaq::from_reader(text.as_bytes(), "<test>", &cfg).unwrap();
    let cal = Calibration::new(&cfg).unwrap();
    Harness {
        ticks: daq.len() as u64,
        daq,
        cal,
        cfg,
        adc_lsb_v: [1e-9; N_INPUTS],
        dac_lsb_v: [1e-9; N_OUTPUTS],
        exercise: SiOutputs {
            u_i_v: 0.3,
            u_e_v: 0.0,
            shaker_m_s2: -2.0,
        },
    }
}

fn make_replay_volts() -> Harness<ReplayDaq> {
    let cfg = DaqConfig::default();
    replay_harness(&volts_recording(&cfg), cfg)
}

/// A recording in SI with the column names of `samples.csv` (and its extra columns).
fn si_recording(rows: u64) -> String {
    let mut s = String::from(
        "tick,t_s,floor_acc_m_s2,seat_acc_m_s2,rel_disp_m,rel_vel_m_s,p_as_pa,flags\n",
    );
    for k in 0..rows {
        let t = k as f64 * 1e-3;
        let w = 2.0 * std::f64::consts::PI * 1.5 * t;
        s += &format!(
            "{k},{t},{},{},{},{},{},0\n",
            2.0 * w.sin(),
            0.8 * (w - 0.3).sin(),
            0.135 + 0.01 * (w - 1.0).sin(),
            0.01 * 9.42 * (w - 1.0).cos(),
            5.2e5 + 2e4 * w.sin()
        );
    }
    s
}

fn make_replay_si() -> Harness<ReplayDaq> {
    let cfg = with_pressure();
    replay_harness(&si_recording(REPLAY_ROWS), cfg)
}

conformance!(sim_default, make_sim);
conformance!(sim_odd_card, make_sim_odd);
conformance!(replay_volts, make_replay_volts);
conformance!(replay_si, make_replay_si);

// ---------------------------------------------------------------------------------------
// SimDaq.

/// The sim, read and driven through the calibration, against a `Seat` given the same
/// (DAC-quantised) valve commands and platform motion: the trajectory is the same, and
/// the sensors differ by at most half an ADC step.
#[test]
fn sim_without_noise_reproduces_seat_within_adc_quantisation() {
    let cfg = with_pressure();
    let cal = Calibration::new(&cfg).unwrap();
    let mut sim = SimDaq::new(PlantParams::default(), &cfg).unwrap();
    let mut seat = Seat::new(PlantParams::default());
    let half_lsb_si = |ch: InputChannel| {
        sim.adc(ch).unwrap().lsb_v() / 2.0 / cal.input_map(ch).unwrap().gain.abs() * (1.0 + 1e-9)
    };
    let tol = InputChannel::ALL.map(half_lsb_si);
    let mut raw = RawInputs::default();
    let mut floor_prev = 0.0;
    let (mut zmin, mut zmax) = (f64::MAX, f64::MIN);
    let mut worst = [0.0f64; N_INPUTS];
    for k in 0..10_000u64 {
        if k > 0 {
            seat.step(sim.valve_input(), floor_prev, sim.shaker_demand_m_s2())
                .unwrap();
            floor_prev = sim.shaker_demand_m_s2();
        }
        sim.read_inputs(k, &mut raw).unwrap();
        let si = cal.inputs_to_si(&raw);
        let y = seat.sensors();
        let truth = [y.seat_acc_m_s2, floor_prev, y.rel_disp_m, y.p_as_pa];
        let got = [
            si.seat_acc_m_s2,
            si.platform_acc_m_s2,
            si.rel_disp_m,
            si.p_as_pa.unwrap(),
        ];
        for i in 0..N_INPUTS {
            let d = (got[i] - truth[i]).abs();
            worst[i] = worst[i].max(d / tol[i]);
            assert!(
                d <= tol[i],
                "tick {k}, {}: {} vs {} (half ADC step {})",
                InputChannel::ALL[i].name(),
                got[i],
                truth[i],
                tol[i]
            );
        }
        assert!(
            !raw.railed.iter().any(|&r| r),
            "tick {k}: railed {:?}",
            raw.railed
        );
        zmin = zmin.min(y.rel_disp_m);
        zmax = zmax.max(y.rel_disp_m);
        let t = (k + 1) as f64 * 1e-3;
        let w = 2.0 * std::f64::consts::PI * 1.3 * t;
        let si_out = SiOutputs {
            u_i_v: (0.5 * w.sin()).max(0.0),
            u_e_v: (-0.5 * w.sin()).max(0.0),
            shaker_m_s2: 1.5 * (2.0 * std::f64::consts::PI * 2.0 * t).sin(),
        };
        sim.write_outputs(k, &cal.outputs_to_raw(&si_out).unwrap())
            .unwrap();
    }
    assert!(zmax - zmin > 2e-3, "the seat should move: {zmin}..{zmax} m");
    // Bit-identical state: the sim is the Seat.
    assert_eq!(sim.seat().state(), seat.state());
    eprintln!("worst error / half ADC step per channel: {worst:?}");
}

#[test]
fn sim_noise_is_seeded_and_has_the_configured_rms() {
    let run = |noise: f64, seed: u64| {
        let mut cfg = DaqConfig::default();
        cfg.sim.noise_v_rms = noise;
        cfg.sim.seed = seed;
        let mut sim = SimDaq::new(PlantParams::default(), &cfg).unwrap();
        let mut raw = RawInputs::default();
        (0..4000u64)
            .map(|k| {
                sim.read_inputs(k, &mut raw).unwrap();
                raw
            })
            .collect::<Vec<_>>()
    };
    let clean = run(0.0, 1);
    assert_eq!(clean, run(0.0, 2), "no noise: the seed must not matter");
    let a = run(0.005, 7);
    assert_eq!(a, run(0.005, 7), "same seed, same samples");
    assert_ne!(a, run(0.005, 8), "another seed, other samples");
    // The noise does not act on the seat (open loop here), so a − clean is the noise.
    for ch in [
        InputChannel::SeatAcc,
        InputChannel::PlatformAcc,
        InputChannel::Position,
    ] {
        let d: Vec<f64> = a.iter().zip(&clean).map(|(x, y)| x[ch] - y[ch]).collect();
        let rms = (d.iter().map(|x| x * x).sum::<f64>() / d.len() as f64).sqrt();
        assert!(
            (rms - 0.005).abs() < 0.0005,
            "{}: noise rms {rms} V, configured 0.005 V",
            ch.name()
        );
    }
}

#[test]
fn sim_saturates_at_the_range_end_and_flags_railed() {
    let mut cfg = DaqConfig::default();
    cfg.platform_acc.gain_v_per_m_s2 = 1.0; // ±10 m/s² full scale
    let cal = Calibration::new(&cfg).unwrap();
    let mut sim = SimDaq::new(PlantParams::default(), &cfg).unwrap();
    let mut raw = RawInputs::default();
    sim.read_inputs(0, &mut raw).unwrap();
    let out = cal
        .outputs_to_raw(&SiOutputs {
            shaker_m_s2: 15.0,
            ..SiOutputs::default()
        })
        .unwrap();
    sim.write_outputs(0, &out).unwrap();
    sim.read_inputs(1, &mut raw).unwrap();
    assert_eq!(raw[InputChannel::PlatformAcc], 10.0);
    assert!(raw.railed[InputChannel::PlatformAcc.index()]);
    assert!(!raw.railed[InputChannel::SeatAcc.index()]);
}

#[test]
fn sim_integrates_a_gap_with_the_outputs_held() {
    let cfg = DaqConfig::default();
    let cal = Calibration::new(&cfg).unwrap();
    let out = cal
        .outputs_to_raw(&SiOutputs {
            u_i_v: 0.6,
            u_e_v: 0.0,
            shaker_m_s2: 1.0,
        })
        .unwrap();
    let mut a = SimDaq::new(PlantParams::default(), &cfg).unwrap();
    let mut b = a.clone();
    let (mut ra, mut rb) = (RawInputs::default(), RawInputs::default());
    a.read_inputs(0, &mut ra).unwrap();
    a.write_outputs(0, &out).unwrap();
    b.read_inputs(0, &mut rb).unwrap();
    b.write_outputs(0, &out).unwrap();
    for k in 1..=50 {
        b.read_inputs(k, &mut rb).unwrap();
        b.write_outputs(k, &out).unwrap();
    }
    a.read_inputs(50, &mut ra).unwrap();
    assert_eq!(ra, rb);
    assert_eq!(a.seat().state(), b.seat().state());
    let e = a.read_inputs(50 + MAX_GAP_TICKS + 1, &mut ra).unwrap_err();
    assert_eq!(e.kind(), ErrorKind::Sequence);
}

/// The relative velocity from the differentiated position follows the seat's true
/// ż delayed by the filter's lag τ + T/2, within the position's quantisation noise.
#[test]
fn sim_relative_velocity_tracks_the_true_one_delayed_by_the_filter_lag() {
    let cfg = DaqConfig::default();
    let mut p = DaqPlant::new(SimDaq::new(PlantParams::default(), &cfg).unwrap(), &cfg).unwrap();
    p.activate().unwrap();
    let lag_ticks = p.filter().lag_s() / 1e-3; // 2.5
    let mut truth = Vec::new();
    let mut est = Vec::new();
    for k in 0..6000u64 {
        let y = p.read(k).unwrap();
        truth.push(p.backend().seat().sensors().rel_vel_m_s);
        est.push(y.rel_vel_m_s);
        let floor = 1.5 * (2.0 * std::f64::consts::PI * 1.8 * (k + 1) as f64 * 1e-3).sin();
        p.write(k, ValveInput::default(), floor).unwrap();
    }
    let (lo, hi) = (lag_ticks.floor() as usize, lag_ticks.ceil() as usize);
    let frac = lag_ticks - lo as f64;
    let (mut e2, mut t2) = (0.0, 0.0);
    for k in 1000..6000 {
        let delayed = truth[k - lo] * (1.0 - frac) + truth[k - hi] * frac;
        e2 += (est[k] - delayed).powi(2);
        t2 += delayed.powi(2);
    }
    let rel = (e2 / t2).sqrt();
    eprintln!(
        "relative rms error of the filtered velocity against ż(t − {lag_ticks} ms): {rel:.4}"
    );
    assert!(t2.sqrt() / 5000f64.sqrt() > 0.01, "the seat should move");
    assert!(rel < 0.03, "relative rms error {rel}");
}

// ---------------------------------------------------------------------------------------
// RelVelFilter.

#[test]
fn filter_ramp_converges_to_the_slope_and_sine_lags_by_tau_plus_half_a_tick() {
    let mut f = RelVelFilter::new(0.002, 1e-3);
    assert_eq!(f.update(0, 0.1), 0.0, "first sample: at rest");
    for k in 1..200u64 {
        f.update(k, 0.1 + 0.05 * k as f64 * 1e-3);
    }
    assert!((f.value() - 0.05).abs() < 1e-9);
    // Sine at 2 Hz: v ≈ Aω/√(1+(ωτ)²)·cos(ω(t − τ − T/2)).
    let (a, fr, tau) = (0.01, 2.0, 0.002);
    let w = 2.0 * std::f64::consts::PI * fr;
    let mut f = RelVelFilter::new(tau, 1e-3);
    let gain = 1.0 / (1.0 + (w * tau).powi(2)).sqrt();
    for k in 0..3000u64 {
        let t = k as f64 * 1e-3;
        let v = f.update(k, a * (w * t).sin());
        if k > 100 {
            let want = a * w * gain * (w * (t - f.lag_s())).cos();
            assert!((v - want).abs() < 2e-3 * a * w, "tick {k}: {v} vs {want}");
        }
    }
    // τ = 0: the bare difference.
    let mut f = RelVelFilter::new(0.0, 1e-3);
    f.update(0, 0.0);
    assert!((f.update(1, 1e-6) - 1e-3).abs() < 1e-15);
}

// ---------------------------------------------------------------------------------------
// ReplayDaq.

#[test]
fn replay_returns_the_file_values_and_ends_cleanly() {
    let cfg = DaqConfig::default();
    let text = "t_s,seat_acc_v,platform_acc_v,position_v\n\
                0.000,0.1,-0.2,5.4\n0.001,0.2,-0.1,5.5\n0.002,0.3,0.0,5.6\n0.003,-10,10,0\n";
    let mut r = ReplayDaq::from_reader(text.as_bytes(), "rec.csv", &cfg).unwrap();
    assert_eq!(r.len(), 4);
    let want = [
        [0.1, -0.2, 5.4],
        [0.2, -0.1, 5.5],
        [0.3, 0.0, 5.6],
        [-10.0, 10.0, 0.0],
    ];
    let mut raw = RawInputs::default();
    for (k, w) in want.iter().enumerate() {
        r.read_inputs(k as u64, &mut raw).unwrap();
        assert_eq!(&raw.volts[..3], w);
        assert_eq!(raw.volts[3], 0.0);
    }
    assert_eq!(
        raw.railed,
        [true, true, true, false],
        "range ends read as railed"
    );
    let e = r.read_inputs(4, &mut raw).unwrap_err();
    assert_eq!(e.kind(), ErrorKind::EndOfData);
    let msg = e.to_string();
    assert!(msg.contains("4 samples") && msg.contains("tick 4"), "{msg}");
    // Through DaqPlant: the end is fail-safe.
    let mut p = DaqPlant::new(
        ReplayDaq::from_reader(text.as_bytes(), "rec.csv", &cfg).unwrap(),
        &cfg,
    )
    .unwrap();
    p.activate().unwrap();
    let y = p.read(2).unwrap(); // a gap skips rows
    assert!((y.rel_disp_m - 5.6 / 40.0).abs() < 1e-12);
    p.write(
        2,
        ValveInput {
            u_i_v: 0.5,
            u_e_v: 0.0,
        },
        0.0,
    )
    .unwrap();
    assert_eq!(p.read(4).unwrap_err().kind(), ErrorKind::EndOfData);
    assert_eq!(p.mode(), Mode::Inactive);
    assert_eq!(
        *p.backend().outputs(),
        Calibration::new(&cfg).unwrap().safe_outputs()
    );
}

#[test]
fn replay_of_si_columns_gives_back_the_recorded_si_values() {
    let cfg = with_pressure();
    let text = si_recording(20);
    let mut p = DaqPlant::new(
        ReplayDaq::from_reader(text.as_bytes(), "samples.csv", &cfg).unwrap(),
        &cfg,
    )
    .unwrap();
    assert_eq!(
        p.backend().data().columns,
        [
            Some("seat_acc_m_s2"),
            Some("floor_acc_m_s2"),
            Some("rel_disp_m"),
            Some("p_as_pa")
        ]
    );
    for (k, line) in text.lines().skip(1).enumerate() {
        let f: Vec<f64> = line.split(',').map(|x| x.parse().unwrap()).collect();
        let y = p.read(k as u64).unwrap();
        let close = |a: f64, b: f64| (a - b).abs() <= 1e-9 * b.abs().max(1.0);
        assert!(close(y.platform_acc_m_s2, f[2]) && close(y.seat_acc_m_s2, f[3]));
        assert!(close(y.rel_disp_m, f[4]) && close(y.p_as_pa.unwrap(), f[6]));
    }
}

fn replay_err(text: &str, cfg: &DaqConfig) -> DaqError {
    ReplayDaq::from_reader(text.as_bytes(), "bad.csv", cfg).unwrap_err()
}

#[test]
fn replay_file_errors_name_line_column_and_what_is_allowed() {
    let cfg = DaqConfig::default();
    let with_p = with_pressure();
    let h = "t_s,seat_acc_v,platform_acc_v,position_v\n";
    let cases: Vec<(String, &DaqConfig, Vec<&str>)> = vec![
        (String::new(), &cfg, vec!["bad.csv", "empty file"]),
        (h.to_string(), &cfg, vec!["no data rows"]),
        (
            "seat_acc_v,platform_acc_v,position_v\n1,1,1\n".into(),
            &cfg,
            vec!["line 1", "'t_s'"],
        ),
        (
            "t_s,seat_acc_v,position_v\n0,1,1\n".into(),
            &cfg,
            vec!["line 1", "platform_acc_v", "floor_acc_m_s2"],
        ),
        (
            "t_s,seat_acc_v,seat_acc_m_s2,platform_acc_v,position_v\n0,1,1,1,1\n".into(),
            &cfg,
            vec!["both"],
        ),
        (
            "t_s,t_s,seat_acc_v,platform_acc_v,position_v\n0,0,1,1,1\n".into(),
            &cfg,
            vec!["more than once"],
        ),
        (
            format!("{h}0,1,1,5\n0.001,nan,1,5\n"),
            &cfg,
            vec!["line 3", "'seat_acc_v'", "'nan'", "finite"],
        ),
        (
            format!("{h}0,1,1,5\n0.001,1,abc,5\n"),
            &cfg,
            vec!["line 3", "'platform_acc_v'", "'abc'"],
        ),
        (
            format!("{h}0,1,1,5\n0.002,1,1,5\n"),
            &cfg,
            vec!["line 3", "'t_s'", "step", "1000 Hz"],
        ),
        (
            format!("{h}0,1,1,5\n0,1,1,5\n"),
            &cfg,
            vec!["line 3", "'t_s'"],
        ),
        (
            format!("{h}0,1,1,10.5\n"),
            &cfg,
            vec!["line 2", "'position_v'", "range_v [0, 10]"],
        ),
        (
            format!("{h}0,1,1\n"),
            &cfg,
            vec!["line 2", "'position_v'", "missing"],
        ),
        (
            format!("{h}0,1,1,5\n"),
            &with_p,
            vec!["line 1", "pressure_v", "p_as_pa"],
        ),
        (
            "t_s,seat_acc_m_s2,floor_acc_m_s2,rel_disp_m\n0,1,1,0.3\n".into(),
            &cfg,
            vec!["line 2", "'rel_disp_m'", "= 12 V", "range_v"],
        ),
    ];
    for (text, c, want) in cases {
        let e = replay_err(&text, c);
        assert_eq!(e.kind(), ErrorKind::Config, "{text:?}: {e}");
        let msg = e.to_string();
        assert!(!msg.contains('\n'), "not one line: {msg}");
        for w in want {
            assert!(msg.contains(w), "{text:?}: {msg:?} lacks {w:?}");
        }
    }
    // Extra columns are fine, and a BOM in front of the header too.
    let ok = "\u{feff}t_s,x,seat_acc_v,platform_acc_v,position_v,y\n0,a,1,1,5,b\n";
    assert_eq!(
        ReplayDaq::from_reader(ok.as_bytes(), "ok.csv", &cfg)
            .unwrap()
            .len(),
        1
    );
}

#[test]
fn replay_missing_file_names_the_path() {
    let e = ReplayDaq::open(
        std::path::Path::new("/nonexistent/rig.csv"),
        &DaqConfig::default(),
    )
    .unwrap_err();
    assert_eq!(e.kind(), ErrorKind::Device);
    assert!(e.to_string().contains("/nonexistent/rig.csv"), "{e}");
}

/// An endless recording stops at the row limit with a clear error, not memory exhaustion.
#[test]
fn replay_stops_at_the_row_limit() {
    struct Endless {
        k: u64,
        line: Vec<u8>,
        pos: usize,
    }
    impl std::io::Read for Endless {
        fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
            if self.pos == self.line.len() {
                self.line = if self.k == 0 {
                    b"t_s,seat_acc_v,platform_acc_v,position_v\n".to_vec()
                } else {
                    format!("{},0,0,5\n", (self.k - 1) as f64 * 1e-3).into_bytes()
                };
                self.k += 1;
                self.pos = 0;
            }
            let n = buf.len().min(self.line.len() - self.pos);
            buf[..n].copy_from_slice(&self.line[self.pos..self.pos + n]);
            self.pos += n;
            Ok(n)
        }
    }
    let r = Endless {
        k: 0,
        line: Vec::new(),
        pos: 0,
    };
    let e = ReplayDaq::from_reader(r, "endless", &DaqConfig::default()).unwrap_err();
    assert!(
        e.to_string()
            .contains(&format!("more than {REPLAY_MAX_ROWS} data rows")),
        "{e}"
    );
}

proptest! {
    #![proptest_config(ProptestConfig {
        cases: 512,
        failure_persistence: None,
        ..ProptestConfig::default()
    })]

    #[test]
    fn replay_parser_never_panics_on_random_bytes(bytes in proptest::collection::vec(any::<u8>(), 0..600)) {
        let cal = Calibration::new(&DaqConfig::default()).unwrap();
        let _ = read_replay_csv(&bytes[..], "<random>", &cal);
    }

    #[test]
    fn replay_parser_never_panics_on_random_rows(
        rows in proptest::collection::vec(
            proptest::collection::vec(
                prop_oneof![
                    Just("t_s".to_string()),
                    Just("seat_acc_v".to_string()),
                    Just("platform_acc_v".to_string()),
                    Just("position_v".to_string()),
                    Just("rel_disp_m".to_string()),
                    Just("p_as_pa".to_string()),
                    Just("0.001".to_string()),
                    Just("5".to_string()),
                    Just("-1e308".to_string()),
                    Just("inf".to_string()),
                    Just("\"".to_string()),
                    Just(String::new()),
                    any::<f64>().prop_map(|v| v.to_string()),
                    "[ -~]{0,6}",
                ],
                0..7,
            ),
            0..12,
        ),
        pressure in any::<bool>(),
    ) {
        let mut cfg = DaqConfig::default();
        if pressure {
            cfg.pressure = Some(PressureChannel::default());
        }
        let cal = Calibration::new(&cfg).unwrap();
        let text: String = rows.iter().map(|r| r.join(",") + "\n").collect();
        if let Err(e) = read_replay_csv(text.as_bytes(), "<random>", &cal) {
            prop_assert!(!e.to_string().contains('\n'));
        }
    }
}

// ---------------------------------------------------------------------------------------
// Calibration.

#[test]
fn calibration_maps_valves_shaker_and_sensors_both_ways() {
    let cfg = odd_config();
    let cal = Calibration::new(&cfg).unwrap();
    // Inverted exhaust valve: command 0 → 10 V (closed), 2 V command → 2 V (full).
    let raw = cal
        .outputs_to_raw(&SiOutputs {
            u_i_v: 0.5,
            u_e_v: 1.0,
            shaker_m_s2: 2.0,
        })
        .unwrap();
    assert!((raw[OutputChannel::InletValve] - 5.0).abs() < 1e-12);
    assert!((raw[OutputChannel::ExhaustValve] - 6.0).abs() < 1e-12);
    assert!((raw[OutputChannel::Shaker] - 0.0).abs() < 1e-12);
    let safe = cal.safe_outputs();
    assert_eq!(safe.volts, [0.0, 10.0, 0.5]);
    assert_eq!(cal.valve_command_max_v(), 1.0);
    // Sensors: V = offset + gain·SI.
    let si = SiInputs {
        seat_acc_m_s2: 2.0,
        platform_acc_m_s2: -3.0,
        rel_disp_m: 0.135,
        p_as_pa: Some(5e5),
    };
    let v = cal.si_to_inputs(&si);
    assert!((v[InputChannel::SeatAcc] - (1.0 - 0.4)).abs() < 1e-12);
    assert!((v[InputChannel::PlatformAcc] + 0.3).abs() < 1e-12);
    assert!((v[InputChannel::Position] - (-1.0 + 5.4)).abs() < 1e-12);
    assert!((v[InputChannel::Pressure] - 5.0).abs() < 1e-12);
    let back = cal.inputs_to_si(&v);
    assert!((back.seat_acc_m_s2 - 2.0).abs() < 1e-12 && (back.p_as_pa.unwrap() - 5e5).abs() < 1e-6);
    // Without a pressure transducer the SI pressure is None.
    let plain = Calibration::new(&DaqConfig::default()).unwrap();
    assert_eq!(plain.inputs_to_si(&RawInputs::default()).p_as_pa, None);
    assert!(!plain.has_input(InputChannel::Pressure));
}

#[test]
fn quantizer_rounds_to_the_nearest_code_and_saturates() {
    let q = Quantizer::new([-10.0, 10.0], 16);
    assert_eq!(q.maxdata, 65535);
    assert_eq!(q.code(-10.0), 0);
    assert_eq!(q.code(10.0), 65535);
    assert_eq!(q.code(1e9), 65535);
    assert_eq!(q.code(f64::NAN), 0);
    assert_eq!(q.quantize(-11.0), (-10.0, true));
    let (v, railed) = q.quantize(1.0);
    assert!((v - 1.0).abs() <= q.lsb_v() / 2.0 && !railed);
}

// ---------------------------------------------------------------------------------------
// [daq] config.

/// The example of the `daq` config module docs.
const EXAMPLE: &str = r#"
[plant]
mass_kg = 80.0

[daq]
rel_vel_filter_tau_s = 0.002

[daq.seat_acc]
channel = 0
range_v = [-10.0, 10.0]
aref = "diff"
gain_v_per_m_s2 = 0.1
offset_v = 0.0

[daq.platform_acc]
channel = 1
gain_v_per_m_s2 = 0.1

[daq.position]
channel = 2
range_v = [0.0, 10.0]
gain_v_per_m = 40.0

[daq.pressure]
channel = 3
range_v = [0.0, 10.0]
gain_v_per_pa = 1e-5

[daq.inlet_valve]
channel = 0
range_v = [0.0, 10.0]
command_max_v = 1.0
closed_v = 0.0
full_v = 10.0

[daq.exhaust_valve]
channel = 1

[daq.shaker]
channel = 2
range_v = [-10.0, 10.0]
gain_v_per_m_s2 = 0.5

[daq.sim]
adc_bits = 16
dac_bits = 16
noise_v_rms = 0.0
seed = 0

[daq.replay]
path = "rig-run-3.csv"

[daq.comedi]
device = "/dev/comedi0"
ai_subdevice = 0
ao_subdevice = 1
"#;

#[test]
fn config_example_and_defaults_are_valid() {
    DaqConfig::default().validate().unwrap();
    assert_eq!(DaqConfig::from_toml_str("").unwrap(), DaqConfig::default());
    let c = DaqConfig::from_toml_str(EXAMPLE).unwrap();
    assert_eq!(c.seat_acc.aref, Aref::Diff);
    assert_eq!(c.pressure, Some(PressureChannel::default()));
    assert_eq!(c.replay.path.as_deref(), Some("rig-run-3.csv"));
    let c = DaqConfig::from_toml_str("[daq.pressure]\n").unwrap();
    assert_eq!(
        c.pressure,
        Some(PressureChannel::default()),
        "an empty table fits the default transducer"
    );
}

#[test]
fn config_bad_values_name_the_field_value_and_range() {
    let cases = [
        (
            "[daq.seat_acc]\ngain_v_per_m_s2 = 0.0",
            "daq.seat_acc.gain_v_per_m_s2",
            "0",
        ),
        (
            "[daq.platform_acc]\ngain_v_per_m_s2 = nan",
            "daq.platform_acc.gain_v_per_m_s2",
            "NaN",
        ),
        (
            "[daq.position]\nrange_v = [5.0, 1.0]",
            "daq.position.range_v",
            "[5, 1]",
        ),
        (
            "[daq.position]\nrange_v = [0.0, inf]",
            "daq.position.range_v",
            "[0, inf]",
        ),
        ("[daq.shaker]\noffset_v = 12.0", "daq.shaker.offset_v", "12"),
        (
            "[daq.inlet_valve]\nfull_v = 0.0",
            "daq.inlet_valve.full_v",
            "0",
        ),
        (
            "[daq.exhaust_valve]\nclosed_v = -1.0",
            "daq.exhaust_valve.closed_v",
            "-1",
        ),
        (
            "[daq.inlet_valve]\ncommand_max_v = nan",
            "daq.inlet_valve.command_max_v",
            "NaN",
        ),
        (
            "[daq]\nrel_vel_filter_tau_s = -1",
            "daq.rel_vel_filter_tau_s",
            "-1",
        ),
        ("[daq.sim]\nadc_bits = 40", "daq.sim.adc_bits", "40"),
        ("[daq.sim]\nnoise_v_rms = inf", "daq.sim.noise_v_rms", "inf"),
        (
            "[daq.platform_acc]\nchannel = 0",
            "daq.platform_acc.channel",
            "0",
        ),
        ("[daq.shaker]\nchannel = 0", "daq.shaker.channel", "0"),
        (
            "[daq.seat_acc]\nchannel = 5000",
            "daq.seat_acc.channel",
            "5000",
        ),
        ("[daq.comedi]\ndevice = \"\"", "daq.comedi.device", "\"\""),
        (
            "[daq.comedi]\nao_subdevice = 300",
            "daq.comedi.ao_subdevice",
            "300",
        ),
        (
            "[daq.pressure]\ngain_v_per_pa = 1.0",
            "daq.pressure.gain_v_per_pa",
            "1",
        ),
        ("[daq.replay]\npath = \" \"", "daq.replay.path", "\" \""),
        ("[daq.seat_acc]\nchannel = -1", "daq.seat_acc.channel", "-1"),
        (
            "[daq.seat_acc]\nrange_v = [1.0]",
            "daq.seat_acc.range_v",
            "[1.0]",
        ),
        (
            "[daq.shaker]\ngain_v_per_m_s2 = \"x\"",
            "daq.shaker.gain_v_per_m_s2",
            "\"x\"",
        ),
        (
            "[daq.seat_acc]\naref = \"floating\"",
            "daq.seat_acc.aref",
            "\"floating\"",
        ),
    ];
    for (text, field, value) in cases {
        let e = DaqConfig::from_toml_str(text).unwrap_err();
        assert_eq!(e.field, field, "{text:?}: {e}");
        assert_eq!(e.value, value, "{text:?}: {e}");
        let msg = e.to_string();
        assert!(
            msg.contains(field) && !msg.contains('\n') && !e.allowed.is_empty(),
            "{msg}"
        );
        // The same error reaches every backend's constructor as a Config error.
        if let Ok(v) = toml::from_str::<toml::Table>(text)
            && let Some(t) = v.get("daq")
            && let Ok(cfg) = t.clone().try_into::<DaqConfig>()
        {
            let e = SimDaq::new(PlantParams::default(), &cfg).unwrap_err();
            assert_eq!(e.kind(), ErrorKind::Config);
            assert!(e.to_string().contains(field));
        }
    }
}

#[test]
fn config_unknown_keys_are_rejected() {
    for (text, field, key) in [
        ("[daq]\nfoo = 1", "daq", "foo"),
        ("[daq.sim]\nbogus = 2", "daq.sim", "bogus"),
        ("[daq.seat_acc]\ngain = 0.1", "daq.seat_acc", "gain"),
        ("[daq.pressure]\nunits = \"bar\"", "daq.pressure", "units"),
    ] {
        let e = DaqConfig::from_toml_str(text).unwrap_err();
        assert_eq!(e.field, field, "{text:?}: {e}");
        let msg = e.to_string();
        assert!(
            msg.contains("unknown field") && msg.contains(key) && !msg.contains('\n'),
            "{msg}"
        );
    }
    let e = DaqConfig::from_toml_str("[daq\n").unwrap_err();
    assert!(e.to_string().contains("line 1"), "{e}");
}

// ---------------------------------------------------------------------------------------
// Comedi (feature `comedi`): the boundary that runs without a card.

#[cfg(feature = "comedi")]
mod comedi {
    use super::*;
    use seat_plant::daq::comedi::{
        OorBehavior, from_phys, set_global_oor_behavior, strerror, to_phys,
    };
    use std::sync::Mutex;

    /// libcomedi's out-of-range behaviour is process-wide: the tests that touch it take turns.
    static OOR: Mutex<()> = Mutex::new(());

    fn open(device: &str) -> DaqError {
        let _g = OOR.lock().unwrap_or_else(|e| e.into_inner());
        let mut cfg = DaqConfig::default();
        cfg.comedi.device = device.into();
        ComediDaq::open(&cfg).unwrap_err()
    }

    #[test]
    fn missing_device_is_a_device_error_naming_the_path_and_comedis_message() {
        let path = "/dev/comedi-does-not-exist";
        let e = open(path);
        assert_eq!(e.kind(), ErrorKind::Device);
        let msg = e.to_string();
        assert!(msg.contains(path), "{msg}");
        assert!(msg.contains("comedi_open"), "{msg}");
        assert!(msg.contains(&strerror(libc::ENOENT)), "{msg}");
        assert!(!msg.contains('\n'), "{msg}");
    }

    #[test]
    fn a_file_that_is_not_a_comedi_device_is_refused() {
        let e = open("/dev/null");
        assert_eq!(e.kind(), ErrorKind::Device);
        assert!(e.to_string().contains("/dev/null"), "{e}");
    }

    #[test]
    fn comedi_strerror_gives_messages() {
        assert!(!strerror(libc::ENOENT).is_empty());
        assert!(!strerror(0x1000 + 3).is_empty(), "EINVAL_SUBD");
    }

    /// libcomedi's range-table conversion on hand-made ranges, no card needed: the
    /// simulated card's `Quantizer` does the same arithmetic, `comedi_from_phys` clamps
    /// silently (why the backend range-checks first), and the out-of-range behaviour
    /// turns the end codes into NaN or numbers.
    #[test]
    fn range_conversions_match_the_quantizer_and_the_oor_behaviour() {
        let _g = OOR.lock().unwrap_or_else(|e| e.into_inner());
        set_global_oor_behavior(OorBehavior::Number);
        for (range, bits) in [
            ([-10.0, 10.0], 16),
            ([0.0, 5.0], 12),
            ([-0.05, 0.05], 16),
            ([0.0, 10.0], 18),
        ] {
            let q = Quantizer::new(range, bits);
            let span = range[1] - range[0];
            for code in (0..=q.maxdata).step_by(97).chain([q.maxdata]) {
                let c = to_phys(code, range[0], range[1], q.maxdata);
                assert!(
                    (c - q.volts(code)).abs() <= 1e-12 * span,
                    "{range:?} code {code}: comedi {c}, ours {}",
                    q.volts(code)
                );
            }
            for i in -50..=1050 {
                let v = range[0] + span * f64::from(i) / 1000.0 + span * 1.234e-7;
                let c = from_phys(v, range[0], range[1], q.maxdata);
                assert_eq!(
                    c,
                    q.code(v),
                    "{range:?} {v} V: comedi code {c}, ours {}",
                    q.code(v)
                );
                // Round trip through comedi within one LSB inside the range.
                if (range[0]..=range[1]).contains(&v) {
                    let back = to_phys(c, range[0], range[1], q.maxdata);
                    assert!((back - v).abs() <= q.lsb_v() / 2.0 * (1.0 + 1e-9));
                }
            }
            // Silent clamping of comedi_from_phys.
            assert_eq!(
                from_phys(range[1] + 1.0, range[0], range[1], q.maxdata),
                q.maxdata
            );
            assert_eq!(from_phys(range[0] - 1.0, range[0], range[1], q.maxdata), 0);
        }
        let prev = set_global_oor_behavior(OorBehavior::Nan);
        assert_eq!(prev, OorBehavior::Number);
        assert!(to_phys(0, -10.0, 10.0, 65535).is_nan());
        assert!(to_phys(65535, -10.0, 10.0, 65535).is_nan());
        assert!(to_phys(1, -10.0, 10.0, 65535).is_finite());
        set_global_oor_behavior(OorBehavior::Number);
        assert_eq!(to_phys(0, -10.0, 10.0, 65535), -10.0);
        assert_eq!(to_phys(65535, -10.0, 10.0, 65535), 10.0);
    }

    /// On the rig: the whole suite against a real card. `SEAT_DAQ_CONFIG` names a TOML
    /// file with the rig's `[daq]` table (default: the built-in map on /dev/comedi0).
    /// The suite drives the outputs only with the safe values.
    fn make_card() -> Harness<ComediDaq> {
        let _g = OOR.lock().unwrap_or_else(|e| e.into_inner());
        let cfg = match std::env::var("SEAT_DAQ_CONFIG") {
            Ok(path) => DaqConfig::from_toml_str(&std::fs::read_to_string(&path).unwrap()).unwrap(),
            Err(_) => DaqConfig::default(),
        };
        let daq = ComediDaq::open(&cfg).unwrap();
        let cal = Calibration::new(&cfg).unwrap();
        let lsb = |r: [f64; 2], maxdata: u32| (r[1] - r[0]) / f64::from(maxdata);
        Harness {
            adc_lsb_v: InputChannel::ALL.map(|ch| {
                match (daq.input_card_range_v(ch), daq.input_maxdata(ch)) {
                    (Some(r), Some(m)) => lsb(r, m),
                    _ => 0.0,
                }
            }),
            dac_lsb_v: OutputChannel::ALL
                .map(|ch| lsb(daq.output_card_range_v(ch), daq.output_maxdata(ch))),
            daq,
            cal,
            cfg,
            exercise: SiOutputs::default(),
            ticks: u64::MAX,
        }
    }

    conformance!(
        #[ignore = "needs a Comedi card: SEAT_DAQ_CONFIG=rig.toml cargo test -p seat-plant --features comedi --test daq_conformance comedi::card -- --ignored --test-threads 1"]
        card,
        make_card
    );
}
