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
use std::time::Duration;

use crate::batch::{Part, Totals};
use crate::costs::{CostTable, CostsError};
use crate::experiment::{ConfigError, LoadError, load_experiment};
use crate::fixtures::{self, FixtureError};
use crate::fs::{self, WriteError};
use crate::output;
use crate::paper::{self, ReproduceError, ReproduceOptions};
use crate::record::{self, RecordOptions, Recordings, SeedList};
use crate::registry::Registry;
use crate::run::{
    BothObservers, NoObservers, NoStore, ObserveRuns, RunError, RunOptions, run_observed,
};
use crate::shards::{self, Shard, ShardError};
use crate::sweep::{self, SweepError, SweepOptions};
use crate::trajectories::Trajectories;
use crate::writers::{Registration, Writer, WritersError};
use clap::error::ErrorKind;
use clap::{Args, Parser, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};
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
    Run(RunCommand),
    /// Runs every cell of Tables I and II and the time-varying run, resuming from the per-seed
    /// files of an earlier run, and writes the tables and plots.
    Reproduce(ReproduceCommand),
    /// Writes the tables, plots and result files of `reproduce` from the per-seed files its
    /// shards wrote; lists every missing (cell, solver, seed) and fails if any is missing.
    Merge(MergeCommand),
    /// Runs every point of a sweep file (a base experiment and axes over its fields), resuming
    /// from per-seed files, and writes sweep.csv, summary.md and the plots.
    Sweep(SweepCommand),
    /// Recomputes the golden fixtures and lists every value that moved; --write replaces them.
    Fixtures(FixturesCommand),
    /// Measures the cost of a seed of each cell of `reproduce` from the timings.json files of a
    /// reproduction, prints the table (--write: into EXPERIMENTS/costs.toml, which the shards'
    /// split uses after a rebuild) and how evenly it and the size alone split the measured work.
    Costs(CostsCommand),
    /// Opens recordings in the Rerun viewer (`rerun` on PATH), on their cell's layout (the
    /// `<name>.rbl` written beside them).
    View {
        /// Recordings written by `--record` (.rrd), folders of them, or blueprint files (.rbl).
        #[arg(required = true)]
        paths: Vec<PathBuf>,
        /// Prints the viewer's command instead of running it.
        #[arg(long)]
        print: bool,
    },
}

#[derive(Args)]
struct RunCommand {
    /// The experiment file (TOML).
    experiment: PathBuf,
    /// Output folder [default: results/<name>]
    #[arg(long)]
    out: Option<PathBuf>,
    /// Runs seeds 0..N instead of the file's count.
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..))]
    seeds: Option<u32>,
    #[command(flatten)]
    threads: ThreadArgs,
    /// Runs these solvers instead of the file's list, e.g. bilqr,random+ekf.
    #[arg(long, value_name = "LIST", value_delimiter = ',')]
    solvers: Option<Vec<String>>,
    /// The solver the others are compared with in the summary's paired sign tests
    /// [default: the file's `reference`, or its first solver].
    #[arg(long, value_name = "NAME")]
    reference: Option<String>,
    #[command(flatten)]
    watch: WatchArgs,
}

#[derive(Args)]
struct ReproduceCommand {
    /// Runs seeds 0..N of every cell instead of each file's count.
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..))]
    seeds: Option<u32>,
    /// Output folder.
    #[arg(long, default_value = "results")]
    out: PathBuf,
    #[command(flatten)]
    threads: ThreadArgs,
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
    watch: WatchArgs,
}

#[derive(Args)]
struct MergeCommand {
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
}

#[derive(Args)]
struct SweepCommand {
    /// The sweep file (TOML).
    sweep: PathBuf,
    /// Runs seeds 0..N of every point instead of the file's count.
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..))]
    seeds: Option<u32>,
    /// Output folder [default: results/sweeps/<name>]
    #[arg(long)]
    out: Option<PathBuf>,
    #[command(flatten)]
    threads: ThreadArgs,
    /// Runs only shard I of N of the (point, seed) units and writes their per-seed files;
    /// `--merge` then writes the tables [default inside a Slurm array: its task's shard].
    #[arg(long, value_name = "I/N", conflicts_with = "merge")]
    shard: Option<Shard>,
    /// Runs nothing: writes the tables and plots from the per-seed files the shards wrote,
    /// and lists every missing (point, solver, seed) if any is missing.
    #[arg(long)]
    merge: bool,
    #[command(flatten)]
    watch: WatchArgs,
}

#[derive(Args)]
struct FixturesCommand {
    /// Rewrites the fixture files from the current code instead of checking them.
    #[arg(long)]
    write: bool,
    /// Folder of the experiment files.
    #[arg(long, default_value = "harness/experiments")]
    experiments: PathBuf,
    /// Folder of the fixture files.
    #[arg(long, default_value = "fixtures")]
    fixtures: PathBuf,
}

#[derive(Args)]
struct CostsCommand {
    /// The output folder of `miac reproduce` (without --shard) whose timings are measured.
    #[arg(long, default_value = "results")]
    results: PathBuf,
    /// The seeds that reproduction ran, 0..N of every cell.
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..))]
    seeds: Option<u32>,
    /// Folder of the experiment files.
    #[arg(long, default_value = "harness/experiments")]
    experiments: PathBuf,
    /// Measures the benchmark suite's cells (`reproduce --suite`) instead of the paper's.
    #[arg(long)]
    suite: bool,
    /// Writes the measured cells into EXPERIMENTS/costs.toml, keeping its other cells, instead
    /// of printing them.
    #[arg(long)]
    write: bool,
    /// Shard counts at which to compare the splits.
    #[arg(
        long,
        value_name = "LIST",
        value_delimiter = ',',
        default_value = "8,32,128"
    )]
    balance: Vec<u32>,
}

/// How the rollouts of a command run: `--threads`, and a progress bar on a terminal.
#[derive(Args)]
struct ThreadArgs {
    /// Threads of a local rayon pool [default: one per core].
    #[arg(long, value_parser = clap::value_parser!(u16).range(1..))]
    threads: Option<u16>,
}

impl ThreadArgs {
    fn run_options(&self) -> RunOptions {
        RunOptions {
            threads: self.threads.map(usize::from),
            progress: std::io::stderr().is_terminal(),
            ..RunOptions::default()
        }
    }
}

/// What watches the runs of `run`, `reproduce` and `sweep`.
#[derive(Args)]
struct WatchArgs {
    /// Writes each step's true state, observation, input, belief mean and θ variances, per solver
    /// and seed, to trajectories.csv in each cell's folder.
    #[arg(long)]
    trajectories: bool,
    #[command(flatten)]
    record: RecordArgs,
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
    Costs(#[from] CostsError),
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
    #[error(transparent)]
    View(#[from] record::ViewError),
    #[error("cannot fingerprint the running program: {0}")]
    Program(std::io::Error),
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
            for unit in e.missing_units() {
                eprintln!("missing: {unit}");
            }
            eprintln!("error: {e}");
            ExitCode::from(match e {
                CliError::FixturesMoved(_) => 1,
                _ => 2,
            })
        }
    }
}

impl CliError {
    /// The units a merge found missing, listed above its error line.
    fn missing_units(&self) -> &[String] {
        match self {
            CliError::Reproduce(ReproduceError::Batch(batch))
            | CliError::Sweep(SweepError::Batch(batch)) => batch.missing_units(),
            _ => &[],
        }
    }
}

fn execute(command: Command, registry: &Registry) -> Result<(), CliError> {
    match command {
        Command::Run(command) => run(command, registry),
        Command::Reproduce(command) => reproduce(command, registry),
        Command::Merge(command) => merge(command, registry),
        Command::Sweep(command) => sweep(command, registry),
        Command::Fixtures(command) => fixtures(command, registry),
        Command::Costs(command) => costs(command, registry),
        Command::View { paths, print } => view(&paths, print),
    }
}

/// What watches a command's runs: the recordings of `--record` and the trajectories of
/// `--trajectories`, if asked for.
struct Watchers {
    recordings: Option<Recordings>,
    trajectories: Option<Trajectories>,
}

impl Watchers {
    /// Trajectories into `out` (`per_cell`: into `out/<name>/` for each cell).
    fn new(watch: WatchArgs, out: &Path, per_cell: bool) -> Result<Self, CliError> {
        let WatchArgs {
            trajectories,
            record,
        } = watch;
        let trajectories = match (trajectories, per_cell) {
            (false, _) => None,
            (true, true) => Some(Trajectories::per_cell(out)),
            (true, false) => Some(Trajectories::in_folder(out)),
        };
        Ok(Self {
            recordings: record.recordings(),
            trajectories: trajectories.transpose().map_err(CliError::Program)?,
        })
    }

    /// Calls `work` with them as the observers of its runs.
    fn observing<R>(&self, work: impl FnOnce(&dyn ObserveRuns) -> R) -> R {
        match (&self.recordings, &self.trajectories) {
            (Some(recordings), Some(trajectories)) => {
                work(&BothObservers(recordings, trajectories))
            }
            (Some(recordings), None) => work(recordings),
            (None, Some(trajectories)) => work(trajectories),
            (None, None) => work(&NoObservers),
        }
    }
}

fn run(command: RunCommand, registry: &Registry) -> Result<(), CliError> {
    let mut experiment = load_experiment(&command.experiment, registry, command.seeds)?;
    if let Some(solvers) = command.solvers {
        experiment.set_solvers(solvers, registry)?;
    }
    if let Some(reference) = command.reference {
        experiment.set_reference(reference)?;
    }
    let out = command
        .out
        .unwrap_or_else(|| PathBuf::from("results").join(&experiment.name));
    let me = Writer::this_process(format!("run {}", experiment.name), None);
    let _registration = Registration::acquire(&out, &me, &|w| eprintln!("warning: {w}"))?;
    let watchers = Watchers::new(command.watch, &out, false)?;
    let options = command.threads.run_options();
    let results = watchers.observing(|observers| {
        run_observed(&experiment, registry, &options, &NoStore, observers)
    })?;
    output::write_outputs(&out, &experiment, &results)?;
    println!("{}", output::summary_markdown(&experiment, &results));
    println!("{}", output::timing_markdown(&results));
    println!("Results in {}/", out.display());
    print_recordings(watchers.recordings.as_ref());
    Ok(())
}

fn reproduce(command: ReproduceCommand, registry: &Registry) -> Result<(), CliError> {
    let options = ReproduceOptions {
        experiments: command.experiments,
        cells: paper::cell_set(command.suite),
        out: command.out,
        seeds: command.seeds,
        run: command.threads.run_options(),
        part: Part::of(command.shard)?,
    };
    let watchers = Watchers::new(command.watch, &options.out, true)?;
    let done = watchers.observing(|observers| paper::reproduce(&options, registry, observers))?;
    print_reproduction(&done, &options);
    print_recordings(watchers.recordings.as_ref());
    Ok(())
}

fn merge(command: MergeCommand, registry: &Registry) -> Result<(), CliError> {
    let options = ReproduceOptions {
        experiments: command.experiments,
        cells: paper::cell_set(command.suite),
        out: command.out,
        seeds: command.seeds,
        run: RunOptions::default(),
        part: Part::Merge,
    };
    let done = paper::reproduce(&options, registry, &NoObservers)?;
    print_reproduction(&done, &options);
    Ok(())
}

fn sweep(command: SweepCommand, registry: &Registry) -> Result<(), CliError> {
    let loaded = load_sweep_saying_its_size(&command.sweep, registry, command.seeds)?;
    let options = SweepOptions {
        out: command
            .out
            .unwrap_or_else(|| PathBuf::from("results/sweeps").join(&loaded.name)),
        run: command.threads.run_options(),
        part: match command.merge {
            true => Part::Merge,
            false => Part::of(command.shard)?,
        },
    };
    let watchers = Watchers::new(command.watch, &options.out, true)?;
    let done =
        watchers.observing(|observers| sweep::run_sweep(loaded, &options, registry, observers))?;
    print_closing(
        &done.markdown,
        &done.totals(),
        "points",
        options.part,
        done.wall_time,
        &options.out,
    );
    print_recordings(watchers.recordings.as_ref());
    Ok(())
}

/// Loads a sweep, saying its size on stderr before its points are built and checked, with a
/// progress bar on a terminal: a grid typed too large shows itself at once.
fn load_sweep_saying_its_size(
    file: &Path,
    registry: &Registry,
    seeds: Option<u32>,
) -> Result<sweep::Sweep, SweepError> {
    let plan = sweep::plan_sweep(file, registry, seeds)?;
    let size = plan.size();
    eprintln!("sweep {}: {size}", plan.name());
    let bar = match std::io::stderr().is_terminal() {
        true => ProgressBar::new(size.points as u64).with_style(
            ProgressStyle::with_template("{bar:40} {pos}/{len} points checked, {eta} left")
                .expect("the template is valid"),
        ),
        false => ProgressBar::hidden(),
    };
    let sweep = plan.points(&mut |built| bar.set_position(built as u64));
    bar.finish_and_clear();
    sweep
}

fn fixtures(command: FixturesCommand, registry: &Registry) -> Result<(), CliError> {
    let FixturesCommand {
        write,
        experiments,
        fixtures,
    } = command;
    if write {
        let written = fixtures::write_all(&experiments, &fixtures, registry)?;
        println!("Wrote {written} fixtures to {}/", fixtures.display());
        return Ok(());
    }
    let differences = fixtures::check_all(&experiments, &fixtures, registry)?;
    if !differences.is_empty() {
        print!("{}", fixtures::listing(&differences));
        return Err(CliError::FixturesMoved(differences.len()));
    }
    println!("Every fixture in {}/ matches.", fixtures.display());
    Ok(())
}

fn print_reproduction(done: &paper::Reproduction, options: &ReproduceOptions) {
    print_closing(
        &done.markdown,
        &done.totals(),
        "cells",
        options.part,
        done.wall_time,
        &options.out,
    );
}

/// The tables (not for a shard, which writes none) and what the batch ran, how fast.
fn print_closing(
    markdown: &str,
    totals: &Totals,
    unit: &str,
    part: Part,
    wall_time: Duration,
    out: &Path,
) {
    if !markdown.is_empty() {
        println!("{markdown}");
    }
    println!("{}", totals.closing_line(unit, part, wall_time, out));
}

fn print_recordings(recordings: Option<&Recordings>) {
    if let Some(recordings) = recordings {
        if let Some(warning) = recordings.unmatched_seeds() {
            eprintln!("warning: {warning}");
        }
        let (program, dir) = (program_name(), recordings.options().dir.display());
        println!(
            "{} recordings in {dir}/; open them with `{program} view {dir}`, or one with \
             `{program} view FILE`",
            recordings.report().files.len(),
        );
    }
}

/// `miac costs`: the measured table, and the busiest shard's excess over the mean of the
/// measured work when the split weighs seeds by their size alone and by the shipped table.
fn costs(command: CostsCommand, registry: &Registry) -> Result<(), CliError> {
    let CostsCommand {
        results,
        seeds,
        experiments,
        suite,
        write,
        balance,
    } = command;
    let cells: Vec<_> = paper::load_cells(&experiments, paper::cell_set(suite), registry, seeds)?
        .into_iter()
        .map(|(_, e)| e)
        .collect();
    let (measured, seconds) = CostTable::measure(&results, &cells)?;
    let file = experiments.join("costs.toml");
    if write {
        let mut table = CostTable::read(&file)?;
        table.cells.extend(measured.cells);
        fs::write_atomic(&file, table.to_toml().as_bytes()).map_err(|source| WriteError {
            path: file.clone(),
            source,
        })?;
        println!(
            "Wrote {}; rebuild miac for the shards to use it.",
            file.display()
        );
    } else {
        print!("{}", measured.to_toml());
    }
    // Each seed at its cell's mean: the work a split by cell can balance, without the seeds'
    // own spread.
    let means: Vec<Vec<f64>> = seconds
        .iter()
        .map(|seeds| vec![seeds.iter().sum::<f64>() / seeds.len().max(1) as f64; seeds.len()])
        .collect();
    let cells: Vec<&_> = cells.iter().collect();
    println!(
        "\nThe busiest shard's excess over the mean shard's planning seconds in {}, each seed at \
         its cell's mean (expected) or at its own time (measured), when the split weighs seeds by \
         their size alone or by the shipped table:\n\n\
         | shards | by size, expected | by size, measured | by the table, expected | by the \
         table, measured |\n|---|---|---|---|---|",
        results.display()
    );
    for &count in balance.iter().filter(|&&count| count > 0) {
        let excess = |cost: &dyn Fn(&_) -> u64, seconds: &[Vec<f64>]| {
            100.0 * shards::busiest_excess(count, &cells, cost, seconds)
        };
        println!(
            "| {count} | {:.1}% | {:.1}% | {:.1}% | {:.1}% |",
            excess(&shards::size_cost, &means),
            excess(&shards::size_cost, &seconds),
            excess(&shards::expected_cost, &means),
            excess(&shards::expected_cost, &seconds),
        );
    }
    Ok(())
}

/// The name this binary was started under: `miac`, or an outside crate's own binary.
fn program_name() -> String {
    let first = std::env::args_os().next().map(PathBuf::from);
    let name = first.as_deref().and_then(Path::file_name);
    let name = name.map(|n| n.to_string_lossy().into_owned());
    match name {
        Some(name) => name
            .strip_suffix(std::env::consts::EXE_SUFFIX)
            .unwrap_or(&name)
            .to_owned(),
        None => "miac".to_owned(),
    }
}

/// Opens `paths` in the viewer on PATH, or prints the viewer's command (`print`).
fn view(paths: &[PathBuf], print: bool) -> Result<(), CliError> {
    let files = record::viewer_files(paths, &|w| eprintln!("warning: {w}"))?;
    let viewer = record::find_viewer();
    if print {
        println!("{}", record::shell_command(&files));
        if viewer.is_none() {
            eprintln!("warning: {}", record::ViewError::NoViewer);
        }
        return Ok(());
    }
    let viewer = viewer.ok_or(record::ViewError::NoViewer)?;
    Ok(record::open_in_viewer(&viewer, &files)?)
}
