//! `--pace X` (`[run] lockstep_pace`): a lockstep run no faster than X × real time.
//! Lockstep's samples do not depend on its speed, so a paced run records what an unpaced
//! one does; it only gives a person or a script (`bridge set`, Python's `Rig`) time to act
//! on the run live, whatever the machine's speed (a 12 s lockstep run ended on a quiet host
//! before a script's `set` reached it).
//!
//! The bridge paces by the flow control it already owns: the plant steps tick k only when
//! k ≤ the published recorded tick + [`LOCKSTEP_WINDOW`], so the published tick is held
//! at most at `elapsed · X · f_s − LOCKSTEP_WINDOW` (it may go below −1: the plant then
//! waits at tick 0).

use seat_protocol::clock::FS_HZ;
use seat_protocol::ports::LOCKSTEP_WINDOW;
use std::time::Instant;

/// The pace of a lockstep run (none: as fast as the machine allows).
#[derive(Debug)]
pub struct Pace {
    factor: Option<f64>,
    start: Option<Instant>,
}

impl Pace {
    /// `factor` × real time from the first [`Pace::cap`] (None: unpaced).
    pub fn new(factor: Option<f64>) -> Pace {
        Pace {
            factor,
            start: None,
        }
    }

    /// The recorded tick to publish for flow control: `recorded`, or less while the run
    /// is ahead of its pace.
    pub fn cap(&mut self, recorded: i64) -> i64 {
        let Some(factor) = self.factor else {
            return recorded;
        };
        let start = *self.start.get_or_insert_with(Instant::now);
        recorded.min(allowed(start.elapsed().as_secs_f64(), factor))
    }
}

/// The highest published recorded tick at `elapsed_s` into a run paced at `factor`.
fn allowed(elapsed_s: f64, factor: f64) -> i64 {
    (elapsed_s * factor * FS_HZ).floor() as i64 - LOCKSTEP_WINDOW as i64
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_plant_may_step_no_further_than_the_pace() {
        // The plant's bound is the published tick + the window: the paced tick itself.
        let w = LOCKSTEP_WINDOW as i64;
        assert_eq!(allowed(0.0, 1.0) + w, 0);
        assert_eq!(allowed(2.5, 1.0) + w, 2500);
        assert_eq!(allowed(2.5, 4.0) + w, 10_000);
        assert_eq!(allowed(0.0015, 1.0) + w, 1);
    }

    #[test]
    fn unpaced_and_behind_the_pace_publish_what_was_recorded() {
        assert_eq!(Pace::new(None).cap(12_345), 12_345);
        let mut p = Pace::new(Some(1000.0));
        p.start = Some(Instant::now() - std::time::Duration::from_secs(10));
        assert_eq!(p.cap(12_345), 12_345);
        let mut p = Pace::new(Some(1.0));
        assert!(p.cap(12_345) < 0, "at the go the plant waits at tick 0");
    }
}
