//! softarm integration tests: the commands and processes as a user runs them.
//!
//! Run them with the release binaries: `cargo test --release -p softarm-tests` (the harness
//! builds the process binaries of the same profile once; see `harness.rs`).

mod cli;
mod consistency;
mod faults;
mod goal;
mod harness;
mod identify;
mod latency;
mod launch;
mod launcher;
mod logs;
mod margins;
mod operator;
mod pipeline;
mod python;
mod report;
mod rig;
mod start;
mod supervision;
mod timing;
