//! The `xembody` command: `xembody --help` lists the subcommands (`cargo install --path .`).

use std::process::ExitCode;

fn main() -> ExitCode {
    xembody::cli::main()
}
