//! A remote controller's deaths, as its host's tunnel announced them
//! (`seat_protocol::member_state`, issue 23 item 3): a command never recorded for a
//! sensor tick inside a death is cause **remote_member_died**, not **link**.
//!
//! A death runs from the newest tick with an answer when the death was heard of (the
//! dead controller's last answer, or one before it while the recording lags) to the
//! first tick with an answer recorded after the member was heard alive again (its
//! restart's first). Only unanswered ticks are judged by it, so a death heard of while
//! the dead one's last answers were still on their way names no answered tick.
//!
//! Limits: a tick is judged [`super::DEFER_TICKS`] ticks after it was recorded; a death
//! heard of later than that (the link down as well) leaves its first ticks `link`.

use super::{Attribution, TickTimes};

/// One death: the sensor ticks after `after` and before `until` (None: open).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Death {
    after: Option<u64>,
    until: Option<u64>,
    /// The member was heard alive again: the next answered tick ends the death.
    rejoined: bool,
}

/// Every death of the run, in order.
#[derive(Debug, Clone, Default)]
pub(super) struct Deaths(Vec<Death>);

impl Deaths {
    /// Whether sensor tick `w` lies in a death.
    pub(super) fn cover(&self, w: u64) -> bool {
        self.0
            .iter()
            .any(|d| d.after.is_none_or(|a| w > a) && d.until.is_none_or(|u| w < u))
    }

    /// A recorded tick: an answered one after a rejoin ends the death.
    pub(super) fn pushed(&mut self, t: &TickTimes) {
        if let Some(d) = self.0.last_mut()
            && d.rejoined
            && d.until.is_none()
            && t.command.is_some()
        {
            d.until = Some(t.seq);
        }
    }

    fn open(&self) -> bool {
        self.0.last().is_some_and(|d| d.until.is_none())
    }
}

impl Attribution {
    /// The remote controller's host said its process died. False when a death is
    /// already open (the same death heard twice).
    pub fn remote_member_died(&mut self) -> bool {
        if self.deaths.open() {
            return false;
        }
        let after = self.newest_answered();
        self.deaths.0.push(Death {
            after,
            until: None,
            rejoined: false,
        });
        true
    }

    /// The remote controller's host said a node of it is alive. True when it ends an
    /// open death (a restart); false for the first member or one already rejoined.
    pub fn remote_member_alive(&mut self) -> bool {
        match self.deaths.0.last_mut() {
            Some(d) if d.until.is_none() && !d.rejoined => {
                d.rejoined = true;
                true
            }
            _ => false,
        }
    }

    /// The newest recorded tick with an answer still in the ring.
    fn newest_answered(&self) -> Option<u64> {
        let newest = self.newest?;
        let oldest = (newest + 1).saturating_sub(self.ring.len() as u64);
        (oldest..=newest)
            .rev()
            .find(|&k| self.get(k).is_some_and(|t| t.command.is_some()))
    }
}
