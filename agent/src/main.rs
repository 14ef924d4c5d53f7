//! The agent's command line.

use agent::runtime::sim_recording::{SimRunOptions, record};
use clap::{Parser, Subcommand};
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Parser)]
#[command(name = "agent", version, about = "The rescue robot's onboard program")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Simulate the robot in a world and write its sensor logs with ground truth.
    Sim {
        /// A built-in world (maze, arena, lab), a world TOML file, or a map_server YAML file.
        #[arg(long, default_value = "arena")]
        world: String,
        /// Simulated seconds.
        #[arg(long, default_value_t = 300.0)]
        duration: f64,
        /// Seed of all noise: the same seed gives identical files.
        #[arg(long, default_value_t = 7)]
        seed: u64,
        /// Output folder.
        #[arg(long)]
        out: PathBuf,
        /// Robot and sensor configuration (TOML, sections [robot], [laser], ...).
        #[arg(long)]
        config: Option<PathBuf>,
        /// Run at the pace of the wall clock instead of as fast as possible.
        #[arg(long)]
        realtime: bool,
        /// Seconds between RGB-D frames; 0 turns the camera off.
        #[arg(long)]
        rgbd_every: Option<f64>,
    },
    /// Print the simulator's default robot and sensor configuration (TOML): a starting point for
    /// `agent sim --config`.
    SimConfig,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match cli.command {
        Command::SimConfig => {
            print!("{}", agent::sense::sim::SimConfig::default().to_toml());
            ExitCode::SUCCESS
        }
        Command::Sim {
            world,
            duration,
            seed,
            out,
            config,
            realtime,
            rgbd_every,
        } => {
            let options = SimRunOptions {
                world,
                config,
                duration,
                seed,
                out: out.clone(),
                realtime,
                rgbd_every,
                progress: true,
            };
            match record(&options) {
                Ok(summary) => {
                    println!("{summary}");
                    println!("output             {}", out.display());
                    ExitCode::SUCCESS
                }
                Err(e) => {
                    eprintln!("error: {e:#}");
                    ExitCode::FAILURE
                }
            }
        }
    }
}
