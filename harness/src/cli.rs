//! The `miac` command as a library: [`main`] runs an experiment file, or every cell of the paper's
//! tables (`reproduce`), optionally with Rerun recordings, and checks or rewrites the golden
//! fixtures (docs/spec.md §5), with the solvers of the registry it is given. A crate with planners
//! of its own gets the whole CLI from a two-line `main`:
//!
//! ```no_run
//! fn main() -> std::process::ExitCode {
//!     harness::cli::main(harness::Registry::builtin())
//! }
//! ```
//!
//! Every error is one line on stderr, `error: …`, with exit code 2; fixtures that moved exit with
//! 1 after listing the differences.

// The doc comments of the CLI's arguments are clap's help texts, not HTML: `<name>` is a
// placeholder there.
#![allow(rustdoc::invalid_html_tags)]

use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use crate::batch::{BatchError, Part};
use crate::experiment::{ConfigError, LoadError, load_experiment};
use crate::fixtures::{self, FixtureError};
use crate::fs::WriteError;
use crate::output;
use crate::paper::{self, ReproduceError, ReproduceOptions};
use crate::record::{self, RecordOptions, Recordings, SeedList};
use crate::registry::Registry;
use crate::run::{NoObservers, NoStore, ObserveRuns, RunError, RunOptions, run_observed};
use crate::shards::{Shard, ShardError};
use crate::sweep::{self, SweepError, SweepOptions};
use crate::writers::{Registration, Writer, WritersError};
use clap::error::ErrorKind;
use clap::{Args, Parser, Subcommand};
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
        /// Runs these solvers instead of the file's list, e.g. bilqr,random+ekf.
        #[arg(long, value_name = "LIST", value_delimiter = ',')]
        solvers: Option<Vec<String>>,
        /// The solver the others are compared with in the summary's paired sign tests
        /// [default: the file's `reference`, or its first solver].
        #[arg(long, value_name = "NAME")]
        reference: Option<String>,
        #[command(flatten)]
        record: RecordArgs,
    },
    /// Runs every cell of Tables I and II and the time-varying run, resuming from the per-seed
    /// files of an earlier run, and writes the tables and plots.
    Reproduce {
        /// Runs seeds 0..N of every cell instead of each file's count.
        #[arg(long, value_parser = clap::value_parser!(u32).range(1..))]
        seeds: Option<u32>,
        /// Output folder.
        #[arg(long, default_value = "results")]
        out: PathBuf,
        /// Threads of a local rayon pool [default: one per core].
        #[arg(long, value_parser = clap::value_parser!(u16).range(1..))]
        threads: Option<u16>,
        /// Folder of the experiment files (table1/, table2/, time-varying.toml).
        #[arg(long, default_value = "harness/experiments")]
        experiments: PathBuf,
        /// Runs only shard I of N of the (cell, seed) units and writes their per-seed files; `miac
        /// merge` then writes the tables [default inside a Slurm array: its task's shard].
        #[arg(long, value_name = "I/N")]
        shard: Option<Shard>,
        /// Runs the benchmark suite's cells (experiments/suite/) and writes suite.md and suite.tex.
        #[arg(long)]
        suite: bool,
        #[command(flatten)]
        record: RecordArgs,
    },
    /// Writes the tables, plots and result files of `reproduce` from the per-seed files its
    /// shards wrote; lists every missing (cell, solver, seed) and fails if any is missing.
    Merge {
        /// The seeds the shards ran, 0..N of every cell.
        #[arg(long, value_parser = clap::value_parser!(u32).range(1..))]
        seeds: Option<u32>,
        /// The shards' output folder.
        #[arg(long, default_value = "results")]
        out: PathBuf,
        /// Folder of the experiment files.
        #[arg(long, default_value = "harness/experiments")]
        experiments: PathBuf,
        /// Merges the benchmark suite's shards (`reproduce --suite`).
        #[arg(long)]
        suite: bool,
    },
    /// Runs every point of a sweep file (a base experiment and axes over its fields), resuming
    /// from per-seed files, and writes sweep.csv, summary.md and the plots.
    Sweep {
        /// The sweep file (TOML).
        sweep: PathBuf,
        /// Runs seeds 0..N of every point instead of the file's count.
        #[arg(long, value_parser = clap::value_parser!(u32).range(1..))]
        seeds: Option<u32>,
        /// Output folder [default: results/sweeps/<name>]
        #[arg(long)]
        out: Option<PathBuf>,
        /// Threads of a local rayon pool [default: one per core].
        #[arg(long, value_parser = clap::value_parser!(u16).range(1..))]
        threads: Option<u16>,
        /// Runs only shard I of N of the (point, seed) units and writes their per-seed files;
        /// `--merge` then writes the tables [default inside a Slurm array: its task's shard].
        #[arg(long, value_name = "I/N", conflicts_with = "merge")]
        shard: Option<Shard>,
        /// Runs nothing: writes the tables and plots from the per-seed files the shards wrote,
        /// and lists every missing (point, solver, seed) if any is missing.
        #[arg(long)]
        merge: bool,
        #[command(flatten)]
        record: RecordArgs,
    },
    /// Recomputes the golden fixtures and lists every value that moved; --write replaces them.
    Fixtures {
        /// Rewrites the fixture files from the current code instead of checking them.
        #[arg(long)]
        write: bool,
        /// Folder of the experiment files.
        #[arg(long, default_value = "harness/experiments")]
        experiments: PathBuf,
        /// Folder of the fixture files.
        #[arg(long, default_value = "fixtures")]
        fixtures: PathBuf,
    },
    /// Prints the command that opens a recording in the Rerun viewer.
    View {
        /// A recording written by `--record`.
        file: PathBuf,
    },
}

#[derive(Args)]
struct RecordArgs {
    /// Streams each seed's rollouts to DIR/<name>-seed-<k>.rrd (Rerun recordings).
    #[arg(long, value_name = "DIR")]
    record: Option<PathBuf>,
    /// Records only these seeds, e.g. 0,1,5 or 0-3 [default: every seed].
    #[arg(long, value_name = "LIST", requires = "record")]
    record_seeds: Option<SeedList>,
}

impl RecordArgs {
    fn recordings(self) -> Option<Recordings> {
        let seeds = self.record_seeds;
        self.record
            .map(|dir| Recordings::new(RecordOptions { dir, seeds }))
    }
}

#[derive(Debug, Error)]
enum CliError {
    #[error(transparent)]
    Load(#[from] LoadError),
    #[error(transparent)]
    Config(#[from] ConfigError),
    #[error(transparent)]
    Writers(#[from] WritersError),
    #[error(transparent)]
    Shard(#[from] ShardError),
    #[error(transparent)]
    Run(#[from] RunError),
    #[error(transparent)]
    Write(#[from] WriteError),
    #[error(transparent)]
    Reproduce(#[from] ReproduceError),
    #[error(transparent)]
    Sweep(#[from] SweepError),
    #[error(transparent)]
    Fixture(#[from] FixtureError),
    #[error(
        "{0} fixture values moved (listed above); if the change is intended, run `miac fixtures \
         --write`"
    )]
    FixturesMoved(usize),
    #[error("{path}: {problem}")]
    View { path: PathBuf, problem: String },
}

/// Parses the command line and runs the command with `registry`'s solvers; the exit code is 0, 1
/// (fixtures moved) or 2 (any error, printed as one `error:` line).
pub fn main(registry: Registry) -> ExitCode {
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
    match execute(cli.command, &registry) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            if let CliError::Reproduce(ReproduceError::Batch(BatchError::Incomplete {
                missing,
                ..
            }))
            | CliError::Sweep(SweepError::Batch(BatchError::Incomplete { missing, .. })) = &e
            {
                for unit in missing {
                    eprintln!("missing: {unit}");
                }
            }
            eprintln!("error: {e}");
            ExitCode::from(match e {
                CliError::FixturesMoved(_) => 1,
                _ => 2,
            })
        }
    }
}

fn execute(command: Command, registry: &Registry) -> Result<(), CliError> {
    let progress = std::io::stderr().is_terminal();
    match command {
        Command::Run {
            experiment,
            out,
            seeds,
            threads,
            solvers,
            reference,
            record,
        } => {
            let mut experiment = load_experiment(&experiment, registry, seeds)?;
            if let Some(solvers) = solvers {
                experiment.set_solvers(solvers, registry)?;
            }
            if let Some(reference) = reference {
                experiment.set_reference(reference)?;
            }
            let options = RunOptions {
                threads: threads.map(usize::from),
                progress,
                ..RunOptions::default()
            };
            let out = out.unwrap_or_else(|| PathBuf::from("results").join(&experiment.name));
            let me = Writer::this_process(format!("run {}", experiment.name), None);
            let _registration = Registration::acquire(&out, &me, &|w| eprintln!("warning: {w}"))?;
            let recordings = record.recordings();
            let observers: &dyn ObserveRuns = match &recordings {
                Some(recordings) => recordings,
                None => &NoObservers,
            };
            let results = run_observed(&experiment, registry, &options, &NoStore, observers)?;
            output::write_outputs(&out, &experiment, &results)?;
            println!("{}", output::summary_markdown(&experiment, &results));
            println!("{}", output::timing_markdown(&results));
            println!("Results in {}/", out.display());
            print_recordings(recordings.as_ref());
        }
        Command::Reproduce {
            seeds,
            out,
            threads,
            experiments,
            shard,
            suite,
            record,
        } => {
            let options = ReproduceOptions {
                experiments,
                cells: paper::cell_set(suite),
                out,
                seeds,
                run: RunOptions {
                    threads: threads.map(usize::from),
                    progress,
                    ..RunOptions::default()
                },
                part: Part::of(shard)?,
            };
            let recordings = record.recordings();
            let observers: &dyn ObserveRuns = match &recordings {
                Some(recordings) => recordings,
                None => &NoObservers,
            };
            let done = paper::reproduce(&options, registry, observers)?;
            print_reproduction(&done, &options);
            print_recordings(recordings.as_ref());
        }
        Command::Merge {
            seeds,
            out,
            experiments,
            suite,
        } => {
            let options = ReproduceOptions {
                experiments,
                cells: paper::cell_set(suite),
                out,
                seeds,
                run: RunOptions::default(),
                part: Part::Merge,
            };
            let done = paper::reproduce(&options, registry, &NoObservers)?;
            print_reproduction(&done, &options);
        }
        Command::Sweep {
            sweep,
            seeds,
            out,
            threads,
            shard,
            merge,
            record,
        } => {
            let loaded = sweep::load_sweep(&sweep, registry, seeds)?;
            let options = SweepOptions {
                out: out.unwrap_or_else(|| PathBuf::from("results/sweeps").join(&loaded.name)),
                run: RunOptions {
                    threads: threads.map(usize::from),
                    progress,
                    ..RunOptions::default()
                },
                part: if merge { Part::Merge } else { Part::of(shard)? },
            };
            let seeds = loaded.seeds();
            let points = loaded.points.len();
            let recordings = record.recordings();
            let observers: &dyn ObserveRuns = match &recordings {
                Some(recordings) => recordings,
                None => &NoObservers,
            };
            let done = sweep::run_sweep(loaded, &options, registry, observers)?;
            if !done.markdown.is_empty() {
                println!("{}", done.markdown);
            }
            let rollouts: usize = done.cells.iter().map(|c| c.cell.rollouts()).sum();
            let resumed = done
                .cells
                .iter()
                .fold(0, |total, c| total + c.store.resumed);
            let seconds = done.wall_time.as_secs_f64();
            println!(
                "{seeds} seeds of {points} points{}, {rollouts} rollouts ({resumed} resumed from \
                 per-seed files), in {seconds:.1} s: {:.1} seeds/s. Results in {}/",
                options.part.suffix(),
                seeds as f64 / seconds,
                options.out.display()
            );
            print_recordings(recordings.as_ref());
        }
        Command::Fixtures {
            write,
            experiments,
            fixtures,
        } => {
            if write {
                let written = fixtures::write_all(&experiments, &fixtures, registry)?;
                println!("Wrote {written} fixtures to {}/", fixtures.display());
            } else {
                let differences = fixtures::check_all(&experiments, &fixtures, registry)?;
                if !differences.is_empty() {
                    print!("{}", fixtures::listing(&differences));
                    return Err(CliError::FixturesMoved(differences.len()));
                }
                println!("Every fixture in {}/ matches.", fixtures.display());
            }
        }
        Command::View { file } => view(&file)?,
    }
    Ok(())
}

/// The tables (not for a shard, which writes none) and what the reproduction ran, how fast.
fn print_reproduction(done: &paper::Reproduction, options: &ReproduceOptions) {
    if !done.markdown.is_empty() {
        println!("{}", done.markdown);
    }
    let seconds = done.wall_time.as_secs_f64();
    let counts = done.store_counts();
    let part = options.part.suffix();
    println!(
        "{} seeds of {} cells{part}, {} rollouts ({} resumed from per-seed files), in \
         {seconds:.1} s: {:.1} seeds/s, {:.1} rollouts/s. Results in {}/",
        done.seeds(),
        done.cells.len(),
        done.rollouts(),
        counts.resumed,
        done.seeds() as f64 / seconds,
        done.rollouts() as f64 / seconds,
        options.out.display()
    );
}

fn print_recordings(recordings: Option<&Recordings>) {
    if let Some(recordings) = recordings {
        println!(
            "{} recordings in {}/; open one with `miac view FILE`",
            recordings.report().files.len(),
            recordings.options().dir.display()
        );
    }
}

/// Prints `rerun FILE`, quoted for a POSIX shell; says how to get the viewer if it is missing.
fn view(file: &Path) -> Result<(), CliError> {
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
