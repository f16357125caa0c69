//! The live view (issue 11, item 1): `bridge watch RUN` from any terminal, and the same
//! view inside `bridge run --tui` on a thread of its own. Both read the run's status
//! service (`seat_protocol::live`) as a subscriber only ([`source`]), keep their own 10 s strip
//! ([`app`]) and draw with ratatui on crossterm ([`draw`]) at the status rate (10 Hz),
//! polling keys every 50 ms. Quitting the viewer closes its subscriber and nothing else.

pub mod app;
pub mod draw;
pub mod remote;
pub mod source;

use anyhow::Context;
use app::{Action, App, Feed};
use crossterm::event::{self, Event};
use crossterm::execute;
use crossterm::terminal::{
    EnterAlternateScreen, LeaveAlternateScreen, disable_raw_mode, enable_raw_mode,
};
use ratatui::Terminal;
use ratatui::backend::CrosstermBackend;
use source::{Polled, StatusSource};
use std::io::{IsTerminal, Stdout};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// `bridge watch`.
#[derive(Debug, Clone, clap::Args)]
pub struct WatchArgs {
    /// The run to watch (its `--run` name); the viewer waits for it if it has not
    /// started.
    pub run: String,
}

/// Sends one tuning line (`K1=0.6 K3=5`, all or nothing) of run `run` to its controller
/// and says what became of it, in one line (the view knows no tuning client; whoever opens
/// the view gives it one).
pub type Tune = fn(run: &str, line: &str) -> String;

/// Where the viewer runs.
#[derive(Debug, Clone)]
enum Host {
    /// `bridge watch`: its own process.
    Watch,
    /// `bridge run --tui`: a thread of the bridge; Ctrl-C stops the run; the flag set:
    /// close now (the run failed).
    InsideRun(Arc<AtomicBool>),
}

impl Host {
    /// True when the view must close now.
    fn must_close(&self) -> bool {
        match self {
            Host::Watch => seat_protocol::signals::stop_requested(),
            Host::InsideRun(abandon) => abandon.load(Ordering::Relaxed),
        }
    }
}

/// The terminal in raw mode on the alternate screen, restored when dropped.
struct Screen {
    term: Terminal<CrosstermBackend<Stdout>>,
}

impl Screen {
    fn open() -> anyhow::Result<Screen> {
        if !std::io::stdout().is_terminal() {
            anyhow::bail!("the live view needs a terminal on stdout (it is not one)");
        }
        enable_raw_mode().context("terminal: raw mode")?;
        let mut out = std::io::stdout();
        if let Err(e) = execute!(out, EnterAlternateScreen) {
            let _ = disable_raw_mode();
            return Err(e).context("terminal: alternate screen");
        }
        let term = Terminal::new(CrosstermBackend::new(out)).context("terminal")?;
        let mut s = Screen { term };
        s.term.hide_cursor().context("terminal: cursor")?;
        s.term.clear().context("terminal: clear")?;
        Ok(s)
    }
}

impl Drop for Screen {
    fn drop(&mut self) {
        let _ = disable_raw_mode();
        let _ = execute!(self.term.backend_mut(), LeaveAlternateScreen);
        let _ = self.term.show_cursor();
    }
}

/// The nice value of the viewer's thread where SCHED_IDLE is refused (a kernel without
/// it): +10.
pub const VIEWER_NICE: i32 = 10;

/// How the viewer defers to the rig (issue 24, item 4): its thread — the process of
/// `bridge watch`, the `tui` thread of `bridge run --tui`, never the bridge's own — runs
/// at SCHED_IDLE, so it gets a CPU only when neither the rig nor anything else wants it.
/// At nice +10 a viewer waking 20 times a second still preempted the plant on this
/// 2-core host (tools/scripts/watch_cost.sh: the plant's misses ×3.7 at the median of 6
/// pairs); an idle-class thread cannot preempt a normal one. On a host with both CPUs
/// busy the view may lag by seconds: the bridge's clean-up of the run's namespace waits
/// at most 3 s for the viewer's node to leave (`seat_bridge::services`), and the run's
/// data never waits for a viewer.
/// Both refused: the view runs at the priority it has.
fn defer_to_the_rig() {
    let p = libc::sched_param { sched_priority: 0 };
    // SAFETY: p is a valid sched_param; pid 0 is the calling thread (Linux).
    if unsafe { libc::sched_setscheduler(0, libc::SCHED_IDLE, &p) } != 0 {
        // SAFETY: setpriority has no memory preconditions; `who` 0 is the calling thread.
        unsafe { libc::setpriority(libc::PRIO_PROCESS, 0, VIEWER_NICE) };
    }
}

/// `bridge watch RUN`: returns the exit code (0: quit by key; 2: bad input).
pub fn watch(a: &WatchArgs, tune: Tune) -> anyhow::Result<i32> {
    seat_protocol::check_run_name(&a.run).context("bridge watch RUN")?;
    seat_protocol::owner::not_yours(&a.run)?;
    seat_protocol::signals::install_stop_handler();
    let source = StatusSource::new(&a.run)?;
    defer_to_the_rig();
    let mut screen = Screen::open()?;
    let mut app = App::new(&a.run, true);
    view_loop(&mut screen, &mut app, source, Host::Watch, tune)?;
    Ok(0)
}

/// The view of `bridge run --tui` on its own thread, reading the status the supervisor
/// publishes. [`InsideView::wait_for_quit`] after the run (the user quits the view);
/// dropped without it (the run failed), the view closes at once and restores the
/// terminal before the error is printed.
pub struct InsideView {
    handle: Option<std::thread::JoinHandle<anyhow::Result<()>>>,
    abandon: Arc<AtomicBool>,
}

impl InsideView {
    /// Starts the view of run `run` (stdout must be a terminal).
    pub fn spawn(run: &str, tune: Tune) -> anyhow::Result<InsideView> {
        if !std::io::stdout().is_terminal() {
            anyhow::bail!("--tui: stdout is not a terminal (allowed: a terminal; drop --tui)");
        }
        let run = run.to_string();
        let abandon = Arc::new(AtomicBool::new(false));
        let flag = abandon.clone();
        let handle = std::thread::Builder::new()
            .name("tui".into())
            .spawn(move || {
                // iceoryx2's ipc ports are not Send: the view makes its own here.
                let source = StatusSource::new(&run)?;
                defer_to_the_rig();
                let mut screen = Screen::open()?;
                let mut app = App::new(&run, true);
                view_loop(&mut screen, &mut app, source, Host::InsideRun(flag), tune)
            })?;
        Ok(InsideView {
            handle: Some(handle),
            abandon,
        })
    }

    /// [`InsideView::spawn`] when `tui` (`bridge run --tui`), else nothing.
    pub fn spawn_if(tui: bool, run: &str, tune: Tune) -> anyhow::Result<Option<InsideView>> {
        tui.then(|| InsideView::spawn(run, tune)).transpose()
    }

    /// Waits for the user to quit the view (after the run has ended); a failure of the
    /// view is said on stderr, the run's results stand. None: no view.
    pub fn wait_for_quit(view: Option<InsideView>) {
        let Some(mut view) = view else {
            return;
        };
        match view.handle.take().map(std::thread::JoinHandle::join) {
            Some(Ok(Err(e))) => eprintln!("bridge: live view: {e:#}"),
            Some(Err(_)) => eprintln!("bridge: live view: the view's thread panicked"),
            _ => {}
        }
    }
}

impl Drop for InsideView {
    fn drop(&mut self) {
        if let Some(h) = self.handle.take() {
            self.abandon.store(true, Ordering::Relaxed);
            let _ = h.join();
        }
    }
}

/// Polls the feed and the keys, draws when something changed (at most every 50 ms, at
/// least every second), until the user quits.
fn view_loop(
    screen: &mut Screen,
    app: &mut App,
    mut source: StatusSource,
    host: Host,
    tune: Tune,
) -> anyhow::Result<()> {
    let mut last_draw: Option<Instant> = None;
    loop {
        let mut dirty = false;
        let polled = source.poll(|s| {
            app.on_status(s);
            dirty = true;
        })?;
        if let Some(l) = source.poll_link() {
            app.on_link(l);
        }
        dirty |= note_feed(app, polled, &host);
        if dirty || last_draw.is_none_or(|t| t.elapsed() >= Duration::from_secs(1)) {
            screen.term.draw(|f| draw::draw(f, app))?;
            last_draw = Some(Instant::now());
        }
        if host.must_close() {
            return Ok(());
        }
        if !event::poll(Duration::from_millis(50))? {
            continue;
        }
        match event::read()? {
            Event::Key(k) => match app.on_key(k) {
                Action::Quit => return Ok(()),
                Action::Interrupt => {
                    if matches!(host, Host::InsideRun(_)) {
                        // Raw mode turns Ctrl-C into a key: hand it to the run's stop
                        // handler, as the terminal would without the view.
                        // SAFETY: raise has no preconditions.
                        unsafe { libc::raise(libc::SIGINT) };
                    }
                    return Ok(());
                }
                Action::Tune(line) => {
                    screen.term.draw(|f| draw::draw(f, app))?;
                    app.message = Some(tune(&app.run, &line));
                }
                Action::None => {}
            },
            Event::Resize(_, _) => screen.term.autoresize()?,
            _ => {}
        }
        last_draw = None;
    }
}

/// Moves the app's feed state along; true when it changed.
fn note_feed(app: &mut App, polled: Polled, host: &Host) -> bool {
    let next = match polled {
        Polled::Waiting => Feed::Waiting,
        Polled::Attached if app.status.is_none() => Feed::Attached,
        Polled::Attached => return false,
        Polled::Ended(why) => Feed::Ended(match host {
            Host::Watch => format!("{why}; q quits"),
            Host::InsideRun(_) => format!("{why}; q shows the summary"),
        }),
    };
    if app.feed == next {
        return false;
    }
    app.feed = next;
    true
}
