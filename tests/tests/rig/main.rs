//! The system tests that start the real processes, one test binary for all of them
//! (issue 20: eleven binaries linked the same libraries eleven times, and ran one after
//! another, each waiting on its own longest test). Each module is one subject; run one
//! with `cargo test --release -p seat-systests --test rig faults::` (a name filter).
//! The heavy ones with features of their own stay binaries of their own: recording and
//! replay (`parquet`), remote (`remote`).

mod faults;
mod hostile;
mod integrity;
mod lab;
mod members;
mod records;
mod safety;
mod system;
mod timing;
mod tuning;
mod watch;
