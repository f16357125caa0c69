//! Members on another host (issue 13): which they are and over what (`bridge run
//! --remote controller[=VIA]`), and the timing of a run whose loop crosses a link.
//!
//! A remote member is attached like a member started by hand, but the bridge holds no
//! pidfd of it (its pid names a process of another host): its death, like a cut link,
//! is seen by the plant's watchdog (the valves go safe within `watchdog_ticks`). Its
//! host's tunnel names it ([`member_states`], issue 23): the death and the restart's
//! rejoin are fault lines, and the death's missing commands and safe-state episodes
//! cause `remote_member_died`; a cut link's stay `link` (`crate::attribution`).
//!
//! # Timing across two clocks
//!
//! The plant's and the controller's CLOCK_MONOTONIC differ by an unknown offset θ. The
//! latency figure of a remote run is the round trip measured on the plant's host alone:
//! sensors published (t1) → command arrived (t4), both plant stamps — the report's
//! `sensor_to_command`. The controller's own time, t3 − t2 (sensor sample in hand →
//! command published), uses its clock alone. Their difference δ = (t4 − t1) − (t3 − t2)
//! is the time on the link, both directions, offset-free ([`LinkClock`]).
//!
//! θ itself is estimated as NTP does (RFC 5905 §8, the clock filter): per tick
//! θ_k = ((t2 − t1) + (t3 − t4)) / 2, which is exact when both directions take equally
//! long and is otherwise off by at most δ_k / 2; the estimate is θ of the tick with the
//! smallest δ, its error bound δ_min / 2. The report's three histograms that subtract a
//! controller stamp from a plant stamp (`controller_wakeup`, `controller_tick_lateness`,
//! `command_return`) are dropped from a remote run's report and given corrected by θ
//! (± the bound) under `link`.

use anyhow::bail;
use seat_protocol::ports::Role;
use seat_run::latency::{Hist, LatencyHist, LatencySummary};
use seat_run::record::Row;
use seat_run::report::{Corrected, Link, RemoteEntry, Shifted, us};

/// What a remote member is reached over when `--remote ROLE` names no carrier.
pub const DEFAULT_VIA: &str = "iceoryx2 link tunnel over zenoh (seat-tunnel)";

/// One member on another host.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RemoteMember {
    /// Its role.
    pub role: Role,
    /// What carries its services (free text for the header).
    pub via: String,
}

/// `--remote` values: `ROLE` or `ROLE=VIA` (comma list). Only the controller can be
/// remote in this version (the tunnel carries any member's services, but the plant's
/// and the excitation's stamps drive the bridge's clocks).
pub fn parse(flags: &[String]) -> anyhow::Result<Vec<RemoteMember>> {
    let mut out: Vec<RemoteMember> = Vec::new();
    for f in flags {
        let (role, via) = match f.split_once('=') {
            Some((r, v)) if !v.trim().is_empty() => (r, v.trim().to_string()),
            Some(_) => bail!(
                "--remote {f}: the carrier after '=' is empty (allowed: ROLE or ROLE=VIA, ROLE: controller)"
            ),
            None => (f.as_str(), DEFAULT_VIA.to_string()),
        };
        let role = match role {
            "controller" => Role::Controller,
            other => bail!("--remote {other}: allowed: controller"),
        };
        if out.iter().any(|m| m.role == role) {
            bail!("--remote {f}: {} named twice", role.as_str());
        }
        out.push(RemoteMember { role, via });
    }
    Ok(out)
}

/// The run header's line: which members are remote and over what ("none").
pub fn header_line(remote: &[RemoteMember]) -> String {
    if remote.is_empty() {
        return "none".into();
    }
    remote
        .iter()
        .map(|m| format!("{} over {}", m.role.as_str(), m.via))
        .collect::<Vec<_>>()
        .join("; ")
}

/// Starts the run's timing (host probe, attribution) watching the members (`procs`: the
/// roster's roles and pids) on this host only (a remote member's pid is another host's); a remote controller's lateness is
/// attributed with cause `link`.
pub fn start_timing(
    cfg: &seat_protocol::config::RunSection,
    t0_ns: u64,
    procs: impl Iterator<Item = (Role, u32)>,
    remote: &[RemoteMember],
    out: &std::path::Path,
) -> anyhow::Result<crate::timing::Timing> {
    let pids: Vec<(String, u32)> = procs
        .filter(|(role, _)| !remote.iter().any(|m| m.role == *role))
        .map(|(role, pid)| (role.as_str().to_string(), pid))
        .collect();
    let mut t = crate::timing::Timing::start(cfg, t0_ns, &pids, out)?;
    t.remote_controller(remote.iter().any(|m| m.role == Role::Controller));
    Ok(t)
}

/// What the remote members' hosts said of their lives since the last call (issue 23):
/// a death and a rejoin as fault lines for the report (`tick K: …`, K the newest tick
/// recorded or seen); the attribution gives the death's missing commands their own cause.
pub fn member_states(
    svc: &crate::services::RunServices,
    timing: &mut crate::timing::Timing,
    tick: i64,
) -> anyhow::Result<Vec<String>> {
    let mut lines = Vec::new();
    svc.drain_member_states(|m| lines.extend(timing.member_state(&m)))?;
    Ok(lines
        .into_iter()
        .map(|what| format!("tick {tick}: {what}"))
        .collect())
}

/// The link's share of a remote controller's loop and the clock offset, row by row.
#[derive(Debug, Default)]
pub struct LinkClock {
    prev: Option<Row>,
    /// t3 − t2: the controller's own time, its clock only.
    remote: LatencyHist,
    /// δ: the round trip minus the controller's own time.
    link: LatencyHist,
    /// t2 − t1 and t3 − t4 raw (θ still in them), shifted by θ at the end.
    wakeup_raw: LatencyHist,
    return_raw: LatencyHist,
    /// (δ, θ) of the tick with the smallest δ.
    best: Option<(i64, i64)>,
    samples: u64,
}

impl LinkClock {
    /// Takes the next recorded row (tick order).
    pub fn push(&mut self, r: &Row) {
        if let Some(p) = &self.prev {
            let (y, c) = (&p.telemetry, &p.command);
            let t4 = r.telemetry.command_arrival_ns;
            let answered = c.publish_ns > 0 && c.seq == y.seq && c.receive_ns > 0;
            if answered && t4 > 0 && r.telemetry.seq == y.seq + 1 {
                let (t1, t2, t3, t4) = (
                    y.publish_ns as i64,
                    c.receive_ns as i64,
                    c.publish_ns as i64,
                    t4 as i64,
                );
                let delta = (t4 - t1) - (t3 - t2);
                let theta = ((t2 - t1) + (t3 - t4)) / 2;
                self.remote.record_signed(t3 - t2);
                self.link.record_signed(delta);
                self.wakeup_raw.record_signed(t2 - t1);
                self.return_raw.record_signed(t4 - t3);
                if self.best.is_none_or(|(d, _)| delta < d) {
                    self.best = Some((delta, theta));
                }
                self.samples += 1;
            }
        }
        self.prev = Some(*r);
    }

    /// θ, ns, and its error bound, ns (None: no tick had a full round trip).
    pub fn offset(&self) -> Option<(i64, i64)> {
        self.best.map(|(d, t)| (t, d.max(0) / 2))
    }

    /// The `link` section of report.json; `round_trip`: the run's sensor_to_command.
    pub fn section(&self, remote: &[RemoteMember], round_trip: Option<LatencySummary>) -> Link {
        let shifted = |h: &LatencyHist, by: i64| -> Option<Shifted> {
            if h.count() == 0 {
                return None;
            }
            let s = h.summary();
            let f = |v: i64| v - by;
            Some(Shifted {
                count: s.count,
                p50: f(s.p50),
                p99: f(s.p99),
                p999: f(s.p999),
                min: f(s.min),
                max: f(s.max),
            })
        };
        let (theta, err) = self.offset().unzip();
        let th = theta.unwrap_or(0);
        Link {
            remote_members: remote
                .iter()
                .map(|m| RemoteEntry {
                    role: m.role.as_str().into(),
                    via: m.via.clone(),
                })
                .collect(),
            round_trip_ns: round_trip,
            round_trip_note: "sensors published → command arrived, both stamped on the plant's host (the report's sensor_to_command)".into(),
            controller_own_ns: summary(&self.remote),
            link_both_ways_ns: summary(&self.link),
            clock_offset_ns: theta,
            clock_offset_error_ns: err,
            clock_offset_samples: self.samples,
            clock_offset_method: "NTP clock filter: theta = ((t2-t1)+(t3-t4))/2 of the tick with the smallest delta = (t4-t1)-(t3-t2); error bound delta_min/2".into(),
            corrected_ns: Corrected {
                controller_wakeup: theta.and_then(|_| shifted(&self.wakeup_raw, th)),
                command_return: theta.and_then(|_| shifted(&self.return_raw, -th)),
            },
            not_reported: Hist::FROM_ROWS.into_iter().filter(|h| h.cross_host()).collect(),
        }
    }
}

fn summary(h: &LatencyHist) -> Option<LatencySummary> {
    (h.count() > 0).then(|| h.summary())
}

/// The console's line of a remote run's link.
pub fn console_line(l: &Link, header_line: &str) -> String {
    let rt = l.round_trip_ns.as_ref();
    format!(
        "bridge: link ({header_line}): round trip p50 {} µs, p99 {} µs, p99.9 {} µs; clock offset {} ± {} µs\n",
        us(rt.map(|s| s.p50)),
        us(rt.map(|s| s.p99)),
        us(rt.map(|s| s.p999)),
        us(l.clock_offset_ns),
        us(l.clock_offset_error_ns),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(seq: u64, publish: u64, arrival: u64, recv: u64, cpub: u64) -> Row {
        let mut r = Row::default();
        r.telemetry.seq = seq;
        r.telemetry.publish_ns = publish;
        r.telemetry.command_arrival_ns = arrival;
        r.command.seq = seq;
        r.command.receive_ns = recv;
        r.command.publish_ns = cpub;
        r
    }

    #[test]
    fn the_offset_comes_from_the_tightest_round_trip_within_its_bound() {
        // Remote clock = plant clock + 5 ms. Tick 0: 100 µs out, 20 µs law, 300 µs back
        // (asymmetric); tick 1: 50 µs each way.
        let off = 5_000_000u64;
        let mut c = LinkClock::default();
        c.push(&row(0, 1_000_000, 0, 1_100_000 + off, 1_120_000 + off));
        c.push(&row(
            1,
            2_000_000,
            1_420_000,
            2_050_000 + off,
            2_070_000 + off,
        ));
        c.push(&row(2, 3_000_000, 2_120_000, 0, 0));
        let (theta, err) = c.offset().unwrap();
        assert_eq!(err, 50_000);
        assert!((theta - off as i64).abs() <= err, "{theta}");
        assert_eq!(theta, off as i64);
        assert_eq!(c.samples, 2);
    }

    #[test]
    fn remote_flags_are_checked() {
        let m = parse(&["controller=zenoh tcp/10.0.0.1:7447".into()]).unwrap();
        assert_eq!(m[0].via, "zenoh tcp/10.0.0.1:7447");
        assert_eq!(parse(&["controller".into()]).unwrap()[0].via, DEFAULT_VIA);
        assert!(parse(&["plant".into()]).is_err());
        assert!(parse(&["controller=".into()]).is_err());
        assert!(parse(&["controller".into(), "controller".into()]).is_err());
    }
}
