//! The `pepper-train` program.
fn main() {}
