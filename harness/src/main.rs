//! `miac`: runs an experiment file and writes its results (SPEC §5), optionally with Rerun
//! recordings. Every error is one line on stderr, `error: …`, with exit code 2.

use std::io::IsTerminal;
use std::path::PathBuf;
use std::process::ExitCode;

use clap::error::ErrorKind;
use clap::{Parser, Subcommand};
use harness::record::{self, RecordOptions, SeedList};
use harness::{ConfigError, Experiment, Registry, RunError, RunOptions, report};
use thiserror::Error;

#[derive(Parser)]
#[command(
    name = "miac",
    version,
    about = "Model identification adaptive control benchmark"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Runs every solver of an experiment file on its seeds and writes the results.
    Run {
        /// The experiment file (TOML).
        experiment: PathBuf,
        /// Output folder [default: results/<name>]
        #[arg(long)]
        out: Option<PathBuf>,
        /// Runs seeds 0..N instead of the file's count.
        #[arg(long, value_parser = clap::value_parser!(u32).range(1..))]
        seeds: Option<u32>,
        /// Threads of a local rayon pool [default: one per core].
        #[arg(long, value_parser = clap::value_parser!(u16).range(1..))]
        threads: Option<u16>,
        /// Streams each seed's rollouts to DIR/<name>-seed-<k>.rrd (Rerun recordings).
        #[arg(long, value_name = "DIR")]
        record: Option<PathBuf>,
        /// Records only these seeds, e.g. 0,1,5 or 0-3 [default: every seed].
        #[arg(long, value_name = "LIST", requires = "record")]
        record_seeds: Option<SeedList>,
    },
    /// Prints the command that opens a recording in the Rerun viewer.
    View {
        /// A recording written by `miac run --record`.
        file: PathBuf,
    },
}

#[derive(Debug, Error)]
enum CliError {
    #[error("cannot read {path}: {source}")]
    Read {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: {source}")]
    Config { path: PathBuf, source: ConfigError },
    #[error(transparent)]
    Run(#[from] RunError),
    #[error(transparent)]
    Write(#[from] report::WriteError),
    #[error("{path}: {problem}")]
    View { path: PathBuf, problem: String },
}

fn main() -> ExitCode {
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) if e.kind() == ErrorKind::DisplayHelpOnMissingArgumentOrSubcommand => {
            eprintln!(
                "error: a command is needed, e.g. `miac run EXPERIMENT.toml`; see miac --help"
            );
            return ExitCode::from(2);
        }
        Err(e) if e.use_stderr() => {
            // clap's message runs until the first blank line; usage and hints follow it.
            let message = e.to_string();
            let lines: Vec<&str> = message.lines().take_while(|l| !l.is_empty()).collect();
            eprintln!(
                "{}; see miac --help",
                lines
                    .join(" ")
                    .split_whitespace()
                    .collect::<Vec<_>>()
                    .join(" ")
            );
            return ExitCode::from(2);
        }
        Err(e) => {
            // --help and --version.
            let _ = e.print();
            return ExitCode::SUCCESS;
        }
    };
    match execute(cli.command) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(2)
        }
    }
}

fn execute(command: Command) -> Result<(), CliError> {
    match command {
        Command::Run {
            experiment,
            out,
            seeds,
            threads,
            record,
            record_seeds,
        } => run(experiment, out, seeds, threads, record, record_seeds),
        Command::View { file } => view(&file),
    }
}

fn run(
    path: PathBuf,
    out: Option<PathBuf>,
    seeds: Option<u32>,
    threads: Option<u16>,
    record: Option<PathBuf>,
    record_seeds: Option<SeedList>,
) -> Result<(), CliError> {
    let text = std::fs::read_to_string(&path).map_err(|source| CliError::Read {
        path: path.clone(),
        source,
    })?;
    let config = |source| CliError::Config {
        path: path.clone(),
        source,
    };
    let registry = Registry::builtin();
    let mut experiment = Experiment::from_toml(&text, &registry).map_err(config)?;
    if let Some(seeds) = seeds {
        experiment.set_seeds(seeds).map_err(config)?;
    }
    let options = RunOptions {
        threads: threads.map(usize::from),
        progress: std::io::stderr().is_terminal(),
        record: record.map(|dir| RecordOptions {
            dir,
            seeds: record_seeds,
            experiment_text: text,
        }),
    };
    let results = harness::run(&experiment, &registry, &options)?;
    let out = out.unwrap_or_else(|| PathBuf::from("results").join(&experiment.name));
    report::write_outputs(&out, &experiment, &results)?;
    println!("{}", report::summary_markdown(&experiment, &results));
    println!("{}", report::timing_markdown(&results));
    println!("Results in {}/", out.display());
    if let (Some(recording), Some(options)) = (&results.recording, &options.record) {
        println!(
            "{} recordings in {}/; open one with `miac view FILE`",
            recording.files.len(),
            options.dir.display()
        );
    }
    Ok(())
}

/// Prints `rerun FILE`, quoted for a POSIX shell; says how to get the viewer if it is missing.
fn view(file: &std::path::Path) -> Result<(), CliError> {
    if !file.is_file() {
        return Err(CliError::View {
            path: file.to_owned(),
            problem: "no such file".into(),
        });
    }
    if let Err(problem) = record::has_footer(file) {
        eprintln!("warning: {}: {problem}", file.display());
    }
    let path = file.display().to_string();
    let plain = |c: char| c.is_ascii_alphanumeric() || "/._-+,:=@".contains(c);
    let quoted = if path.chars().all(plain) {
        path
    } else {
        format!("'{}'", path.replace('\'', r"'\''"))
    };
    println!("rerun {quoted}");
    let on_path = std::env::var_os("PATH")
        .is_some_and(|paths| std::env::split_paths(&paths).any(|dir| dir.join("rerun").is_file()));
    if !on_path {
        eprintln!(
            "the viewer is not on PATH; install it with `pip install rerun-sdk=={}`",
            record::VIEWER_VERSION
        );
    }
    Ok(())
}
