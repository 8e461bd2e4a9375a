//! `miac`, the command line of miac-bench with its built-in solvers; see [`harness::cli`].

fn main() -> std::process::ExitCode {
    harness::cli::main(harness::Registry::builtin())
}
