//! Writes the bench tests' small dataset folders (built in release by the
//! tests, since rendering and PNG encoding are slow in debug).
//! Usage: `bench-dataset OUT_DIR PEPPERS SEED` (synthetic scenes,
//! `write_dataset`) or `bench-dataset sim OUT_DIR SEED PER_CLASS` (simulated
//! board, `write_sim_dataset`).

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    match &args[..] {
        [_, sim, out, seed, per_class] if sim == "sim" => {
            pepper_bench_tests::write_sim_dataset(
                std::path::Path::new(out),
                seed.parse()?,
                per_class.parse()?,
            )?;
        }
        [_, out, n, seed] => {
            pepper_bench_tests::write_dataset(
                std::path::Path::new(out),
                n.parse()?,
                seed.parse()?,
            )?;
        }
        _ => anyhow::bail!(
            "usage: bench-dataset OUT_DIR PEPPERS SEED | bench-dataset sim OUT_DIR SEED PER_CLASS"
        ),
    }
    Ok(())
}
