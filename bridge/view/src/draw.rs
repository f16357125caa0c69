//! Rendering the viewer: header, strip charts (min/max per column, so a peak narrower
//! than a column still shows), figures, latency, counters with causes, processes, gains,
//! footer. 80×24 shows everything of the overview; a smaller terminal drops the charts,
//! then the side panels, then shows one line; nothing here panics on any size.

use super::app::{App, Feed, STRIP_S, StripRow, View};
use ratatui::Frame;
use ratatui::layout::{Constraint, Layout, Rect};
use ratatui::style::{Color, Modifier, Style};
use ratatui::symbols::Marker;
use ratatui::text::{Line, Span};
use ratatui::widgets::{Axis, Block, Borders, Chart, Dataset, GraphType, Paragraph};
use seat_protocol::live::{LIVE_CAUSES, LiveLatency, LiveStatus, PROC_RUNNING};
use seat_protocol::{TICK_NS, get_text};
use seat_run::latency::fmt_us;

/// Smallest area that gets the strip charts.
const CHARTS_MIN: (u16, u16) = (60, 16);
/// Cause names in `LIVE_CAUSES` order, one letter each on the overview.
const CAUSES: [&str; LIVE_CAUSES] = ["host", "plant", "controller", "loop", "unattributed"];

/// Draws the whole screen.
pub fn draw(f: &mut Frame, app: &App) {
    let area = f.area();
    if area.width < 20 || area.height < 3 {
        f.render_widget(Paragraph::new(header_text(app)), area);
        return;
    }
    let [head, body, foot] = Layout::vertical([
        Constraint::Length(1),
        Constraint::Min(1),
        Constraint::Length(1),
    ])
    .areas(area);
    f.render_widget(
        Paragraph::new(header_text(app)).style(Style::new().add_modifier(Modifier::BOLD)),
        head,
    );
    f.render_widget(Paragraph::new(footer_text(app)), foot);
    let Some(s) = app.status.as_deref() else {
        f.render_widget(Paragraph::new(waiting_text(app)), body);
        return;
    };
    match app.view {
        View::Overview => overview(f, app, s, body),
        View::Timing => timing(f, s, body),
        View::Help => help(f, body),
    }
}

fn header_text(app: &App) -> String {
    let Some(s) = app.status.as_deref() else {
        return format!("seat-hil watch · run {} · {}", app.run, feed_word(app));
    };
    let pct = 100.0 * s.ticks as f64 / s.n_ticks.max(1) as f64;
    format!(
        "run {} · {} · {} · tick {}/{} ({pct:.0} %) · {:.1} s{}",
        app.run,
        if s.mode == 1 { "realtime" } else { "lockstep" },
        feed_word(app),
        s.ticks,
        s.n_ticks,
        s.elapsed_s,
        if app.paused() { " · PAUSED" } else { "" }
    )
}

fn feed_word(app: &App) -> String {
    match &app.feed {
        Feed::Waiting => "waiting".into(),
        Feed::Attached => "attached".into(),
        Feed::Live => "live".into(),
        Feed::Ended(_) => "ENDED".into(),
    }
}

fn waiting_text(app: &App) -> String {
    match &app.feed {
        Feed::Waiting => format!("waiting for run {}…", app.run),
        Feed::Attached => format!("run {}: attached, waiting for its first status…", app.run),
        Feed::Live => String::new(),
        Feed::Ended(why) => format!("run {}: {why}", app.run),
    }
}

fn footer_text(app: &App) -> Line<'static> {
    if let Some(line) = &app.input {
        return Line::from(vec![
            Span::styled("tune> ", Style::new().fg(Color::Yellow)),
            Span::raw(line.clone()),
            Span::styled("_", Style::new().add_modifier(Modifier::SLOW_BLINK)),
            Span::raw("  (Enter send, Esc cancel)"),
        ]);
    }
    if let Feed::Ended(why) = &app.feed {
        return Line::styled(why.clone(), Style::new().add_modifier(Modifier::BOLD));
    }
    let keys = if app.can_tune {
        "q quit · p pause · Tab view · t tune"
    } else {
        "q quit · p pause · Tab view · h help"
    };
    match &app.message {
        Some(m) => Line::from(format!("{m} · {keys}")),
        None => Line::from(keys),
    }
}

fn overview(f: &mut Frame, app: &App, s: &LiveStatus, area: Rect) {
    let (w, h) = CHARTS_MIN;
    if area.width < w || area.height < h {
        f.render_widget(Paragraph::new(figure_lines(app, s, area.width)), area);
        return;
    }
    let [charts, side] =
        Layout::horizontal([Constraint::Min(30), Constraint::Length(31)]).areas(area);
    let [acc, rel] =
        Layout::vertical([Constraint::Percentage(55), Constraint::Percentage(45)]).areas(charts);
    let strip = app.strip();
    let cols = acc.width.saturating_sub(8).max(1) as usize * 2;
    let newest = strip.last().map_or(0, |r| r.0);
    let floor = envelope(&strip, newest, cols, |r| r.1);
    let seat = envelope(&strip, newest, cols, |r| r.2);
    let reld = envelope(&strip, newest, cols, |r| r.3 * 1e3);
    chart(
        f,
        acc,
        "acceleration m/s² (floor, seat)",
        &[(&floor, Color::DarkGray), (&seat, Color::Cyan)],
    );
    chart(f, rel, "rel. displacement mm", &[(&reld, Color::Green)]);
    let block = Block::new().borders(Borders::LEFT);
    let inner = block.inner(side);
    f.render_widget(block, side);
    f.render_widget(Paragraph::new(figure_lines(app, s, inner.width)), inner);
}

/// Min and max of each of `cols` buckets over the last [`STRIP_S`], as (t − t_newest in
/// s, value) points in time order.
fn envelope(
    rows: &[StripRow],
    newest: u64,
    cols: usize,
    v: impl Fn(&StripRow) -> f64,
) -> Vec<(f64, f64)> {
    let tick_s = TICK_NS as f64 * 1e-9;
    let span = (STRIP_S / tick_s) as u64;
    let mut out = Vec::with_capacity(2 * cols);
    let mut bucket: Option<(usize, f64, f64, f64)> = None;
    for r in rows.iter().filter(|r| newest - r.0 < span) {
        let x = -((newest - r.0) as f64) * tick_s;
        let b = (((x + STRIP_S) / STRIP_S) * cols as f64) as usize;
        let y = v(r);
        if !y.is_finite() {
            continue;
        }
        bucket = match bucket {
            Some((i, bx, lo, hi)) if i == b => Some((i, bx, lo.min(y), hi.max(y))),
            Some((_, bx, lo, hi)) => {
                out.extend([(bx, lo), (bx, hi)]);
                Some((b, x, y, y))
            }
            None => Some((b, x, y, y)),
        };
    }
    if let Some((_, bx, lo, hi)) = bucket {
        out.extend([(bx, lo), (bx, hi)]);
    }
    out
}

fn chart(f: &mut Frame, area: Rect, title: &str, series: &[(&Vec<(f64, f64)>, Color)]) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for (pts, _) in series {
        for &(_, y) in pts.iter() {
            (lo, hi) = (lo.min(y), hi.max(y));
        }
    }
    if !(lo.is_finite() && hi.is_finite()) {
        (lo, hi) = (-1.0, 1.0);
    }
    let pad = ((hi - lo) * 0.05).max(1e-6);
    let (lo, hi) = (lo - pad, hi + pad);
    let sets = series
        .iter()
        .map(|(pts, c)| {
            Dataset::default()
                .marker(Marker::Braille)
                .graph_type(GraphType::Line)
                .style(Style::new().fg(*c))
                .data(pts)
        })
        .collect();
    let c = Chart::new(sets)
        .block(Block::new().title(title.to_string()))
        .x_axis(
            Axis::default()
                .bounds([-STRIP_S, 0.0])
                .labels(["-10 s", "0"]),
        )
        .y_axis(
            Axis::default()
                .bounds([lo, hi])
                .labels([format!("{lo:.2}"), format!("{hi:.2}")]),
        );
    f.render_widget(c, area);
}

fn num(x: f64, digits: usize) -> String {
    if x.is_finite() {
        format!("{x:.digits$}")
    } else {
        "—".into()
    }
}

fn causes_short(c: &[u64; LIVE_CAUSES]) -> String {
    let parts: Vec<String> = CAUSES
        .iter()
        .zip(c)
        .filter(|(_, n)| **n > 0)
        .map(|(name, n)| format!("{}{n}", &name[..1]))
        .collect();
    if parts.is_empty() {
        String::new()
    } else {
        format!(" ({})", parts.join(" "))
    }
}

/// The figures of the overview's side panel (also the whole body when small); with a
/// member on another host, the link's lines ([`crate::remote`]).
fn figure_lines(app: &App, s: &LiveStatus, width: u16) -> Vec<Line<'static>> {
    let link = app.link.as_ref();
    let bold = Style::new().add_modifier(Modifier::BOLD);
    let mut v = vec![
        Line::styled(
            format!(
                "SEAT win {} run {}",
                num(s.seat_window, 3),
                num(s.seat_run, 3)
            ),
            bold,
        ),
        Line::from(format!(
            "travel mm win {} run {}",
            num(s.travel_window_mm, 1),
            num(s.travel_run_mm, 1)
        )),
        Line::from(format!(
            "misses {}{}",
            s.misses,
            causes_short(&s.misses_by_cause)
        )),
        Line::from(format!(
            "budget {}{}",
            s.budget_violations,
            causes_short(&s.budget_by_cause)
        )),
        Line::from(format!(
            "safe {}{}",
            s.safe_ticks,
            causes_short(&s.safe_by_cause)
        )),
        Line::from(format!("underruns {}", s.underruns)),
    ];
    v.push(Line::from(match link {
        Some(_) => crate::remote::round_trip_line(s),
        None => latency_line("s→c", &s.sensor_to_command),
    }));
    v.push(Line::from(latency_line("late", &s.tick_lateness)));
    v.extend(gain_lines(s));
    for p in s.procs() {
        v.push(Line::from(proc_line(p)));
    }
    if let Some((l, at)) = link {
        v.extend(crate::remote::link_lines(l, at.elapsed(), width));
    }
    if width < 24 {
        v.truncate(3);
    }
    v
}

fn latency_line(name: &str, l: &LiveLatency) -> String {
    format!(
        "{name} p99 {}/{} µs",
        fmt_us(l.last_s.p99_ns as f64),
        fmt_us(l.run.p99_ns as f64)
    )
}

fn gain_lines(s: &LiveStatus) -> Vec<Line<'static>> {
    let g = &s.gains;
    let k = &g.gains;
    let mode = if g.active == 1 { "active" } else { "passive" };
    let changed = if g.changed_at_tick >= 0 {
        format!(", {} chg @ tick {}", g.changes, g.changed_at_tick)
    } else {
        String::new()
    };
    vec![
        Line::from(format!(
            "K1 {} K2 {} K3 {}",
            num(k.k1_v_s2_m, 3),
            num(k.k2_v_s_m, 3),
            num(k.k3_v_m, 3)
        )),
        Line::from(format!("{mode}{changed}")),
    ]
}

fn proc_line(p: &seat_protocol::live::LiveProc) -> String {
    let state = if p.state == PROC_RUNNING {
        format!("{}%", num(p.cpu_pct, 0))
    } else {
        "ended".into()
    };
    format!("{:<10} {:>7} {state}", get_text(&p.role), p.pid)
}

fn timing(f: &mut Frame, s: &LiveStatus, area: Rect) {
    let mut v = vec![Line::styled(
        "latency µs        p50    p99  p99.9    max",
        Style::new().add_modifier(Modifier::BOLD),
    )];
    for (name, l) in [
        ("sensor→command", &s.sensor_to_command),
        ("tick lateness", &s.tick_lateness),
    ] {
        for (span, p) in [("1 s", &l.last_s), ("run", &l.run)] {
            v.push(Line::from(format!(
                "{:<14}{span:>4} {:>6} {:>6} {:>6} {:>6}",
                name,
                fmt_us(p.p50_ns as f64),
                fmt_us(p.p99_ns as f64),
                fmt_us(p.p999_ns as f64),
                fmt_us(p.max_ns as f64)
            )));
        }
    }
    v.push(Line::from(format!(
        "ticks {:<9} host plant ctrl loop unattr",
        s.ticks
    )));
    for (name, total, c) in [
        ("misses", s.misses, &s.misses_by_cause),
        ("budget", s.budget_violations, &s.budget_by_cause),
        ("safe", s.safe_ticks, &s.safe_by_cause),
    ] {
        v.push(Line::from(format!(
            "{name:<7}{total:>7} {:>5} {:>5} {:>4} {:>4} {:>6}",
            c[0], c[1], c[2], c[3], c[4]
        )));
    }
    v.push(Line::from(format!(
        "attributed to tick {} (lags 32 ticks)",
        s.attributed_ticks
    )));
    v.extend(gain_lines(s));
    v.push(Line::from(format!(
        "set acc {} m/s² vel {} m/s disp {} m",
        num(s.gains.gains.acc_set_m_s2, 2),
        num(s.gains.gains.rel_vel_set_m_s, 3),
        num(s.gains.gains.rel_disp_set_m, 4)
    )));
    for p in s.procs() {
        v.push(Line::from(proc_line(p)));
    }
    let cut = get_text(&s.cut_short);
    if !cut.is_empty() {
        v.push(Line::from(format!("cut short: {cut}")));
    }
    f.render_widget(Paragraph::new(v), area);
}

fn help(f: &mut Frame, area: Rect) {
    let lines = [
        "q, Esc       quit the viewer (the run goes on)",
        "Ctrl-C       quit (bridge run --tui: stop the run)",
        "p, Space     pause / resume the strip charts",
        "Tab, v       next view (overview, timing, help)",
        "1, 2, h      overview, timing, help",
        "t, :         tuning line: K1=0.6 K3=5 (Enter sends)",
        "",
        "SEAT: ISO 2631-1 Wk, window = last 10 s; run = since",
        "the start after the settle time (the report's rule).",
        "s→c / late: p99 of the last second / of the run.",
        "Causes: h host, p plant, c controller, l loop, u unattributed.",
    ];
    f.render_widget(
        Paragraph::new(lines.iter().map(|l| Line::from(*l)).collect::<Vec<_>>()),
        area,
    );
}

#[cfg(test)]
mod tests {
    use super::*;
    use ratatui::Terminal;
    use ratatui::backend::TestBackend;
    use seat_protocol::live::{LivePhase, LiveProc};

    fn sample_app() -> App {
        let mut app = App::new("t1", true);
        let mut s = LiveStatus {
            ticks: 4321,
            n_ticks: 15000,
            mode: 1,
            seat_window: 0.8123,
            seat_run: 0.79,
            travel_window_mm: 40.0,
            misses: 3,
            strip_len: 100,
            strip_first_tick: 4221,
            n_procs: 1,
            phase: LivePhase::Run as u32,
            ..LiveStatus::default()
        };
        s.misses_by_cause[0] = 3;
        s.procs[0] = LiveProc {
            role: seat_protocol::put_text("plant"),
            pid: 42,
            state: PROC_RUNNING,
            cpu_pct: 12.0,
        };
        for i in 0..100 {
            s.seat_acc_m_s2[i] = (i as f64 * 0.1).sin();
            s.floor_acc_m_s2[i] = (i as f64 * 0.05).cos();
            s.rel_disp_m[i] = 0.135 + 0.01 * (i as f64 * 0.02).sin();
        }
        app.on_status(&s);
        app
    }

    fn screen(app: &App, w: u16, h: u16) -> String {
        let mut t = Terminal::new(TestBackend::new(w, h)).unwrap();
        t.draw(|f| draw(f, app)).unwrap();
        let buf = t.backend().buffer().clone();
        let mut out = String::new();
        for y in 0..h {
            for x in 0..w {
                out.push_str(buf[(x, y)].symbol());
            }
            out.push('\n');
        }
        out
    }

    #[test]
    fn at_80x24_the_overview_shows_ticks_seat_counters_and_charts() {
        let app = sample_app();
        let text = screen(&app, 80, 24);
        assert!(text.contains("tick 4321/15000"), "{text}");
        assert!(text.contains("SEAT win 0.812 run 0.790"), "{text}");
        assert!(text.contains("misses 3 (h3)"), "{text}");
        assert!(text.contains("acceleration"), "{text}");
        assert!(text.contains("plant"), "{text}");
    }

    #[test]
    fn every_size_renders_without_panic_and_small_ones_drop_panels() {
        let mut app = sample_app();
        for view in [View::Overview, View::Timing, View::Help] {
            app.view = view;
            for w in [1u16, 5, 19, 20, 30, 59, 60, 80, 120] {
                for h in [1u16, 2, 3, 5, 10, 15, 16, 24, 40] {
                    let _ = screen(&app, w, h);
                }
            }
        }
        app.view = View::Overview;
        let small = screen(&app, 40, 12);
        assert!(small.contains("SEAT win"), "{small}");
        assert!(!small.contains("acceleration"), "charts dropped: {small}");
        let waiting = App::new("t2", false);
        assert!(screen(&waiting, 80, 24).contains("waiting for run t2"));
    }

    #[test]
    fn the_envelope_keeps_a_one_sample_peak() {
        let rows: Vec<StripRow> = (0..10_000u64)
            .map(|k| (k, 0.0, if k == 5003 { 9.0 } else { 0.0 }, 0.0))
            .collect();
        let e = envelope(&rows, 9_999, 40, |r| r.2);
        assert!(e.iter().any(|p| p.1 == 9.0));
        assert!(e.len() <= 2 * 41);
    }
}
