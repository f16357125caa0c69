//! A member on another host in the live view (issue 23, item 3): when the plant host's
//! tunnel publishes its link status (`seat_protocol::live::LiveLink`), the overview says
//! that the controller is remote and over what, how the plant's host sees it (the link
//! up or silent since when, its last command's tick and how long ago it came), the live
//! tuning relayed, and shows the round trip as the link's: in a remote run sensors → command at
//! the plant *is* the link's round trip, p50/p99 of the last second.

use ratatui::style::{Color, Style};
use ratatui::text::Line;
use seat_protocol::get_text;
use seat_protocol::live::{LiveLink, LiveStatus};
use seat_run::latency::fmt_us;
use std::time::Duration;

/// A link status older than this is shown as silent (the tunnel publishes every 100 ms).
pub const SILENT_AFTER: Duration = Duration::from_secs(2);
/// The link is shown as up when the other host was heard from this recently, ms (the
/// controller's commands come every tick).
pub const UP_WITHIN_MS: i64 = 1000;

/// The round trip's line: p50/p99 of the last second, µs.
pub fn round_trip_line(s: &LiveStatus) -> String {
    let l = &s.sensor_to_command.last_s;
    format!(
        "link rt p50/p99 {}/{} µs",
        fmt_us(l.p50_ns as f64),
        fmt_us(l.p99_ns as f64)
    )
}

fn ago(ms: i64) -> String {
    match ms {
        ..1000 => format!("{ms} ms ago"),
        _ => format!("{:.1} s ago", ms as f64 / 1e3),
    }
}

/// `text` cut into lines of at most `width` characters at spaces (a longer word is a
/// line of its own, which the panel clips).
fn wrap(text: &str, width: usize) -> Vec<String> {
    let mut lines: Vec<String> = Vec::new();
    for word in text.split_whitespace() {
        match lines.last_mut() {
            Some(l) if l.chars().count() + 1 + word.chars().count() <= width => {
                l.push(' ');
                l.push_str(word);
            }
            _ => lines.push(word.to_string()),
        }
    }
    lines
}

/// The remote member's lines for a panel `width` wide; `age`: since the link status
/// came.
pub fn link_lines(l: &LiveLink, age: Duration, width: u16) -> Vec<Line<'static>> {
    let who = get_text(&l.remote);
    let warn = Style::new().fg(Color::Yellow);
    let state = if age >= SILENT_AFTER {
        Line::styled(
            format!("{who}: tunnel silent {:.0} s", age.as_secs_f64()),
            warn,
        )
    } else if (0..UP_WITHIN_MS).contains(&l.heard_ago_ms) {
        Line::from(format!("{who} remote: link up"))
    } else if l.heard_ago_ms < 0 {
        Line::styled(format!("{who} remote: not heard"), warn)
    } else {
        Line::styled(
            format!("{who} remote: silent {}", ago(l.heard_ago_ms)),
            warn,
        )
    };
    let mut v = vec![
        state,
        Line::from(match l.command_tick {
            ..0 => "last cmd none yet".to_string(),
            k => format!("last cmd k {k}, {}", ago(l.command_ago_ms)),
        }),
    ];
    let via = format!("via {}", get_text(&l.via));
    v.extend(
        wrap(&via, width.max(10) as usize)
            .into_iter()
            .map(Line::from),
    );
    if l.tune_asks > 0 {
        v.push(Line::from(format!(
            "tune {} sent {} ok {} lost",
            l.tune_asks, l.tune_answered, l.tune_unanswered
        )));
    }
    v
}

#[cfg(test)]
mod tests {
    use super::*;

    fn text(lines: &[Line]) -> String {
        lines
            .iter()
            .map(|l| l.to_string())
            .collect::<Vec<_>>()
            .join("\n")
    }

    #[test]
    fn the_remote_member_says_its_state_and_carrier() {
        let mut l = LiveLink {
            heard_ago_ms: 0,
            command_ago_ms: 1,
            command_tick: 5231,
            remote: seat_protocol::put_text("controller"),
            via: seat_protocol::put_text("seat-tunnel zenoh listen tcp/10.0.0.1:7447"),
            ..LiveLink::default()
        };
        let t = text(&link_lines(&l, Duration::ZERO, 30));
        assert!(t.contains("controller remote: link up"), "{t}");
        assert!(t.contains("last cmd k 5231, 1 ms ago"), "{t}");
        assert!(
            t.contains("via seat-tunnel zenoh listen\ntcp/10.0.0.1:7447"),
            "{t}"
        );
        assert!(t.lines().all(|l| l.chars().count() <= 30), "{t}");
        assert!(!t.contains("tune"), "{t}");
        l.heard_ago_ms = 2500;
        l.command_ago_ms = 2500;
        l.tune_asks = 2;
        l.tune_answered = 1;
        l.tune_unanswered = 1;
        let t = text(&link_lines(&l, Duration::ZERO, 30));
        assert!(
            t.contains("remote: silent 2.5 s ago") && t.contains("last cmd k 5231, 2.5 s ago"),
            "{t}"
        );
        assert!(t.contains("tune 2 sent 1 ok 1 lost"), "{t}");
        let t = text(&link_lines(&l, Duration::from_secs(3), 30));
        assert!(t.contains("tunnel silent 3 s"), "{t}");
        l.command_tick = -1;
        let t = text(&link_lines(&l, Duration::ZERO, 30));
        assert!(t.contains("last cmd none yet"), "{t}");
        let mut s = LiveStatus::default();
        s.sensor_to_command.last_s.p50_ns = 334_000;
        s.sensor_to_command.last_s.p99_ns = 970_000;
        assert_eq!(round_trip_line(&s), "link rt p50/p99 334.0/970.0 µs");
    }
}
