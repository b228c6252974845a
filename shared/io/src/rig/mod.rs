//! The real rig's adapters as pure code: the motion-capture datagram format of `camera-udp`
//! ([`udp`]), the serial frame protocol between `pressure-io` and the valve microcontroller
//! ([`serial`]), and the rig's settings file `launch/rig.toml` ([`config`]).
//!
//! Every parser here is a pure function of its bytes (and of explicit times and state), so it
//! can be fuzzed and tested without a socket, a serial port or a clock. The processes only add
//! the I/O around them.

pub mod config;
pub mod serial;
pub mod udp;

/// Cases of each fuzz property of this module's parsers: 50 000 by default (two properties a
/// parser, so 10^5 random and mutated inputs per test run); `SOFTARM_FUZZ_CASES=500000` for the
/// longer run of 10^6 (`SOFTARM_FUZZ_CASES=500000 cargo test --release -p softarm rig::`).
#[cfg(test)]
pub(crate) fn fuzz_cases() -> u32 {
    std::env::var("SOFTARM_FUZZ_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(50_000)
}
