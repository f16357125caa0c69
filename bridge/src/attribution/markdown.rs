//! The report.md paragraph of an [`AttributionReport`]: which share is the machine's and
//! which the rig's, in words.

use super::{AttributionReport, ByCause, CausedEpisode};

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

/// "3 the plant's own contention, 1 the controller's" (nonzero rig causes only).
fn rig_parts(b: &ByCause) -> String {
    let parts: Vec<String> = [
        (
            b.plant,
            "the plant waking late alone (the rig's own contention)",
        ),
        (b.controller, "the controller waking or answering late"),
        (
            b.loop_,
            "the loop itself (both ends on time, the command still late)",
        ),
        (
            b.link,
            "the link to the remote controller (cut, slow, or the far side gone)",
        ),
    ]
    .iter()
    .filter(|(n, _)| *n > 0)
    .map(|(n, what)| format!("{n} {what}"))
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
        "Of {n} {what}, {} ({}) were the machine's (the host probe was late in the same tick); \
         the rig's own share is {} ({} per 10,000 ticks): {}.",
        b.host,
        pct(b.host, n),
        b.rig(),
        per_10k(b.rig(), ticks),
        rig_parts(b)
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
    let host = e.iter().filter(|e| e.cause == super::Cause::Host).count();
    format!(
        "Safe-state episodes: {} ({} ticks); {host} the machine's ({} ticks), {rig} the rig's \
         ({} ticks), {} unattributed.",
        e.len(),
        b.total(),
        b.host,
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
                " {} misses had the plant late and no probe sample for the tick; they count as the plant's.",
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
