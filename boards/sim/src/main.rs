//! The `pepper-sim` program.
fn main() {}
