//! The relay without a network: the plant host's side in one run namespace, the
//! controller host's in another, and the test in the link's place copying `tune-ask` one
//! way and `tune-answer` the other (or not: a link that carries nothing).

use super::*;
use seat_protocol::tuning::{TUNE_APPLIED, TUNE_REFUSED, create_tune, get_text};

type Svc<T> = PubSub<T>;

/// Both namespaces, removed however the test ends.
struct Runs(String, String);

impl Drop for Runs {
    fn drop(&mut self) {
        for r in [&self.0, &self.1] {
            let _ = seat_protocol::names::clean_up_namespace(r, Duration::ZERO);
        }
    }
}

/// The test's stand-in for the link: the services as the link would mirror them on the
/// controller's host, and ports that copy between the hosts.
struct FakeLink {
    ask_in: Subscriber<ipc::Service, TuneAsk, ()>,
    ask_out: Publisher<ipc::Service, TuneAsk, ()>,
    answer_in: Subscriber<ipc::Service, TuneAnswer, ()>,
    answer_out: Publisher<ipc::Service, TuneAnswer, ()>,
    _svcs: (Svc<TuneAsk>, Svc<TuneAnswer>, Svc<TuneAsk>, Svc<TuneAnswer>),
}

impl FakeLink {
    fn new(a: &Node<ipc::Service>, b: &Node<ipc::Service>, ra: &str, rb: &str) -> FakeLink {
        let never = || false;
        let t = Duration::from_secs(5);
        let ask_a = open_pubsub::<TuneAsk>(a, ra, Stream::TuneAsk, t, &never).unwrap();
        let answer_a = open_pubsub::<TuneAnswer>(a, ra, Stream::TuneAnswer, t, &never).unwrap();
        let ask_b = create_pubsub::<TuneAsk>(b, rb, Stream::TuneAsk).unwrap();
        let answer_b = create_pubsub::<TuneAnswer>(b, rb, Stream::TuneAnswer).unwrap();
        FakeLink {
            ask_in: ask_a.subscriber_builder().create().unwrap(),
            ask_out: ask_b.publisher_builder().create().unwrap(),
            answer_in: answer_b.subscriber_builder().create().unwrap(),
            answer_out: answer_a.publisher_builder().create().unwrap(),
            _svcs: (ask_a, answer_a, ask_b, answer_b),
        }
    }

    fn carry(&self) {
        while let Ok(Some(s)) = self.ask_in.receive() {
            seat_protocol::ports::publish(&self.ask_out, *s).unwrap();
        }
        while let Ok(Some(s)) = self.answer_in.receive() {
            seat_protocol::ports::publish(&self.answer_out, *s).unwrap();
        }
    }

    /// A link that carries nothing: what it has is lost.
    fn drop_all(&self) {
        while let Ok(Some(_)) = self.ask_in.receive() {}
        while let Ok(Some(_)) = self.answer_in.receive() {}
    }
}

fn node(run: &str, name: &str) -> Node<ipc::Service> {
    seat_protocol::run_node(run, name).unwrap()
}

fn k1(value: f64) -> TuneRequest {
    let mut r = TuneRequest {
        n: 1,
        source: put_text("test"),
        ..TuneRequest::default()
    };
    r.values[0] = value;
    r
}

/// Both hosts' relays, the bridge's tuning service and a client on A, a controller's
/// server on B, the fake link; polled until both relays have their ports.
struct Pair {
    client: Client<ipc::Service, TuneRequest, (), TuneResponse, ()>,
    server: Server<ipc::Service, TuneRequest, (), TuneResponse, ()>,
    plant: PlantSide,
    member: MemberSide,
    link: FakeLink,
    _held: (TuneService, Node<ipc::Service>, Node<ipc::Service>),
    _runs: Runs,
}

impl Pair {
    fn new(tag: &str) -> Pair {
        let id = std::process::id() % 100_000;
        let runs = Runs(format!("rl{tag}a{id}"), format!("rl{tag}b{id}"));
        let (ra, rb) = (runs.0.clone(), runs.1.clone());
        let bridge = node(&ra, "bridge");
        let tune_a = create_tune(&bridge, &ra).unwrap();
        let client = tune_a.client_builder().create().unwrap();
        let plant = PlantSide::start(node(&ra, "relay-a"), &ra, "test", 300).unwrap();
        let member = MemberSide::start(node(&rb, "relay-b"), &rb).unwrap();
        let controller = node(&rb, "controller");
        let never = || false;
        let server = open_tune(&controller, &rb, Duration::from_secs(5), &never)
            .unwrap()
            .server_builder()
            .create()
            .unwrap();
        let link = FakeLink::new(&bridge, &controller, &ra, &rb);
        let mut p = Pair {
            client,
            server,
            plant,
            member,
            link,
            _held: (tune_a, bridge, controller),
            _runs: runs,
        };
        p.until(true, |p| {
            p.plant.server.is_some() && p.member.asks.is_some()
        });
        p
    }

    /// Polls both sides, carrying (or dropping) between them, until `done` or 5 s.
    fn until(&mut self, carry: bool, mut done: impl FnMut(&Pair) -> bool) {
        let start = Instant::now();
        while !done(self) {
            assert!(start.elapsed() < Duration::from_secs(5), "not done in 5 s");
            self.plant.poll();
            if carry {
                self.link.carry();
            } else {
                self.link.drop_all();
            }
            self.member.poll();
            std::thread::sleep(Duration::from_millis(1));
        }
    }

    /// Sends K1 = `v`; the controller answering with `answer` (None: holding it); the
    /// response and how long it took.
    fn ask(
        &mut self,
        v: f64,
        carry: bool,
        answer: Option<TuneResponse>,
    ) -> (TuneResponse, Duration) {
        let pending = self.client.send_copy(k1(v)).unwrap();
        let start = Instant::now();
        let got = std::cell::Cell::new(None);
        let held = std::cell::RefCell::new(Vec::new());
        self.until(carry, |p| {
            if let Ok(Some(r)) = p.server.receive() {
                match answer {
                    Some(a) => r.send_copy(a).unwrap(),
                    None => held.borrow_mut().push(r),
                }
            }
            got.set(pending.receive().unwrap().map(|r| *r.payload()));
            got.get().is_some()
        });
        (got.get().unwrap(), start.elapsed())
    }
}

#[test]
fn the_controllers_answer_comes_back_as_it_gave_it() {
    let mut p = Pair::new("x");
    let answer = TuneResponse {
        status: TUNE_APPLIED,
        tick: 4242,
        ..TuneResponse::default()
    };
    let (r, _) = p.ask(0.7, true, Some(answer));
    assert_eq!(r, answer);
    let refused = TuneResponse {
        status: TUNE_REFUSED,
        reason: put_text("K1 = 500: must be in [0, 100] V·s²/m"),
        ..TuneResponse::default()
    };
    let (r, _) = p.ask(500.0, true, Some(refused));
    assert_eq!(r, refused);
    let c = p.plant.counts;
    assert_eq!(
        (c.asks, c.answered, c.unanswered, c.late),
        (2, 2, 0, 0),
        "{c:?}"
    );
}

#[test]
fn a_silent_controller_is_answered_for_by_its_hosts_tunnel() {
    let mut p = Pair::new("y");
    let (r, took) = p.ask(0.8, true, None);
    let why = get_text(&r.reason);
    assert_eq!(r.status, TUNE_UNANSWERED, "{why}");
    assert!(
        why.contains("the controller did not answer on its host within 0.2 s"),
        "{why}"
    );
    assert!(took >= Duration::from_millis(200), "{took:?}");
    assert_eq!(p.member.counts.unanswered, 1);
}

#[test]
fn a_link_that_carries_nothing_is_answered_for_by_the_plant_hosts_tunnel() {
    let mut p = Pair::new("z");
    let (r, took) = p.ask(0.9, false, None);
    let why = get_text(&r.reason);
    assert_eq!(r.status, TUNE_UNANSWERED, "{why}");
    assert!(
        why.starts_with("the link did not answer within 0.3 s"),
        "{why}"
    );
    assert!(took >= Duration::from_millis(300), "{took:?}");
    let c = p.plant.counts;
    assert_eq!(
        (c.asks, c.answered, c.unanswered, c.late),
        (1, 0, 1, 0),
        "{c:?}"
    );
}
