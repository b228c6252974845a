//! softarm integration tests: the commands and processes as a user runs them.
