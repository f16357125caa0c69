//! The report.md paragraph of an [`AttributionReport`]: which share is the machine's and
//! which the rig's, in words.

use super::{AttributionReport, ByCause, CAUSES, Cause, CausedEpisode};

fn pct(part: u64, whole: u64) -> String {
    if whole == 0 {
        "0 %".into()
    } else {
        format!("{:.1} %", 100.0 * part as f64 / whole as f64)
    }
}

fn per_10k(n: u64, ticks: u64) -> String {
    format!("{:.2}", 1e4 * n as f64 / ticks.max(1) as f64)
}

/// "3 the plant's own step taking long, 1 …" (the nonzero causes that `pick` selects).
fn parts(b: &ByCause, pick: fn(Cause) -> bool) -> String {
    let parts: Vec<String> = CAUSES
        .iter()
        .filter(|&&c| pick(c) && b.get(c) > 0)
        .map(|&c| format!("{} {} (`{}`)", b.get(c), c.words(), c.as_str()))
        .collect();
    if parts.is_empty() {
        "none".into()
    } else {
        parts.join(", ")
    }
}

fn shares(what: &str, b: &ByCause, ticks: u64) -> String {
    let n = b.total();
    if n == 0 {
        return format!("No {what}.");
    }
    let mut s = format!(
        "Of {n} {what}, {} ({}) were the machine's: {}; the rig's own share is {} ({} per \
         10,000 ticks): {}.",
        b.machine(),
        pct(b.machine(), n),
        parts(b, Cause::is_machine),
        b.rig(),
        per_10k(b.rig(), ticks),
        parts(b, Cause::is_rig)
    );
    if b.unattributed > 0 {
        s.push_str(&format!(
            " {} could not be attributed (the tick they depend on was not recorded).",
            b.unattributed
        ));
    }
    s
}

fn episodes(e: &[CausedEpisode], b: &ByCause) -> String {
    if e.is_empty() {
        return "No safe-state episodes.".into();
    }
    let rig = e.iter().filter(|e| e.cause.is_rig()).count();
    let host = e.iter().filter(|e| e.cause.is_machine()).count();
    format!(
        "Safe-state episodes: {} ({} ticks); {host} the machine's ({} ticks), {rig} the rig's \
         ({} ticks), {} unattributed.",
        e.len(),
        b.total(),
        b.machine(),
        b.rig(),
        e.len() - rig - host
    )
}

impl AttributionReport {
    /// The report.md paragraph: the shares of the machine and of the rig for misses,
    /// budget violations and safe-state episodes, over [`AttributionReport::ticks`].
    pub fn markdown(&self) -> String {
        let mut s = format!(
            "Attribution over {} recorded ticks (rules: `seat_bridge::attribution`). ",
            self.ticks
        );
        s.push_str(&shares(
            "deadline misses",
            &self.deadline_misses_by_cause,
            self.ticks,
        ));
        if self.misses_without_probe > 0 {
            s.push_str(&format!(
                " {} misses had the member late, no kernel evidence and no probe sample for the tick; they count as the member's.",
                self.misses_without_probe
            ));
        }
        s.push(' ');
        s.push_str(&shares(
            "budget violations",
            &self.budget_violations_by_cause,
            self.ticks,
        ));
        s.push(' ');
        s.push_str(&episodes(
            &self.safe_state_episodes,
            &self.safe_state_ticks_by_cause,
        ));
        s.push_str(" The rig is judged by its own share.");
        s
    }
}
