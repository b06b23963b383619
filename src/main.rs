use std::io::Read;
use std::path::PathBuf;
use std::process::ExitCode;

use caisson_watch::{json, model};
use clap::{Parser, Subcommand};

/// Site monitoring for the sinking of large open concrete caissons.
#[derive(Parser)]
#[command(version, about)]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
}

#[derive(Subcommand)]
enum Command {
    /// Read a simulation request (FILE, or standard input) and print the response.
    Simulate { file: Option<PathBuf> },
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match cli.command {
        Some(Command::Simulate { file }) => simulate(file),
        None => ExitCode::SUCCESS,
    }
}

fn simulate(file: Option<PathBuf>) -> ExitCode {
    let input = match &file {
        Some(path) => std::fs::read(path).map_err(|e| format!("{}: {e}", path.display())),
        None => {
            let mut buf = Vec::new();
            std::io::stdin()
                .read_to_end(&mut buf)
                .map(|_| buf)
                .map_err(|e| format!("standard input: {e}"))
        }
    };
    let result = input.and_then(|bytes| {
        let req: model::SimulationRequest = json::parse(&bytes).map_err(|e| e.to_string())?;
        model::simulate(&req).map_err(|e| e.to_string())
    });
    match result {
        Ok(resp) => {
            println!(
                "{}",
                serde_json::to_string_pretty(&resp).expect("a response serializes")
            );
            ExitCode::SUCCESS
        }
        Err(msg) => {
            eprintln!("caisson-watch simulate: {}", msg.replace('\n', " "));
            ExitCode::from(2)
        }
    }
}
