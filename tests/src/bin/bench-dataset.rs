//! Writes the bench tests' small synthetic dataset folder (built in release
//! by the tests, since rendering and PNG encoding are slow in debug).
//! Usage: `bench-dataset OUT_DIR PEPPERS SEED`.

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let [_, out, n, seed] = &args[..] else {
        anyhow::bail!("usage: bench-dataset OUT_DIR PEPPERS SEED");
    };
    pepper_bench_tests::write_dataset(std::path::Path::new(out), n.parse()?, seed.parse()?)?;
    Ok(())
}
