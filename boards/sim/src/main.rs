//! The `pepper-sim` program.

use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(name = "pepper-sim", about = "Simulated pepper lab")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Emulate the arm controller on a serial port (or a pty it creates).
    Arm(pepper_sim::arm::cli::ArmArgs),
}

fn main() -> anyhow::Result<()> {
    match Cli::parse().command {
        Command::Arm(args) => pepper_sim::arm::cli::run(args),
    }
}
