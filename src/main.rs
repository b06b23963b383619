use std::io::Read;
use std::path::PathBuf;
use std::process::ExitCode;

use caisson_watch::config::{Config, DEFAULT_DB, LogFormat};
use caisson_watch::domain::json;
use caisson_watch::{model, startup};
use clap::{Parser, Subcommand};
use tracing_subscriber::EnvFilter;

/// Site monitoring for the sinking of large open concrete caissons.
/// Without a command it serves, taking `serve`'s options.
#[derive(Parser)]
#[command(version, about, args_conflicts_with_subcommands = true)]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
    #[command(flatten)]
    serve: Config,
}

#[derive(Subcommand)]
enum Command {
    /// Serve the HTTP API on an embedded SQLite database.
    Serve(Config),
    /// Read a simulation request (FILE, or standard input) and print the response.
    Simulate { file: Option<PathBuf> },
    /// Write a consistent copy of the database (it may be serving) to the new file DEST.
    Backup {
        dest: PathBuf,
        /// The database to copy: a SQLite file, or a `sqlite:` URL.
        #[arg(long, env = "CAISSON_WATCH_DB", default_value = DEFAULT_DB)]
        db: String,
    },
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match cli.command {
        Some(Command::Simulate { file }) => simulate(file),
        Some(Command::Backup { dest, db }) => backup(&db, &dest),
        Some(Command::Serve(config)) => serve(config),
        None => serve(cli.serve),
    }
}

fn serve(config: Config) -> ExitCode {
    let filter =
        EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new("info,sqlx=warn"));
    let logs = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr);
    match config.log_format {
        LogFormat::Text => logs.init(),
        LogFormat::Json => logs.json().init(),
    }
    let result = tokio::runtime::Runtime::new()
        .map_err(anyhow::Error::from)
        .and_then(|rt| rt.block_on(startup::run(config)));
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            tracing::error!("{e:#}");
            eprintln!("caisson-watch serve: {e:#}");
            ExitCode::FAILURE
        }
    }
}

fn backup(db: &str, dest: &std::path::Path) -> ExitCode {
    let result = tokio::runtime::Runtime::new()
        .map_err(anyhow::Error::from)
        .and_then(|rt| rt.block_on(startup::backup(db, dest)));
    match result {
        Ok(()) => {
            println!("caisson-watch: {db} backed up to {}", dest.display());
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("caisson-watch backup: {e:#}");
            ExitCode::FAILURE
        }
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
