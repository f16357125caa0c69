//! Why a member was late ([`super::kernel`] applied to the plant's and the controller's
//! stamps): the methods of [`Attribution`] that read the ring around a late tick.

use super::{Attribution, Cause, CommandTimes, PlantLate, TickTimes, Why, kernel};
use seat_protocol::sched::CPU_UNKNOWN;
use seat_run::host::{LateMember, ProbeLookup};

impl Attribution {
    /// Why the controller took C = publish(u_w) − publish(y_w) ([`kernel`]); its
    /// run-delay is the growth since its previous answer.
    pub(super) fn controller_cause(
        &mut self,
        tw: &TickTimes,
        c: &CommandTimes,
        probe: &impl ProbeLookup,
    ) -> (Cause, Why) {
        let before = self.answered_before(tw.seq);
        let case = kernel::Case {
            who: LateMember::Controller,
            tick: tw.seq,
            scheduled_ns: tw.scheduled_ns,
            window_ns: (before.map_or(tw.publish_ns, |b| b.publish_ns), c.publish_ns),
            late_ns: c.publish_ns.saturating_sub(tw.publish_ns),
            run_delay_ns: before.and_then(|b| kernel::grown(c.run_delay_ns, b.run_delay_ns)),
            cpu: c.cpu,
            slept_on: before.map_or(CPU_UNKNOWN, |b| b.cpu),
            work_ns: c.compute_ns,
        };
        let peer = |span, cpu| self.peer_time(LateMember::Controller, span, cpu);
        let (cause, why, no_probe) = kernel::judge(&case, probe, &peer);
        self.out.misses_without_probe += u64::from(no_probe);
        (cause, why)
    }

    /// Why the controller never answered y_w: the kernel rules over the time from its
    /// last answer before w to its first after (its run-delay grown in between, the CPU
    /// and compute of that next answer); no answer on either side: **controller**.
    pub(super) fn unanswered_cause(
        &mut self,
        tw: &TickTimes,
        probe: &impl ProbeLookup,
    ) -> (Cause, Why) {
        let span = self.ring.len() as u64 / 2;
        let answered = |k: u64| self.get(k).and_then(|t| t.command);
        let before = self.answered_before(tw.seq);
        let newest = self.newest.unwrap_or(tw.seq);
        let after = (tw.seq + 1..=newest.min(tw.seq + span)).find_map(answered);
        let (Some(b), Some(a)) = (before, after) else {
            return (Cause::Controller, Why::default());
        };
        let case = kernel::Case {
            who: LateMember::Controller,
            tick: tw.seq,
            scheduled_ns: tw.scheduled_ns,
            window_ns: (b.publish_ns, a.publish_ns),
            late_ns: a.publish_ns.saturating_sub(tw.publish_ns),
            run_delay_ns: kernel::grown(a.run_delay_ns, b.run_delay_ns),
            cpu: a.cpu,
            slept_on: b.cpu,
            work_ns: a.compute_ns,
        };
        let peer = |span, cpu| self.peer_time(LateMember::Controller, span, cpu);
        let (cause, why, no_probe) = kernel::judge(&case, probe, &peer);
        self.out.misses_without_probe += u64::from(no_probe);
        (cause, why)
    }

    /// Why the plant was late at tick `w` ([`kernel`]). A tick the plant began after
    /// t_w because it was still on tick w − 1 (a catch-up after a stall) takes the cause
    /// of the tick the stall began at, unless it waited for its CPU itself for half its
    /// lateness (a new stall); judged causes are kept per tick.
    pub(super) fn plant_cause(&mut self, w: u64, probe: &impl ProbeLookup) -> PlantLate {
        let len = self.plant_memo.len();
        let memo = |s: &Self, k: u64| {
            s.plant_memo[k as usize % len]
                .clone()
                .filter(|m| m.seq == k)
        };
        // Walk back to the root of the catch-up (or to a tick already judged).
        let mut root = w;
        let mut found = None;
        while root + (len as u64) > w + 1 {
            if let Some(m) = memo(self, root) {
                found = Some(m);
                break;
            }
            let (Some(t), Some(prev)) = (
                self.get(root),
                root.checked_sub(1).and_then(|k| self.get(k)),
            ) else {
                break;
            };
            // Not a catch-up: begun on time, or it waited for its CPU itself (a new stall).
            let late = t.publish_ns.saturating_sub(t.scheduled_ns);
            let waited = self.plant_waited(&t).is_some_and(|rd| rd >= late / 2);
            if t.scheduled_ns == 0 || prev.publish_ns < t.scheduled_ns || waited {
                break;
            }
            root -= 1;
        }
        let late = found.unwrap_or_else(|| self.judge_plant(root, probe));
        for k in root..=w {
            self.plant_memo[k as usize % len] = Some(PlantLate {
                seq: k,
                no_probe: late.no_probe,
                ..late.clone()
            });
        }
        PlantLate { seq: w, ..late }
    }

    /// The kernel's evidence for the plant's lateness at tick `k` itself.
    fn judge_plant(&self, k: u64, probe: &impl ProbeLookup) -> PlantLate {
        let Some(t) = self.get(k) else {
            return PlantLate {
                seq: k,
                cause: Cause::Unattributed,
                why: Why::default(),
                no_probe: false,
            };
        };
        let base = self.plant_wait_base(&t);
        let case = kernel::Case {
            who: LateMember::Plant,
            tick: k,
            scheduled_ns: t.scheduled_ns,
            window_ns: (base.map_or(t.scheduled_ns, |b| b.publish_ns), t.publish_ns),
            late_ns: t.publish_ns.saturating_sub(t.scheduled_ns),
            run_delay_ns: self.plant_waited(&t),
            cpu: t.cpu,
            slept_on: base.map_or(CPU_UNKNOWN, |b| b.cpu),
            work_ns: t.step_ns,
        };
        let peer = |span, cpu| self.peer_time(LateMember::Plant, span, cpu);
        let (cause, why, no_probe) = kernel::judge(&case, probe, &peer);
        PlantLate {
            seq: k,
            cause,
            why,
            no_probe,
        }
    }

    /// The plant's run-delay grown up to its stamp of tick `t`, from the stamp of the
    /// tick before — or of the one before that when the tick before was on time: its
    /// stamp is read just after y was out, so a wait that began in between was this
    /// tick's, not that one's (at most T/2 of that tick's own lateness is counted too).
    pub(super) fn plant_waited(&self, t: &TickTimes) -> Option<u64> {
        let base = self.plant_wait_base(t)?;
        kernel::grown(t.run_delay_ns, base.run_delay_ns)
    }

    /// The tick whose stamp [`Attribution::plant_waited`] counts from.
    fn plant_wait_base(&self, t: &TickTimes) -> Option<TickTimes> {
        let prev = t.seq.checked_sub(1).and_then(|j| self.get(j))?;
        let on_time = prev.scheduled_ns > 0
            && prev.publish_ns.saturating_sub(prev.scheduled_ns) < seat_protocol::TICK_NS / 2;
        Some(match prev.seq.checked_sub(1).and_then(|j| self.get(j)) {
            Some(p2) if on_time => p2,
            _ => prev,
        })
    }

    /// The controller's last answer recorded before tick `w` (within half the ring).
    fn answered_before(&self, w: u64) -> Option<CommandTimes> {
        let span = self.ring.len() as u64 / 2;
        (w.saturating_sub(span)..w)
            .rev()
            .find_map(|k| self.get(k).and_then(|t| t.command))
    }
}
