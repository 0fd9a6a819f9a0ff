//! The `pepper-agent` command-line program.
fn main() {}
