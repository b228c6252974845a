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
