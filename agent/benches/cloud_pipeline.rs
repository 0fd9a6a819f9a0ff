//! Benchmark of the cloud pipeline (in progress).
fn main() {}
