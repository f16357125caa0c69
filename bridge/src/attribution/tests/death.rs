//! A remote controller's death as its host's tunnel announced it (issue 23, item 3).

use super::*;

/// Ticks 0..400 of a remote run: the controller answers every tick but 100..=199 (dead,
/// heard of after tick 105 was recorded, heard alive again after tick 150) and
/// 300..=310 (a cut cable: no word from its host). Each unanswered tick w flags a miss
/// at w + 1; the sixth miss in a row and on are safe.
fn run_with_a_death() -> AttributionReport {
    let ring = LatenessRing::new(4096);
    let mut a = Attribution::new(0);
    a.set_remote_controller(true);
    let unanswered = |w: u64| (100..=199).contains(&w) || (300..=310).contains(&w);
    let mut streak = 0;
    for k in 0..400 {
        let missed = k > 0 && unanswered(k - 1);
        streak = if missed { streak + 1 } else { 0 };
        let mut flags = if missed { STATUS_DEADLINE_MISS } else { 0 };
        if streak > 5 {
            flags |= STATUS_SAFE_STATE;
        }
        let ctl = (!unanswered(k)).then_some(60 * US);
        a.push(tick(k, 2 * US, ctl, flags), &ring);
        if k == 105 {
            assert!(a.remote_member_died());
            // The same death heard twice is one.
            assert!(!a.remote_member_died());
        }
        if k == 150 {
            assert!(a.remote_member_alive());
            assert!(!a.remote_member_alive());
        }
    }
    a.finish(&ring)
}

#[test]
fn a_dead_remote_controllers_misses_and_episode_are_its_death_not_the_link() {
    let r = run_with_a_death();
    let mut misses = only(Cause::RemoteMemberDied, 100);
    misses.add(Cause::Link, 11);
    assert_eq!(r.deadline_misses_by_cause, misses);
    let eps: Vec<(u64, u64, Cause)> = r
        .safe_state_episodes
        .iter()
        .map(|e| (e.start_tick, e.ticks, e.cause))
        .collect();
    assert_eq!(
        eps,
        [(106, 95, Cause::RemoteMemberDied), (306, 6, Cause::Link)]
    );
    assert_eq!(r.safe_state_ticks_by_cause.remote_member_died, 95);
    // The rig's own: it degrades the run like any other controller fault.
    assert!(Cause::RemoteMemberDied.is_rig() && !Cause::RemoteMemberDied.is_machine());
}

#[test]
fn the_first_member_alive_opens_and_ends_nothing() {
    let mut a = Attribution::new(0);
    a.set_remote_controller(true);
    assert!(!a.remote_member_alive());
}
