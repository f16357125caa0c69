//! Each cause faked with synthetic ticks, and the edge cases of the rules.

use super::*;
use seat_run::host::{LatenessRing, NoProbe};

const T0: u64 = 1_000_000_000;
const US: u64 = 1_000;

/// A tick k whose plant woke `late_ns` after t_k, published 10 µs later, and whose
/// command (if `ctl_ns` is Some) was published `ctl_ns` after the sensors.
fn tick(k: u64, late_ns: u64, ctl_ns: Option<u64>, flags: u32) -> TickTimes {
    let scheduled_ns = T0 + k * TICK_NS;
    let wake_ns = scheduled_ns + late_ns;
    let publish_ns = wake_ns + 10 * US;
    TickTimes {
        seq: k,
        scheduled_ns,
        wake_ns,
        publish_ns,
        flags,
        command: ctl_ns.map(|c| CommandTimes {
            receive_ns: publish_ns + c / 2,
            wake_ns: publish_ns + c / 4,
            publish_ns: publish_ns + c,
            ..Default::default()
        }),
        ..Default::default()
    }
}

fn on_time(k: u64) -> TickTimes {
    tick(k, 2 * US, Some(60 * US), 0)
}

/// Runs ticks 0..n: `special(k)` overrides tick k; the probe is late `probe(k)` ns.
fn run(
    n: u64,
    delay: u32,
    special: impl Fn(u64) -> Option<TickTimes>,
    probe: impl Fn(u64) -> Option<u64>,
) -> AttributionReport {
    let ring = LatenessRing::new(4096);
    for k in 0..n {
        if let Some(l) = probe(k) {
            ring.put(k, l);
        }
    }
    let mut a = Attribution::new(delay);
    for k in 0..n {
        a.push(special(k).unwrap_or_else(|| on_time(k)), &ring);
    }
    a.finish(&ring)
}

fn only(cause: Cause, n: u64) -> ByCause {
    let mut b = ByCause::default();
    b.add(cause, n);
    b
}

/// Tick 10's plant published `late` late; tick 11 missed u_10.
fn plant_late_at_10(late: u64) -> impl Fn(u64) -> Option<TickTimes> {
    move |k| match k {
        10 => Some(tick(10, late, Some(60 * US), 0)),
        11 => Some(tick(11, 2 * US, Some(60 * US), STATUS_DEADLINE_MISS)),
        _ => None,
    }
}

#[test]
fn host_when_the_probe_was_late_in_the_same_tick() {
    let r = run(100, 0, plant_late_at_10(700 * US), |k| {
        Some(if k == 10 { 360 * US } else { 3 * US })
    });
    assert_eq!(r.deadline_misses_by_cause, only(Cause::Host, 1));
    assert_eq!(r.ticks, 100);
}

#[test]
fn plant_when_the_probe_was_on_time_or_only_a_little_late() {
    // P = 710 µs; the probe's 350 µs is less than half of it.
    let r = run(100, 0, plant_late_at_10(700 * US), |k| {
        Some(if k == 10 { 350 * US } else { 3 * US })
    });
    assert_eq!(r.deadline_misses_by_cause, only(Cause::Plant, 1));
    assert_eq!(r.misses_without_probe, 0);
}

#[test]
fn plant_when_the_probe_has_no_sample_for_the_tick() {
    let r = run(100, 0, plant_late_at_10(700 * US), |k| {
        (k != 10).then_some(3 * US)
    });
    assert_eq!(r.deadline_misses_by_cause, only(Cause::Plant, 1));
    assert_eq!(r.misses_without_probe, 1);
    let r = {
        let mut a = Attribution::new(0);
        let s = plant_late_at_10(700 * US);
        for k in 0..20 {
            a.push(s(k).unwrap_or_else(|| on_time(k)), &NoProbe);
        }
        a.finish(&NoProbe)
    };
    assert_eq!(r.deadline_misses_by_cause, only(Cause::Plant, 1));
}

#[test]
fn plant_threshold_is_half_the_window() {
    // P = 490 + 10 = 500 µs is not late (P > W/2 is); the controller's 60 µs neither.
    let r = run(100, 0, plant_late_at_10(490 * US), |_| Some(0));
    assert_eq!(r.deadline_misses_by_cause, only(Cause::Loop, 1));
    let r = run(100, 0, plant_late_at_10(491 * US), |_| Some(0));
    assert_eq!(r.deadline_misses_by_cause, only(Cause::Plant, 1));
}

#[test]
fn controller_when_it_used_more_than_half_its_slack() {
    // P = 110 µs: the controller had 890 µs; 446 µs is more than half.
    let s = |ctl| {
        move |k| match k {
            10 => Some(tick(10, 100 * US, Some(ctl), 0)),
            11 => Some(tick(11, 0, Some(60 * US), STATUS_DEADLINE_MISS)),
            _ => None,
        }
    };
    let r = run(100, 0, s(446 * US), |_| Some(0));
    assert_eq!(r.deadline_misses_by_cause, only(Cause::Controller, 1));
    // 445 µs is exactly half: not late; nobody was, so the loop itself.
    let r = run(100, 0, s(445 * US), |_| Some(0));
    assert_eq!(r.deadline_misses_by_cause, only(Cause::Loop, 1));
}

#[test]
fn controller_when_it_never_answered() {
    let s = |k| match k {
        10 => Some(tick(10, 2 * US, None, 0)),
        11 => Some(tick(11, 2 * US, Some(60 * US), STATUS_DEADLINE_MISS)),
        _ => None,
    };
    let r = run(100, 0, s, |_| Some(0));
    assert_eq!(r.deadline_misses_by_cause, only(Cause::Controller, 1));
}

#[test]
fn a_command_of_an_older_seq_is_no_answer() {
    let mut tele = Telemetry {
        seq: 10,
        scheduled_ns: T0 + 10 * TICK_NS,
        wake_ns: T0 + 10 * TICK_NS + 1000,
        publish_ns: T0 + 10 * TICK_NS + 5000,
        ..Default::default()
    };
    let old = CommandSample {
        seq: 9,
        publish_ns: T0 + 10 * TICK_NS + 9000,
        ..Default::default()
    };
    assert_eq!(TickTimes::from_wire(&tele, Some(&old)).command, None);
    let placeholder = CommandSample::default();
    tele.seq = 0;
    assert_eq!(
        TickTimes::from_wire(&tele, Some(&placeholder)).command,
        None
    );
    tele.seq = 10;
    let ok = CommandSample { seq: 10, ..old };
    let t10 = TickTimes::from_wire(&tele, Some(&ok));
    let row = seat_run::record::Row {
        telemetry: tele,
        command: CommandSample::default(),
    };
    assert_eq!(TickTimes::from_row(&row).command, None);
    let row = seat_run::record::Row { command: ok, ..row };
    assert_eq!(TickTimes::from_row(&row), t10);
    assert_eq!(t10.command.map(|c| c.publish_ns), Some(ok.publish_ns));
    // In a run: the row of tick 10 carries u_9 → tick 11's miss is the controller's.
    let t10_old = TickTimes::from_wire(&tele, Some(&old));
    let s = move |k| match k {
        10 => Some(t10_old),
        11 => Some(tick(11, 2 * US, Some(60 * US), STATUS_DEADLINE_MISS)),
        _ => None,
    };
    let r = run(100, 0, s, |_| Some(0));
    assert_eq!(r.deadline_misses_by_cause, only(Cause::Controller, 1));
}

#[test]
fn loop_when_both_ends_were_on_time() {
    let s = |k| (k == 11).then(|| tick(11, 2 * US, Some(60 * US), STATUS_DEADLINE_MISS));
    let r = run(100, 0, s, |_| Some(0));
    assert_eq!(r.deadline_misses_by_cause, only(Cause::Loop, 1));
}

#[test]
fn unattributed_when_the_tick_it_depends_on_was_not_recorded() {
    let ring = LatenessRing::new(64);
    let mut a = Attribution::new(0);
    for k in (0..100).filter(|&k| k != 10) {
        let f = if k == 11 || k == 0 {
            STATUS_DEADLINE_MISS
        } else {
            0
        };
        a.push(tick(k, 2 * US, Some(60 * US), f), &ring);
    }
    let r = a.finish(&ring);
    // Tick 0 has no u_{−1}; tick 10 is a gap.
    assert_eq!(r.deadline_misses_by_cause, only(Cause::Unattributed, 2));
    assert_eq!(r.ticks, 99);
}

#[test]
fn lockstep_ticks_have_no_schedule_to_be_late_against() {
    let mut a = Attribution::new(0);
    for k in 0..10 {
        let mut t = tick(
            k,
            0,
            Some(10 * US),
            if k == 5 { STATUS_DEADLINE_MISS } else { 0 },
        );
        t.scheduled_ns = 0;
        a.push(t, &NoProbe);
    }
    let r = a.finish(&NoProbe);
    assert_eq!(r.deadline_misses_by_cause, only(Cause::Unattributed, 1));
}

#[test]
fn delay_shifts_the_tick_and_widens_the_window() {
    // d = 2: the miss at tick 13 is about u_10, window 3 ms; a plant 1.2 ms late at tick
    // 10 is not late against 3 ms, the controller's 1.5 ms of 1.79 ms left is.
    let s = |k| match k {
        10 => Some(tick(10, 1200 * US, Some(1500 * US), 0)),
        13 => Some(tick(13, 2 * US, Some(60 * US), STATUS_DEADLINE_MISS)),
        _ => None,
    };
    let r = run(100, 2, s, |_| Some(0));
    assert_eq!(r.deadline_misses_by_cause, only(Cause::Controller, 1));
    let s = |k| match k {
        10 => Some(tick(10, 1600 * US, Some(60 * US), 0)),
        13 => Some(tick(13, 2 * US, Some(60 * US), STATUS_DEADLINE_MISS)),
        _ => None,
    };
    let r = run(100, 2, s, |k| Some(if k == 10 { 1500 * US } else { 0 }));
    assert_eq!(r.deadline_misses_by_cause, only(Cause::Host, 1));
}

/// A plant stopped 20 ms at tick 100: ticks 100…119 publish late, catching up; every
/// tick 101…120 misses; 103… violate the budget, 106… are in the safe state.
fn stopped_plant(k: u64) -> Option<TickTimes> {
    let stall = 20 * TICK_NS;
    let flags = |k: u64| {
        let mut f = STATUS_DEADLINE_MISS;
        if k >= 103 {
            f |= STATUS_BUDGET_VIOLATION;
        }
        if k >= 106 {
            f |= STATUS_SAFE_STATE;
        }
        f
    };
    match k {
        100..=119 => Some(tick(
            k,
            stall - (k - 100) * TICK_NS + 10 * US,
            Some(60 * US),
            if k == 100 { 0 } else { flags(k) },
        )),
        120 => Some(tick(120, 2 * US, Some(60 * US), flags(120))),
        _ => None,
    }
}

#[test]
fn violations_and_episodes_inherit_the_streak_cause() {
    let r = run(300, 0, stopped_plant, |_| Some(2 * US));
    // Tick 120 misses u_119, whose sensors were still 1.02 ms late: all 20 the plant's.
    assert_eq!(r.deadline_misses_by_cause, only(Cause::Plant, 20));
    assert_eq!(r.budget_violations_by_cause, only(Cause::Plant, 18));
    assert_eq!(r.safe_state_ticks_by_cause, only(Cause::Plant, 15));
    assert_eq!(
        r.safe_state_episodes,
        vec![CausedEpisode {
            start_tick: 106,
            ticks: 15,
            cause: Cause::Plant
        }]
    );
    // The same stall seen by the probe: the machine's.
    let r = run(300, 0, stopped_plant, |k| {
        Some(if (100..120).contains(&k) {
            20 * TICK_NS - (k - 100) * TICK_NS
        } else {
            2 * US
        })
    });
    assert_eq!(r.deadline_misses_by_cause, only(Cause::Host, 20));
    assert_eq!(r.safe_state_episodes[0].cause, Cause::Host);
    assert_eq!(r.budget_violations_by_cause, only(Cause::Host, 18));
}

#[test]
fn a_violation_after_the_streak_takes_the_last_streak_cause() {
    let s = |k| match k {
        10 => Some(tick(10, 2 * US, None, 0)),
        11 => Some(tick(11, 2 * US, Some(60 * US), STATUS_DEADLINE_MISS)),
        12 => Some(tick(12, 2 * US, Some(60 * US), STATUS_BUDGET_VIOLATION)),
        20 => Some(tick(20, 2 * US, Some(60 * US), STATUS_BUDGET_VIOLATION)),
        _ => None,
    };
    let r = run(100, 0, s, |_| Some(0));
    assert_eq!(r.budget_violations_by_cause, only(Cause::Controller, 2));
    // With no streak ever: unattributed.
    let s = |k| (k == 5).then(|| tick(5, 2 * US, Some(60 * US), STATUS_BUDGET_VIOLATION));
    let r = run(100, 0, s, |_| Some(0));
    assert_eq!(r.budget_violations_by_cause, only(Cause::Unattributed, 1));
}

#[test]
fn the_probe_is_read_late_enough_to_have_passed_the_tick() {
    // The probe records tick 10 only after tick 11 was pushed: still found.
    let ring = LatenessRing::new(1024);
    let s = plant_late_at_10(700 * US);
    let mut a = Attribution::new(0);
    let n = DEFER_TICKS + 20;
    for k in 0..n {
        a.push(s(k).unwrap_or_else(|| on_time(k)), &ring);
        if k == 12 {
            ring.put(10, 600 * US);
        }
    }
    assert_eq!(a.report().deadline_misses_by_cause, only(Cause::Host, 1));
    // Out-of-order and repeated pushes are ignored.
    a.push(on_time(3), &ring);
    a.push(on_time(n - 1), &ring);
    assert_eq!(a.finish(&ring).ticks, n);
}

#[test]
fn a_long_gap_does_not_walk_every_missing_tick_or_lose_the_recorded_ones() {
    let mut a = Attribution::new(0);
    a.push(on_time(0), &NoProbe);
    a.push(
        tick(1, 700 * US, Some(60 * US), STATUS_DEADLINE_MISS),
        &NoProbe,
    );
    a.push(tick(1u64 << 40, 2 * US, Some(60 * US), 0), &NoProbe);
    let r = a.finish(&NoProbe);
    assert_eq!(r.ticks, 3);
    assert_eq!(r.deadline_misses_by_cause, only(Cause::Loop, 1));
}

#[test]
fn json_keys_and_markdown() {
    let r = run(300, 0, stopped_plant, |_| Some(2 * US));
    let v = serde_json::to_value(&r).unwrap();
    let m = &v["deadline_misses_by_cause"];
    for key in [
        "host",
        "host_steal",
        "host_other_process",
        "rig_contention",
        "plant",
        "plant_compute",
        "controller",
        "controller_compute",
        "loop",
        "unattributed",
    ] {
        assert!(m[key].is_u64(), "{key} in {m}");
    }
    assert_eq!(m["plant"], 20);
    assert_eq!(v["budget_violations_by_cause"]["plant"], 18);
    assert_eq!(v["safe_state_episodes"][0]["cause"], "plant");
    let md = r.markdown();
    assert!(
        md.contains("Of 20 deadline misses, 0 (0.0 %) were the machine's"),
        "{md}"
    );
    assert!(
        md.contains("the rig's own share is 20 (666.67 per 10,000 ticks)"),
        "{md}"
    );
    assert!(md.contains("20 the plant not running"), "{md}");
    assert!(
        md.contains("Safe-state episodes: 1 (15 ticks); 0 the machine's"),
        "{md}"
    );
    let quiet = run(100, 0, |_| None, |_| Some(0));
    assert!(quiet.markdown().contains("No deadline misses."));
}

#[test]
fn events_carry_the_evidence_of_the_sensor_tick() {
    // Tick 10's miss is about y_9, published 700 µs late with the probe on time.
    let s = |k| match k {
        9 => Some(tick(9, 700 * US, Some(60 * US), 0)),
        10 => Some(tick(10, 0, Some(60 * US), STATUS_DEADLINE_MISS)),
        _ => None,
    };
    let ring = LatenessRing::new(64);
    for k in 0..50 {
        ring.put(k, 5 * US);
    }
    let mut a = Attribution::new(0);
    for k in 0..50 {
        a.push(s(k).unwrap_or_else(|| on_time(k)), &ring);
    }
    a.flush(&ring);
    let e = a.take_events();
    assert_eq!(e.len(), 1, "{e:?}");
    assert_eq!(
        (e[0].tick, e[0].kind, e[0].cause),
        (10, EventKind::Miss, Cause::Plant)
    );
    assert_eq!(e[0].sensor_tick, Some(9));
    assert_eq!(e[0].plant_late_ns, Some(710 * US));
    assert_eq!(e[0].controller_ns, Some(60 * US));
    assert_eq!(e[0].probe_late_ns, Some(5 * US));
    assert!(a.take_events().is_empty());
    assert_eq!(
        a.finish(&ring).deadline_misses_by_cause,
        only(Cause::Plant, 1)
    );
}

/// A remote controller (issue 13): a command that never came, or came late while the
/// controller's own time (its clock alone) was short, is the link's; a controller that
/// used more than half its slack by its own clock is still the controller's.
#[test]
fn link_for_a_remote_controller() {
    let remote = |ctl: Option<u64>| {
        let ring = LatenessRing::new(4096);
        let mut a = Attribution::new(0);
        a.set_remote_controller(true);
        for k in 0..100 {
            let t = match k {
                10 => tick(10, 2 * US, ctl, 0),
                11 => tick(11, 2 * US, Some(60 * US), STATUS_DEADLINE_MISS),
                _ => on_time(k),
            };
            a.push(t, &ring);
        }
        a.finish(&ring)
    };
    assert_eq!(remote(None).deadline_misses_by_cause, only(Cause::Link, 1));
    assert_eq!(
        remote(Some(60 * US)).deadline_misses_by_cause,
        only(Cause::Link, 1)
    );
    // Own time c/2 = 500 µs > (1000 − 12) / 2 µs.
    assert_eq!(
        remote(Some(1000 * US)).deadline_misses_by_cause,
        only(Cause::Controller, 1)
    );
    // Locally the same never-answered tick is the controller's.
    let r = run(
        100,
        0,
        |k| {
            (k == 10).then(|| tick(10, 2 * US, None, 0)).or_else(|| {
                (k == 11).then(|| tick(11, 2 * US, Some(60 * US), STATUS_DEADLINE_MISS))
            })
        },
        |_| Some(0),
    );
    assert_eq!(r.deadline_misses_by_cause, only(Cause::Controller, 1));
}

mod death;
mod kernel_evidence;
