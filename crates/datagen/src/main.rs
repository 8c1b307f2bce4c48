//! `datagen`: flight logs for the spiking controllers. A thin CLI over the `datagen` crate
//! ([`datagen::cli`]).

use std::process::ExitCode;

use clap::Parser;
use datagen::cli::{Cli, run};

fn main() -> ExitCode {
    match run(Cli::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(error) => {
            eprintln!("error: {error}");
            ExitCode::FAILURE
        }
    }
}
