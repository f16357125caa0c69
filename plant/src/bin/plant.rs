//! `plant`: the seat as a process of a run ([`seat_plant::member::plant`]); started by
//! hand for a DAQ-backed plant the bridge attaches to.

fn main() {
    seat_plant::member::plant::main()
}
