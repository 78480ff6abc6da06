//! The `superpose` binary: parses the command line, sets up logging and calls the library.
//! Only this file turns an error into an exit code (0 ok, 2 usage or input error, 1 runtime).

use std::process::ExitCode;

use clap::Parser;

mod cli;

fn main() -> ExitCode {
    let args = cli::Cli::parse();
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| "info,ort=warn,opcua_server=warn".into()),
        )
        .with_writer(std::io::stderr)
        .init();
    match cli::run(args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(cli::Failure::Input(e)) => {
            eprintln!("superpose: {e:#}");
            ExitCode::from(2)
        }
        Err(cli::Failure::Runtime(e)) => {
            eprintln!("superpose: {e:#}");
            ExitCode::from(1)
        }
    }
}
