//! Microbenchmarks of the 1 ms hot path: one plant step (Bogacki–Shampine, 3 stages),
//! one control law evaluation, one Wk filter sample. `cargo bench -p seat-tools`.

use criterion::{Criterion, criterion_group, criterion_main};
use seat_controller::{ControlLaw, LawParams, Measurement};
use seat_metrics::WkFilter;
use seat_plant::model::ValveInput;
use seat_plant::params::PlantParams;
use seat_plant::seat::Seat;
use seat_plant::tick::TickRules;
use std::hint::black_box;

fn plant_step(c: &mut Criterion) {
    let mut seat = Seat::new(PlantParams::default());
    let mut k = 0u64;
    c.bench_function("plant_step", |b| {
        b.iter(|| {
            k += 1;
            let f = (k as f64 * 0.0123).sin();
            let u = ValveInput {
                u_i_v: 0.1 * f.max(0.0),
                u_e_v: 0.1 * (-f).max(0.0),
            };
            if seat.step(black_box(u), f, f).is_err() {
                seat = Seat::new(PlantParams::default());
            }
            black_box(seat.sensors())
        })
    });
}

fn control_law(c: &mut Criterion) {
    let mut law = ControlLaw::new(LawParams::default());
    let mut x = 0.0f64;
    c.bench_function("control_law", |b| {
        b.iter(|| {
            x += 1e-3;
            law.compute(black_box(&Measurement {
                seat_acc_m_s2: x.sin(),
                rel_vel_m_s: 0.01,
                rel_disp_m: 0.13,
                p_as_pa: 2.0e5,
            }))
        })
    });
}

fn wk_filter(c: &mut Criterion) {
    let mut wk = WkFilter::new(1000.0);
    let mut x = 0.0f64;
    c.bench_function("wk_filter_sample", |b| {
        b.iter(|| {
            x += 1e-3;
            wk.process(black_box(x.sin()))
        })
    });
}

/// The whole in-process loop (Φ, h, g per tick) over 10 s of EM3: ticks per second,
/// against the target of 2000 × real time (2 M ticks/s) on one core.
fn in_process_loop(c: &mut Criterion) {
    let spec = seat_plant::excitation::SignalSpec::by_name("EM3").unwrap();
    let floor = seat_plant::excitation::Excitation::generate(&spec, 1, 1000.0, 10_001).unwrap();
    let plant = PlantParams::default();
    let law = LawParams::default();
    let mut g = c.benchmark_group("in_process");
    g.throughput(criterion::Throughput::Elements(floor.len() as u64));
    g.sample_size(20);
    g.bench_function("em3_10s_active", |b| {
        b.iter(|| {
            let mut last = 0.0;
            seat_tools::sim::run_loop(
                &plant,
                &law,
                black_box(&floor),
                TickRules::with_delay(0),
                |v| last = v.seat.sensors().rel_disp_m,
            )
            .unwrap();
            black_box(last)
        })
    });
    g.finish();
}

criterion_group!(micro, plant_step, control_law, wk_filter, in_process_loop);
criterion_main!(micro);
