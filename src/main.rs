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

// Made once, at start: the size of `Serve` costs nothing worth a box.
#[allow(clippy::large_enum_variant)]
#[derive(Subcommand)]
enum Command {
    /// Serve the HTTP API on an embedded SQLite database.
    // Boxed: the flags outweigh the other commands many times over.
    Serve(Box<Config>),
    /// Read a simulation request (FILE, or standard input) and print the response.
    Simulate { file: Option<PathBuf> },
    /// Write a consistent copy of the database (it may be serving) to the new file DEST.
    Backup {
        dest: PathBuf,
        /// The database to copy: a SQLite file, or a `sqlite:` URL.
        #[arg(long, env = "CAISSON_WATCH_DB", default_value = DEFAULT_DB)]
        db: String,
    },
    /// Copy everything of the database FROM into the empty database TO (SQLite
    /// files or URLs, of either kind), each row with its ids.
    Copy {
        #[arg(long)]
        from: String,
        #[arg(long)]
        to: String,
    },
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match cli.command {
        Some(Command::Simulate { file }) => simulate(file),
        Some(Command::Backup { dest, db }) => once("backup", startup::backup(&db, &dest)),
        Some(Command::Copy { from, to }) => once("copy", startup::copy(&from, &to)),
        Some(Command::Serve(config)) => serve(*config),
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

/// Runs a command that does one thing and says what it did.
fn once(name: &str, command: impl Future<Output = anyhow::Result<String>>) -> ExitCode {
    let result = tokio::runtime::Runtime::new()
        .map_err(anyhow::Error::from)
        .and_then(|rt| rt.block_on(command));
    match result {
        Ok(done) => {
            println!("caisson-watch: {done}");
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("caisson-watch {name}: {e:#}");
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
