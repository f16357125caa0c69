//! `seat-tunnel`: a thin loop around [`seat_tunnel::pump::run`].

use seat_tunnel::pump::{TunnelArgs, TunnelError, run};

fn main() {
    // Owner-only like every other binary (issue 21, item 4): umask 077.
    seat_protocol::owner::owner_only();
    seat_protocol::signals::install_stop_handler();
    let args = seat_protocol::cli::parse::<TunnelArgs>();
    match run(&args) {
        Ok(_) => {}
        Err(e) => {
            eprintln!("seat-tunnel: error: {e}");
            std::process::exit(match e {
                TunnelError::Flag(_) | TunnelError::RunName(_) => 2,
                _ => 1,
            });
        }
    }
}
