//! The tick policy (`seat_plant::tick`): unit tests of each rule, and a property test over
//! random arrival schedules against a brute-force oracle written from the rule's text
//! (plain loops over the whole history, no ring).

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use seat_plant::model::ValveInput;
use seat_plant::tick::{Choice, Step, TickPolicy, TickRules};
use seat_protocol::{
    CommandSample, STATUS_BUDGET_VIOLATION, STATUS_DEADLINE_MISS, STATUS_SAFE_STATE,
};

fn cmd(seq: u64) -> CommandSample {
    CommandSample {
        seq,
        u_v: seq as f64 + 0.5,
        u_i_v: seq as f64 + 0.25,
        u_e_v: 0.0, // a valid Eq 11 command (u_E ≥ 0, never both valves open)
        ..CommandSample::default()
    }
}

fn rules(d: u32, w: u32, b: u32) -> TickRules {
    TickRules {
        delay_ticks: d,
        watchdog_ticks: w,
        budget_ticks: b,
    }
}

#[test]
fn nothing_due_before_step_one_plus_d() {
    let mut p = TickPolicy::new(rules(3, 1, 1));
    for k in 0..=3 {
        assert_eq!(p.due_seq(Step::into_tick(k)), None);
        assert!(p.due_in_hand(Step::into_tick(k)));
        let c = p.choose(Step::into_tick(k));
        assert_eq!((c.seq, c.flags, c.input), (-1, 0, ValveInput::default()));
    }
    assert_eq!(p.due_seq(Step::into_tick(4)), Some(0));
    assert!(!p.due_in_hand(Step::into_tick(4)));
}

#[test]
fn fresh_command_is_applied_with_age_one_plus_d() {
    let mut p = TickPolicy::new(rules(2, 5, 3));
    for k in 0..10u64 {
        p.put(cmd(k), k);
        let c = p.choose(Step::into_tick(k + 1));
        if k < 2 {
            assert_eq!(c.seq, -1);
            continue;
        }
        assert_eq!(c.seq, k as i64 - 2);
        assert_eq!(c.flags, 0, "age 3 = B is not a violation");
        assert_eq!(c.u_v, cmd(k - 2).u_v);
        assert_eq!(c.input.u_e_v, cmd(k - 2).u_e_v);
    }
    let mut p = TickPolicy::new(rules(2, 5, 2));
    p.put(cmd(0), 0);
    assert_eq!(p.choose(Step::into_tick(3)).flags, STATUS_BUDGET_VIOLATION);
}

#[test]
fn a_miss_holds_the_newest_older_command_even_a_late_one() {
    let mut p = TickPolicy::new(rules(0, 10, 100));
    p.put(cmd(0), 0);
    assert_eq!(p.choose(Step::into_tick(1)).seq, 0);
    let c = p.choose(Step::into_tick(2));
    assert_eq!((c.seq, c.flags), (0, STATUS_DEADLINE_MISS));
    // u_1 comes late, u_3 early: step 4 (due u_3) is fresh, step 3 (due u_2) holds u_1.
    p.put(cmd(1), 0);
    p.put(cmd(3), 0);
    let c = p.choose(Step::into_tick(3));
    assert_eq!((c.seq, c.flags), (1, STATUS_DEADLINE_MISS));
    assert_eq!(p.choose(Step::into_tick(4)).seq, 3);
}

#[test]
fn safe_state_after_exactly_w_misses_and_ends_with_the_first_fresh() {
    let w = 4;
    let mut p = TickPolicy::new(rules(1, w, 100));
    // Due from step 2 on; no command ever: misses 2..=5 not safe, 6 safe.
    for k in 0..=9u64 {
        let c = p.choose(Step::into_tick(k));
        let safe = c.flags & STATUS_SAFE_STATE != 0;
        assert_eq!(safe, k >= 2 + w as u64, "step {k}");
        assert_eq!(c.flags & STATUS_DEADLINE_MISS != 0, k >= 2, "step {k}");
    }
    p.put(cmd(8), 0);
    let c = p.choose(Step::into_tick(10));
    assert_eq!((c.seq, c.flags), (8, 0));
    assert_eq!(c.input.u_i_v, cmd(8).u_i_v);
    let c = p.choose(Step::into_tick(11));
    assert_eq!((c.seq, c.flags), (8, STATUS_DEADLINE_MISS));
}

/// A controller absent for the samples K … K+N−1 (lockstep fault injection): its answers
/// to them are not taken (even when they come), so steps K+1 … K+N miss holding u_{K−1},
/// the (W+1)-th of them is safe, and u_{K+N} drives step K+N+1 fresh.
#[test]
fn answers_to_absent_samples_are_not_taken() {
    let (k, n, w) = (10u64, 8u64, 3u32);
    let plan = seat_protocol::fault::FaultPlan::new(
        vec![seat_protocol::fault::Fault::parse(&format!("controller-stop@{k}+{n}")).unwrap()],
        100,
    )
    .unwrap();
    let mut p = TickPolicy::new(rules(0, w, 100)).absent(plan.loop_faults());
    for step in 0..=30u64 {
        let c = p.choose(Step::into_tick(step));
        let miss = c.flags & STATUS_DEADLINE_MISS != 0;
        let safe = c.flags & STATUS_SAFE_STATE != 0;
        assert_eq!(miss, (k + 1..=k + n).contains(&step), "step {step}");
        assert_eq!(
            safe,
            (k + 1 + w as u64..=k + n).contains(&step),
            "step {step}"
        );
        if miss {
            assert_eq!(c.seq, k as i64 - 1, "step {step} holds u_(K-1)");
        }
        p.put(cmd(step), 0); // the controller answers every sample, absent or not
        assert_eq!(
            p.commands().get(step).is_some(),
            !(k..k + n).contains(&step)
        );
    }
}

#[test]
fn safe_state_closes_the_valves_but_reports_the_held_seq() {
    let mut p = TickPolicy::new(rules(0, 1, 100));
    p.put(cmd(0), 0);
    p.choose(Step::into_tick(1));
    p.choose(Step::into_tick(2));
    let c = p.choose(Step::into_tick(3));
    assert_eq!(c.flags, STATUS_DEADLINE_MISS | STATUS_SAFE_STATE);
    assert_eq!((c.seq, c.u_v, c.input), (0, 0.0, ValveInput::default()));
}

#[test]
fn the_daq_shift_is_one_step() {
    assert_eq!(Step::after_daq_read(7), Step::into_tick(8));
    assert_eq!(Step::after_daq_read(0).index(), 1);
}

// ---- property test ----------------------------------------------------------------

/// One random schedule: for each seq j, the step before whose choice it is first in hand
/// (`None`: never delivered).
struct Schedule {
    d: u32,
    w: u32,
    b: u32,
    n: u64,
    deliveries: Vec<(u64, u64)>, // (arrival step, seq), in arrival order
}

fn schedule(rng: &mut ChaCha8Rng) -> Schedule {
    let n = rng.random_range(10..150u64);
    let (d, w, b) = (
        rng.random_range(0..5u32),
        rng.random_range(1..10u32),
        rng.random_range(1..12u32),
    );
    let p_drop = [0.0, 0.05, 0.3][rng.random_range(0..3usize)];
    let p_late = [0.0, 0.1, 0.5][rng.random_range(0..3usize)];
    // A controller that dies at `dead.0` and comes back at `dead.1` (maybe never).
    let dead = if rng.random_bool(0.5) {
        let from = rng.random_range(0..n);
        (from, from + rng.random_range(1..100u64))
    } else {
        (u64::MAX, u64::MAX)
    };
    let mut deliveries = Vec::new();
    for j in 0..n {
        if (dead.0..dead.1).contains(&j) || rng.random_bool(p_drop) {
            continue;
        }
        // u_j answers y_j: at the earliest in hand for the choice of step j + 1.
        let lag = if rng.random_bool(p_late) {
            rng.random_range(1..30u64)
        } else {
            0
        };
        deliveries.push((j + 1 + lag, j));
        if rng.random_bool(0.03) {
            deliveries.push((j + 1 + lag + rng.random_range(0..5u64), j)); // duplicate
        }
    }
    deliveries.sort_by_key(|&(a, _)| a); // reordering: late ones overtake nothing else
    Schedule {
        d,
        w,
        b,
        n,
        deliveries,
    }
}

/// The rule from its text, over the whole history.
fn oracle(s: &Schedule, k: u64) -> Choice {
    let none = Choice {
        input: ValveInput::default(),
        u_v: 0.0,
        seq: -1,
        flags: 0,
    };
    let mut first_arrival = vec![u64::MAX; s.n as usize + 1];
    for &(a, q) in &s.deliveries {
        first_arrival[q as usize] = first_arrival[q as usize].min(a);
    }
    let in_hand = |j: u64, at: u64| first_arrival[j as usize] <= at;
    let first_due = 1 + s.d as u64;
    if k < first_due {
        return none;
    }
    let due = k - first_due;
    let mut flags = 0;
    let mut held = None;
    let mut j = due as i64;
    while j >= 0 {
        if in_hand(j as u64, k) {
            held = Some(j as u64);
            break;
        }
        j -= 1;
    }
    if held != Some(due) {
        flags |= STATUS_DEADLINE_MISS;
    }
    let mut misses_in_a_row = 0;
    for m in (first_due..=k).rev() {
        if in_hand(m - first_due, m) {
            break;
        }
        misses_in_a_row += 1;
    }
    let mut c = match held {
        Some(h) => {
            if k - h > s.b as u64 {
                flags |= STATUS_BUDGET_VIOLATION;
            }
            let u = cmd(h);
            Choice {
                input: ValveInput {
                    u_i_v: u.u_i_v,
                    u_e_v: u.u_e_v,
                },
                u_v: u.u_v,
                seq: h as i64,
                flags,
            }
        }
        None => Choice { flags, ..none },
    };
    if misses_in_a_row > s.w {
        c.flags |= STATUS_SAFE_STATE;
        c.input = ValveInput::default();
        c.u_v = 0.0;
    }
    c
}

#[test]
fn policy_equals_the_oracle_on_random_schedules() {
    const CASES: u64 = 10_000;
    let t = std::time::Instant::now();
    let mut safe_steps = 0u64;
    let mut miss_steps = 0u64;
    for case in 0..CASES {
        let mut rng = ChaCha8Rng::seed_from_u64(case);
        let s = schedule(&mut rng);
        let mut p = TickPolicy::new(rules(s.d, s.w, s.b));
        let mut next = 0;
        for k in 0..=s.n {
            while next < s.deliveries.len() && s.deliveries[next].0 <= k {
                p.put(cmd(s.deliveries[next].1), k);
                next += 1;
            }
            let got = p.choose(Step::into_tick(k));
            let want = oracle(&s, k);
            assert_eq!(
                got, want,
                "case {case} (d {} W {} B {}), step {k}",
                s.d, s.w, s.b
            );
            assert!(
                got.seq == -1 || got.seq <= k as i64 - 1 - s.d as i64,
                "case {case} step {k}: too new"
            );
            safe_steps += u64::from(got.flags & STATUS_SAFE_STATE != 0);
            miss_steps += u64::from(got.flags & STATUS_DEADLINE_MISS != 0);
        }
    }
    // The schedules do exercise the rules.
    assert!(
        safe_steps > 10_000 && miss_steps > 50_000,
        "{safe_steps} {miss_steps}"
    );
    eprintln!(
        "{CASES} schedules in {:.2} s ({miss_steps} miss steps, {safe_steps} safe steps)",
        t.elapsed().as_secs_f64()
    );
}
