//! The kernel's evidence (issue 24): run-delay, steal, holders and the member's own
//! work, each faked with synthetic stamps, a synthetic `/proc/stat` sequence and a
//! synthetic holder scan.

use super::*;
use seat_run::host::holders::{Holder, Holders, Scan};
use seat_run::host::rig_cpu::{Reading, RigCpu, RigCpuRing, RigRole};
use seat_run::host::steal::{STEAL_SAMPLE_TICKS, StealRing, parse_steal};
use seat_run::host::{LateMember, ProbeLookup};

/// A machine: the probe's ring, steal per CPU, holder scans, the rig's clocks.
struct Machine {
    ring: LatenessRing,
    /// The witness of CPU 1 (the plant's in [`stamped`]).
    witness_1: LatenessRing,
    steal: StealRing,
    holders: Holders,
    rig: RigCpuRing,
}

impl ProbeLookup for Machine {
    fn lateness_ns(&self, k: u64) -> Option<u64> {
        self.ring.get(k)
    }
    fn lateness_on_cpu(&self, cpu: u32, k: u64) -> Option<u64> {
        (cpu == 1).then(|| self.witness_1.get(k)).flatten()
    }
    fn steal_jiffies(&self, cpu: u32, from: u64, to: u64) -> Option<u64> {
        self.steal.steal_jiffies(cpu, from, to)
    }
    fn holder(&self, cpu: u32, at_ns: u64, _m: LateMember) -> Option<Holder> {
        self.holders.holder(cpu, at_ns, 7)
    }
    fn other_holder(&self, cpu: u32, at_ns: u64) -> Option<Holder> {
        self.holders.other_holder(cpu, at_ns)
    }
    fn rig_cpu(&self, m: LateMember, cpu: Option<u32>, from_ns: u64, to_ns: u64) -> Option<RigCpu> {
        self.rig.others_ns(m.role(), cpu, from_ns, to_ns)
    }
}

/// A quiet machine of 2 CPUs over `n` ticks: the probe 2 µs late, no steal, no scan.
fn machine(n: u64) -> Machine {
    let m = Machine {
        ring: LatenessRing::new(4096),
        witness_1: LatenessRing::new(4096),
        steal: StealRing::new(),
        holders: Holders::default(),
        rig: RigCpuRing::new(4096, T0),
    };
    for k in 0..n {
        m.ring.put(k, 2 * US);
        m.witness_1.put(k, 3 * US);
    }
    m.steal_from(n, |_, _| 0);
    m
}

impl Machine {
    /// The probe's readings of the rig's clocks at every tick to `n`, read 3 µs after
    /// t_k: the bridge runs 20 µs a tick, the controller 30, and the excitation
    /// `excitation(k)` ns more in tick k; the bridge's metered threads `bridge_on(k)` ns
    /// more on CPU 0 (the other CPU: the plant runs on CPU 1).
    fn clocks(&self, n: u64, excitation: impl Fn(u64) -> u64, bridge_on_0: impl Fn(u64) -> u64) {
        let mut r = Reading::default();
        for k in 0..n {
            self.rig.put(k, T0 + k * TICK_NS + 3 * US, &r);
            r.sums[0] += 20 * US + bridge_on_0(k);
            r.metered += bridge_on_0(k);
            r.metered_on[0] += bridge_on_0(k);
            r.sums[2] += 30 * US;
            r.sums[3] += excitation(k);
        }
    }

    /// The probe's samples of `/proc/stat` from tick 0 to `n`, steal of CPU c at tick k
    /// `extra(c, k)` jiffies above its base, as the kernel prints them.
    fn steal_from(&self, n: u64, extra: impl Fn(u32, u64) -> u64) {
        let mut out = [0u64; 2];
        for k in (0..=n + 2 * STEAL_SAMPLE_TICKS).step_by(STEAL_SAMPLE_TICKS as usize) {
            let text = format!(
                "cpu  1 0 1 1 0 0 0 9 0 0\ncpu0 1 0 1 1 0 0 0 {} 0 0\ncpu1 1 0 1 1 0 0 0 {} 0 0\nintr 5\n",
                66 + extra(0, k),
                69 + extra(1, k)
            );
            assert_eq!(parse_steal(text.as_bytes(), &mut out), 2);
            self.steal.put(k, &out);
        }
    }

    /// A scan around tick `k` naming `name` on CPU 1 (`rig`: one of the rig's).
    fn scan(&self, k: u64, name: &str, rig: bool) {
        let mut per_cpu = std::collections::HashMap::new();
        per_cpu.insert(
            1,
            vec![
                Holder {
                    name: name.into(),
                    tid: 99,
                    rig,
                    cpu_ticks: 9,
                },
                Holder {
                    name: "plant[7]".into(),
                    tid: 7,
                    rig: true,
                    cpu_ticks: 1,
                },
            ],
        );
        let t = T0 + k * TICK_NS;
        self.holders.add(Scan {
            start_ns: t + 5_000_000,
            end_ns: t + 105_000_000,
            per_cpu,
        });
    }
}

/// Ticks stamped on CPU 1 with a run-delay growing 1 µs a tick, but `rd_ns` more at
/// tick 10 (and after); tick 10 published `late` late with a step of `step_ns`;
/// tick 11 misses u_10.
fn stamped(late: u64, rd_ns: u64, step_ns: u64) -> impl Fn(u64) -> TickTimes {
    move |k| {
        let mut t = match k {
            10 => tick(10, late, Some(60 * US), 0),
            11 => tick(11, 2 * US, Some(60 * US), STATUS_DEADLINE_MISS),
            _ => on_time(k),
        };
        t.cpu = 1;
        t.run_delay_ns = 1_000_000 + k * US + if k >= 10 { rd_ns } else { 0 };
        if k == 10 {
            t.step_ns = step_ns;
        }
        t
    }
}

fn attribute(n: u64, m: &Machine, t: impl Fn(u64) -> TickTimes) -> (AttributionReport, Vec<Event>) {
    let mut a = Attribution::new(0);
    for k in 0..n {
        a.push(t(k), m);
    }
    a.flush(m);
    let e = a.take_events();
    (a.finish(m), e)
}

#[test]
fn waiting_for_a_cpu_held_by_another_process_is_the_machines_and_named() {
    let m = machine(400);
    m.scan(12, "sh[4242]", false);
    let (r, e) = attribute(400, &m, stamped(3_000 * US, 2_900 * US, 10 * US));
    assert_eq!(r.deadline_misses_by_cause, only(Cause::HostOtherProcess, 1));
    assert_eq!(e[0].why.held_by.as_deref(), Some("sh[4242]"));
    assert_eq!(e[0].why.cpu, Some(1));
    // Counted from tick 8: tick 9 was on time (its stamp follows its publish).
    assert_eq!(e[0].why.run_delay_ns, Some(2_902 * US));
    assert_eq!(e[0].why.steal_jiffies, Some(0));
}

#[test]
fn waiting_for_a_cpu_held_by_the_rig_is_the_rigs() {
    let m = machine(400);
    m.scan(12, "bridge[5]/busy-inject", true);
    let (r, e) = attribute(400, &m, stamped(3_000 * US, 2_900 * US, 10 * US));
    assert_eq!(r.deadline_misses_by_cause, only(Cause::RigContention, 1));
    assert_eq!(e[0].why.held_by.as_deref(), Some("bridge[5]/busy-inject"));
}

#[test]
fn waiting_for_a_cpu_nobody_was_seen_on_goes_by_the_probe() {
    // No scan: the probe on time → against the rig; the probe late too → the machine.
    let m = machine(400);
    let (r, _) = attribute(400, &m, stamped(3_000 * US, 2_900 * US, 10 * US));
    assert_eq!(r.deadline_misses_by_cause, only(Cause::RigContention, 1));
    // Its own CPU's witness late too: it waited behind the same holder — no evidence.
    m.witness_1.put(10, 2_000 * US);
    let (r, _) = attribute(400, &m, stamped(3_000 * US, 2_900 * US, 10 * US));
    assert_eq!(r.deadline_misses_by_cause, only(Cause::RigContention, 1));
    m.ring.put(10, 2_000 * US);
    let (r, _) = attribute(400, &m, stamped(3_000 * US, 2_900 * US, 10 * US));
    assert_eq!(r.deadline_misses_by_cause, only(Cause::Host, 1));
}

/// The steal branch without a hypervisor: the synthetic `/proc/stat` sequence has CPU 1
/// lose 2 jiffies between the samples at ticks 10 and 20, CPU 0 nothing.
#[test]
fn a_stolen_vcpu_is_the_hypervisors() {
    let m = machine(400);
    m.steal_from(400, |c, k| if c == 1 && k >= 20 { 2 } else { 0 });
    // The plant was not waiting for a CPU (its vCPU was not running at all).
    let (r, e) = attribute(400, &m, stamped(3_000 * US, 0, 10 * US));
    assert_eq!(r.deadline_misses_by_cause, only(Cause::HostSteal, 1));
    assert_eq!(e[0].why.steal_jiffies, Some(2));
    // The same on CPU 0: not this member's CPU, so the plant's own.
    let m = machine(400);
    m.steal_from(400, |c, k| if c == 0 && k >= 20 { 2 } else { 0 });
    let (r, _) = attribute(400, &m, stamped(3_000 * US, 0, 10 * US));
    assert_eq!(r.deadline_misses_by_cause, only(Cause::Plant, 1));
}

#[test]
fn a_long_step_is_the_plants_compute_and_a_stopped_plant_its_own() {
    let m = machine(400);
    let (r, _) = attribute(400, &m, stamped(3_000 * US, 0, 2_000 * US));
    assert_eq!(r.deadline_misses_by_cause, only(Cause::PlantCompute, 1));
    // SIGSTOP: not runnable, not working, no steal, the probe on time.
    let (r, e) = attribute(400, &m, stamped(3_000 * US, 0, 10 * US));
    assert_eq!(r.deadline_misses_by_cause, only(Cause::Plant, 1));
    assert_eq!(e[0].why.run_delay_ns, Some(2 * US));
}

/// A late wake with no run-delay, no work and no steal, the probe (on the other CPU) on
/// time: the witness of the plant's own CPU decides — late too, that CPU ran no timer in
/// time (the host's); on time, the CPU was there and the plant did not take it.
#[test]
fn the_witness_of_the_members_cpu_tells_a_late_timer_from_a_stopped_member() {
    let m = machine(400);
    m.witness_1.put(10, 2_400 * US);
    let (r, e) = attribute(400, &m, stamped(3_000 * US, 0, 10 * US));
    assert_eq!(r.deadline_misses_by_cause, only(Cause::Host, 1));
    assert_eq!(e[0].why.witness_late_ns, Some(2_400 * US));
    // Late by less than half the plant's lateness: not the CPU's timers.
    m.witness_1.put(10, 1_000 * US);
    let (r, _) = attribute(400, &m, stamped(3_000 * US, 0, 10 * US));
    assert_eq!(r.deadline_misses_by_cause, only(Cause::Plant, 1));
    // The plant on CPU 0, which has no witness: the probe alone, on time.
    m.witness_1.put(10, 2_400 * US);
    let on_0 = |k: u64| {
        let mut t = stamped(3_000 * US, 0, 10 * US)(k);
        t.cpu = 0;
        t
    };
    let (r, e) = attribute(400, &m, on_0);
    assert_eq!(r.deadline_misses_by_cause, only(Cause::Plant, 1));
    assert_eq!(e[0].why.witness_late_ns, None);
    // Slept on CPU 1 (its stamp before the wait), woken there and run on CPU 0: its
    // timer was CPU 1's, whose witness was late too (a trace of such a miss: CPU 1
    // silent for 3 ms).
    let moved = |k: u64| {
        let mut t = stamped(3_000 * US, 0, 10 * US)(k);
        t.cpu = if k >= 10 { 0 } else { 1 };
        t
    };
    let (r, e) = attribute(400, &m, moved);
    assert_eq!(r.deadline_misses_by_cause, only(Cause::Host, 1));
    assert_eq!(e[0].why.witness_late_ns, Some(2_400 * US));
    assert_eq!(e[0].why.cpu, Some(0));
}

#[test]
fn a_catch_up_after_a_stall_takes_the_cause_of_the_stall() {
    // The plant waits 20 ms for its CPU at tick 100 (held by another process), then
    // catches up 100…119 without waiting again: all 20 misses are the holder's.
    let m = machine(500);
    m.scan(102, "rustc[77]", false);
    let t = |k: u64| {
        let mut t = stopped_plant(k).unwrap_or_else(|| on_time(k));
        t.cpu = 1;
        t.run_delay_ns = 1_000_000 + if k >= 100 { 20 * TICK_NS } else { 0 };
        t
    };
    let (r, e) = attribute(500, &m, t);
    assert_eq!(
        r.deadline_misses_by_cause,
        only(Cause::HostOtherProcess, 20)
    );
    assert_eq!(r.safe_state_ticks_by_cause.machine(), 15);
    assert!(
        e.iter()
            .all(|e| e.why.held_by.as_deref() == Some("rustc[77]")),
        "{e:?}"
    );
}

#[test]
fn a_wait_begun_just_after_an_on_time_publish_is_the_next_ticks() {
    // Tick 10 published on time, then the plant waited 3 ms for its CPU before its stamp
    // of tick 10: tick 11 is late by it, its own stamp grew by nothing more.
    let m = machine(400);
    m.scan(12, "sh[4242]", false);
    let t = |k: u64| {
        let mut t = match k {
            11 => tick(11, 3_000 * US, Some(60 * US), 0),
            12 => tick(12, 2 * US, Some(60 * US), STATUS_DEADLINE_MISS),
            _ => on_time(k),
        };
        t.cpu = 1;
        t.run_delay_ns = 1_000_000 + k * US + if k >= 10 { 2_950 * US } else { 0 };
        t
    };
    let (r, e) = attribute(400, &m, t);
    assert_eq!(
        r.deadline_misses_by_cause,
        only(Cause::HostOtherProcess, 1),
        "{e:?}"
    );
}

#[test]
fn a_new_stall_during_a_catch_up_is_judged_on_its_own() {
    // The plant is still catching up a stall of `plant` (no run-delay: stopped) when
    // another process holds its CPU 20 ms at tick 105: from 105 on, the holder's.
    let m = machine(500);
    m.scan(106, "sh[9]", false);
    let t = |k: u64| {
        let mut t = stopped_plant(k).unwrap_or_else(|| on_time(k));
        t.cpu = 1;
        t.run_delay_ns = 1_000_000 + if k >= 105 { 20 * TICK_NS } else { 0 };
        if (105..=119).contains(&k) {
            let late = 20 * TICK_NS + 10 * US;
            t.wake_ns = t.scheduled_ns + late;
            t.publish_ns = t.wake_ns + 10 * US;
        }
        t
    };
    let (r, _) = attribute(500, &m, t);
    assert_eq!(
        r.deadline_misses_by_cause.plant, 5,
        "{:?}",
        r.deadline_misses_by_cause
    );
    assert_eq!(r.deadline_misses_by_cause.host_other_process, 15);
}

#[test]
fn a_controller_waiting_for_its_cpu_or_computing_long() {
    let m = machine(400);
    m.scan(12, "sh[4242]", false);
    let t = |compute: u64, rd: u64| {
        move |k: u64| {
            let mut t = match k {
                10 => tick(10, 2 * US, Some(900 * US), 0),
                11 => tick(11, 2 * US, Some(60 * US), STATUS_DEADLINE_MISS),
                _ => on_time(k),
            };
            if let Some(c) = &mut t.command {
                c.cpu = 1;
                c.run_delay_ns = 1_000_000 + k * US + if k >= 10 { rd } else { 0 };
                c.compute_ns = if k == 10 { compute } else { 5 * US };
            }
            t
        }
    };
    let (r, _) = attribute(400, &m, t(5 * US, 800 * US));
    assert_eq!(r.deadline_misses_by_cause, only(Cause::HostOtherProcess, 1));
    let (r, _) = attribute(400, &m, t(700 * US, 0));
    assert_eq!(
        r.deadline_misses_by_cause,
        only(Cause::ControllerCompute, 1)
    );
    let (r, _) = attribute(400, &m, t(5 * US, 0));
    assert_eq!(r.deadline_misses_by_cause, only(Cause::Controller, 1));
}

#[test]
fn a_controller_that_skipped_a_sample_while_its_cpu_was_held() {
    // No answer to y_10: its answer to y_11 came 3 ms late, after a run-delay of 2.9 ms
    // on CPU 1, which a shell held; without the run-delay it is the controller's.
    let m = machine(400);
    m.scan(12, "sh[4242]", false);
    let t = |rd: u64| {
        move |k: u64| {
            let mut t = match k {
                10 => tick(10, 2 * US, None, 0),
                11 => tick(11, 2 * US, Some(3_000 * US), STATUS_DEADLINE_MISS),
                12 => tick(12, 2 * US, Some(60 * US), STATUS_DEADLINE_MISS),
                _ => on_time(k),
            };
            if let Some(c) = &mut t.command {
                c.cpu = 1;
                c.run_delay_ns = 1_000_000 + k * US + if k >= 11 { rd } else { 0 };
            }
            t
        }
    };
    let (r, e) = attribute(400, &m, t(2_900 * US));
    assert_eq!(r.deadline_misses_by_cause.host_other_process, 2, "{e:?}");
    let (r, _) = attribute(400, &m, t(0));
    assert_eq!(r.deadline_misses_by_cause.controller, 2);
}

#[test]
fn machine_and_rig_shares_split_every_cause() {
    for c in CAUSES {
        assert!(!(c.is_rig() && c.is_machine()), "{c:?}");
        assert_eq!(
            c.is_rig() || c.is_machine(),
            c != Cause::Unattributed,
            "{c:?}"
        );
    }
    let mut b = ByCause::default();
    for (i, c) in CAUSES.iter().enumerate() {
        b.add(*c, 1 << i);
    }
    assert_eq!(b.machine() + b.rig() + b.unattributed, b.total());
}

#[test]
fn a_wait_the_rigs_clocks_do_not_cover_is_never_the_rigs() {
    // The scan names the controller (it stayed on the CPU), yet the rig's other
    // processes ran 6 × 50 µs over the 2.9 ms wait: someone else held the CPU.
    // The bridge's metered threads also ran 3 ms in tick 9, but on CPU 0.
    let m = machine(400);
    m.clocks(400, |_| 0, |k| if k == 9 { 3_000 * US } else { 0 });
    m.scan(12, "controller[6]", true);
    let (r, e) = attribute(400, &m, stamped(3_000 * US, 2_900 * US, 10 * US));
    assert_eq!(r.deadline_misses_by_cause, only(Cause::HostOtherProcess, 1));
    assert_eq!(e[0].why.held_by, None);
    // From tick 8's publish (the run-delay's base) to tick 10's at t_10 + 3.01 ms: the
    // readings at t_8 + 3 µs and t_14 + 3 µs, 6 ticks apart.
    assert_eq!(e[0].why.rig_cpu_ns, Some(6 * 50 * US));
    // A scan that saw a thread outside the rig on the CPU names it.
    let m = machine(400);
    m.clocks(400, |_| 0, |_| 0);
    m.scan(12, "controller[6]", true);
    m.holders.add(Scan {
        start_ns: T0 + 12 * TICK_NS + 1_000_000,
        end_ns: T0 + 112 * TICK_NS,
        per_cpu: [(
            1,
            vec![Holder {
                name: "cc1[9]".into(),
                tid: 9,
                rig: false,
                cpu_ticks: 3,
            }],
        )]
        .into_iter()
        .collect(),
    });
    let (r, e) = attribute(400, &m, stamped(3_000 * US, 2_900 * US, 10 * US));
    assert_eq!(r.deadline_misses_by_cause, only(Cause::HostOtherProcess, 1));
    assert_eq!(e[0].why.held_by.as_deref(), Some("cc1[9]"));
}

#[test]
fn a_wait_the_rigs_clocks_cover_is_the_rigs_and_names_who_ran() {
    // The excitation ran 2 ms in tick 9 while the plant waited 2.9 ms.
    let m = machine(400);
    m.clocks(400, |k| if k == 9 { 2_000 * US } else { 0 }, |_| 0);
    let (r, e) = attribute(400, &m, stamped(3_000 * US, 2_900 * US, 10 * US));
    assert_eq!(r.deadline_misses_by_cause, only(Cause::RigContention, 1));
    assert_eq!(e[0].why.held_by.as_deref(), Some("excitation"));
    assert_eq!(e[0].why.rig_cpu_ns, Some(6 * 50 * US + 2_000 * US));
    // With a scan naming a rig thread on the CPU, that thread.
    m.scan(12, "bridge[5]/holder-scan", true);
    let (_, e) = attribute(400, &m, stamped(3_000 * US, 2_900 * US, 10 * US));
    assert_eq!(e[0].why.held_by.as_deref(), Some("bridge[5]/holder-scan"));
    assert_eq!(RigRole::of("excitation"), RigRole::Excitation);
}

/// The controller's answers stamped on CPU `cpu(k)`: its run-delay growing, its time
/// on a CPU 30 µs a tick and `burst_us` more in tick 9 (its process's clock, in the
/// machine's readings, the same).
fn with_controller_stamps(
    t: impl Fn(u64) -> TickTimes,
    cpu: impl Fn(u64) -> u32,
    burst_us: u32,
) -> impl Fn(u64) -> TickTimes {
    move |k| {
        let mut x = t(k);
        if let Some(c) = x.command.as_mut() {
            c.run_delay_ns = 5_000_000 + k * US;
            c.cpu = cpu(k);
            c.on_cpu_us = 30 * k as u32 + if k >= 9 { burst_us } else { 0 };
        }
        x
    }
}

#[test]
fn a_burst_of_the_controller_on_the_other_cpu_is_not_the_rigs() {
    // The plant (CPU 1) waited 2.9 ms; the controller ran 2 ms more in tick 9, on CPU 0:
    // its process's clock alone (any CPU) would have put the wait on the rig.
    let m = machine(400);
    let mut r = Reading::default();
    for k in 0..400 {
        m.rig.put(k, T0 + k * TICK_NS + 3 * US, &r);
        r.sums[0] += 20 * US;
        r.sums[2] += 30 * US + if k == 9 { 2_000 * US } else { 0 };
    }
    let base = stamped(3_000 * US, 2_900 * US, 10 * US);
    let (rep, e) = attribute(400, &m, with_controller_stamps(&base, |_| 0, 2_000));
    assert_eq!(
        rep.deadline_misses_by_cause,
        only(Cause::HostOtherProcess, 1)
    );
    // The bridge's 6 ticks × 20 µs; of the controller's, nothing ran on CPU 1.
    assert_eq!(e[0].why.rig_cpu_ns, Some(6 * 20 * US));
    // The same burst on the plant's CPU is the rig's, and names the controller.
    let (rep, e) = attribute(400, &m, with_controller_stamps(&base, |_| 1, 2_000));
    assert_eq!(rep.deadline_misses_by_cause, only(Cause::RigContention, 1));
    assert_eq!(e[0].why.held_by.as_deref(), Some("controller"));
    // Stamps without evidence (no run-delay): the process's clock on any CPU, as before.
    let (rep, _) = attribute(400, &m, &base);
    assert_eq!(rep.deadline_misses_by_cause, only(Cause::RigContention, 1));
}
