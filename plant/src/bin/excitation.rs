//! `excitation`: the floor acceleration as a process of a run
//! ([`seat_plant::member::excitation`]).

fn main() {
    seat_plant::member::excitation::main()
}
