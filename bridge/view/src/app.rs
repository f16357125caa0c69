//! The viewer's state and its keys, apart from the terminal: [`App::on_status`] takes
//! each [`LiveStatus`], [`App::on_key`] each key, and `draw` renders what is here. Driven
//! in-process by the unit tests (ratatui's `TestBackend`).

use crossterm::event::{KeyCode, KeyEvent, KeyEventKind, KeyModifiers};
use seat_protocol::live::{LiveLink, LivePhase, LiveStatus};
use std::collections::VecDeque;
use std::time::Instant;

/// Seconds of strip chart the viewer keeps.
pub const STRIP_S: f64 = 10.0;
/// Rows of strip chart the viewer keeps (10 s at 1 kHz).
pub const STRIP_ROWS: usize = 10_000;

/// One row of the strip: tick, floor and seat acceleration (m/s²), relative
/// displacement (m).
pub type StripRow = (u64, f64, f64, f64);

/// The viewer's screens.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum View {
    /// Strip charts and the figures.
    Overview,
    /// Latency, counters by cause, processes, gains.
    Timing,
    /// The keys.
    Help,
}

impl View {
    fn next(self) -> View {
        match self {
            View::Overview => View::Timing,
            View::Timing => View::Help,
            View::Help => View::Overview,
        }
    }
}

/// Where the viewer's feed is.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Feed {
    /// The run's status service does not exist yet.
    Waiting,
    /// Subscribed, no status yet.
    Attached,
    /// Statuses arriving.
    Live,
    /// The run has ended (the reason); the last screen stays.
    Ended(String),
}

/// What a key asks of the loop around the app.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Action {
    /// Nothing beyond redrawing.
    None,
    /// Leave the viewer (the run goes on).
    Quit,
    /// Ctrl-C: leave the viewer (in `bridge run --tui`: stop the run, as Ctrl-C does
    /// without the view).
    Interrupt,
    /// Send this tuning line (`K1=0.6 K3=5`).
    Tune(String),
}

/// The viewer's state.
pub struct App {
    /// The run watched.
    pub run: String,
    /// Where the feed is.
    pub feed: Feed,
    /// The newest status.
    pub status: Option<Box<LiveStatus>>,
    strip: VecDeque<StripRow>,
    frozen: Option<Vec<StripRow>>,
    /// The screen shown.
    pub view: View,
    /// The tuning line being typed (None: not typing).
    pub input: Option<String>,
    /// The last tuning reply or note.
    pub message: Option<String>,
    /// Whether tuning keys are offered.
    pub can_tune: bool,
    /// The newest link status (a member on another host) and when it came.
    pub link: Option<(LiveLink, Instant)>,
}

impl App {
    /// A viewer of run `run`.
    pub fn new(run: &str, can_tune: bool) -> App {
        App {
            run: run.to_string(),
            feed: Feed::Waiting,
            status: None,
            strip: VecDeque::with_capacity(STRIP_ROWS),
            frozen: None,
            view: View::Overview,
            input: None,
            message: None,
            can_tune,
            link: None,
        }
    }

    /// Takes the plant host's tunnel's newest link status.
    pub fn on_link(&mut self, l: LiveLink) {
        self.link = Some((l, Instant::now()));
    }

    /// Takes one status: the figures replace the last ones, the strip rows are appended
    /// (a gap or a restart of the tick count restarts the strip at the new rows).
    pub fn on_status(&mut self, s: &LiveStatus) {
        for row in s.strip() {
            if self.strip.back().is_some_and(|b| row.0 <= b.0) {
                self.strip.clear();
            }
            if self.strip.len() == STRIP_ROWS {
                self.strip.pop_front();
            }
            self.strip.push_back(row);
        }
        let newest = self.strip.back().map_or(0, |b| b.0);
        while self
            .strip
            .front()
            .is_some_and(|f| newest - f.0 >= STRIP_ROWS as u64)
        {
            self.strip.pop_front();
        }
        if s.live_phase() == Some(LivePhase::Ended) {
            self.feed = Feed::Ended("the run has ended".into());
        } else if !matches!(self.feed, Feed::Ended(_)) {
            self.feed = Feed::Live;
        }
        match &mut self.status {
            Some(b) => **b = *s,
            None => self.status = Some(Box::new(*s)),
        }
    }

    /// The strip rows to draw: the live ones, or those frozen by the pause key.
    pub fn strip(&self) -> Vec<StripRow> {
        match &self.frozen {
            Some(f) => f.clone(),
            None => self.strip.iter().copied().collect(),
        }
    }

    /// Whether the charts are paused.
    pub fn paused(&self) -> bool {
        self.frozen.is_some()
    }

    /// Takes one key.
    pub fn on_key(&mut self, k: KeyEvent) -> Action {
        if k.kind == KeyEventKind::Release {
            return Action::None;
        }
        if k.modifiers.contains(KeyModifiers::CONTROL) && k.code == KeyCode::Char('c') {
            return Action::Interrupt;
        }
        if let Some(line) = &mut self.input {
            match k.code {
                KeyCode::Enter => {
                    let text = line.trim().to_string();
                    self.input = None;
                    if !text.is_empty() {
                        self.message = Some(format!("sending: {text}"));
                        return Action::Tune(text);
                    }
                }
                KeyCode::Esc => self.input = None,
                KeyCode::Backspace => {
                    line.pop();
                }
                KeyCode::Char(c) if line.len() < 120 => line.push(c),
                _ => {}
            }
            return Action::None;
        }
        match k.code {
            KeyCode::Char('q') | KeyCode::Esc => return Action::Quit,
            KeyCode::Char('p') | KeyCode::Char(' ') => {
                self.frozen = match self.frozen {
                    Some(_) => None,
                    None => Some(self.strip.iter().copied().collect()),
                }
            }
            KeyCode::Tab | KeyCode::Char('v') => self.view = self.view.next(),
            KeyCode::Char('1') => self.view = View::Overview,
            KeyCode::Char('2') => self.view = View::Timing,
            KeyCode::Char('h') | KeyCode::Char('?') => self.view = View::Help,
            KeyCode::Char('t') | KeyCode::Char(':') if self.can_tune => {
                self.input = Some(String::new())
            }
            KeyCode::Char('t') | KeyCode::Char(':') => {
                self.message = Some("tuning is not available in this build".into())
            }
            _ => {}
        }
        Action::None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn key(c: KeyCode) -> KeyEvent {
        KeyEvent::new(c, KeyModifiers::NONE)
    }

    fn status_with_rows(first: u64, n: u32) -> LiveStatus {
        let mut s = LiveStatus {
            strip_first_tick: first,
            strip_len: n,
            ..LiveStatus::default()
        };
        for i in 0..n as usize {
            s.seat_acc_m_s2[i] = (first + i as u64) as f64;
        }
        s
    }

    #[test]
    fn the_strip_keeps_ten_seconds_and_restarts_at_a_new_run() {
        let mut a = App::new("x", false);
        for f in 0..120 {
            a.on_status(&status_with_rows(f * 100, 100));
        }
        let s = a.strip();
        assert_eq!(s.len(), STRIP_ROWS);
        assert_eq!(s.last().unwrap().0, 11_999);
        assert_eq!(s[0].0, 2000);
        a.on_status(&status_with_rows(0, 10));
        assert_eq!(a.strip().len(), 10, "ticks going back: a new strip");
        assert_eq!(a.feed, Feed::Live);
    }

    #[test]
    fn pause_freezes_the_charts_and_keys_quit_or_tune() {
        let mut a = App::new("x", true);
        a.on_status(&status_with_rows(0, 100));
        assert_eq!(a.on_key(key(KeyCode::Char('p'))), Action::None);
        a.on_status(&status_with_rows(100, 100));
        assert_eq!(a.strip().len(), 100, "paused");
        a.on_key(key(KeyCode::Char(' ')));
        assert_eq!(a.strip().len(), 200, "resumed");
        a.on_key(key(KeyCode::Tab));
        assert_eq!(a.view, View::Timing);
        a.on_key(key(KeyCode::Char('t')));
        for c in "K1=0.6".chars() {
            a.on_key(key(KeyCode::Char(c)));
        }
        assert_eq!(a.on_key(key(KeyCode::Char('q'))), Action::None, "typing");
        a.on_key(key(KeyCode::Backspace));
        assert_eq!(a.on_key(key(KeyCode::Enter)), Action::Tune("K1=0.6".into()));
        assert_eq!(a.on_key(key(KeyCode::Char('q'))), Action::Quit);
        assert_eq!(a.on_key(key(KeyCode::Esc)), Action::Quit);
        let ctrl_c = KeyEvent::new(KeyCode::Char('c'), KeyModifiers::CONTROL);
        assert_eq!(a.on_key(ctrl_c), Action::Interrupt);
    }

    #[test]
    fn the_last_status_says_the_run_ended() {
        let mut a = App::new("x", false);
        let mut s = status_with_rows(0, 1);
        s.phase = LivePhase::Ended as u32;
        a.on_status(&s);
        assert!(matches!(a.feed, Feed::Ended(_)));
        a.on_key(key(KeyCode::Char('t')));
        assert!(a.input.is_none() && a.message.is_some());
    }
}
