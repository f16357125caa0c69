//! `controller`: the control law as a process of a run ([`seat_controller::member`]);
//! started by hand on another host (README, "Plant and controller on two hosts").

fn main() {
    seat_controller::member::main()
}
