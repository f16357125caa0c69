//! `seat-link-ping`: a thin loop around [`seat_tunnel::ping::run`].

fn main() {
    seat_protocol::owner::owner_only();
    seat_protocol::signals::install_stop_handler();
    let args = seat_protocol::cli::parse::<seat_tunnel::ping::PingArgs>();
    match seat_tunnel::ping::run(&args) {
        Ok(Some(summary)) => println!("{}", summary.line(&args)),
        Ok(None) => {}
        Err(e) => {
            eprintln!("seat-link-ping: error: {e}");
            std::process::exit(match e {
                seat_tunnel::ping::PingError::Flag(_) => 2,
                seat_tunnel::ping::PingError::Link(_) => 1,
            });
        }
    }
}
