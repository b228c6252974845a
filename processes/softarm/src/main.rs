//! The `softarm` command.
fn main() {}
