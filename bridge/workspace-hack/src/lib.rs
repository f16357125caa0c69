//! No code: the dependency lines of this crate's Cargo.toml (written by `cargo hakari
//! generate`) give every build of the workspace the same features of the third-party
//! crates, so the README's first command, its test command and the heavy feature steps
//! reuse one another's compiled dependencies (issue 20). `tools/scripts/check-unification.py`
//! checks it in `.ci/run`.
