//! `xembody completions <shell>`: a shell completion script on stdout.

use super::{Cli, Run};
use crate::error::Result;
use clap::{Args, CommandFactory};
use clap_complete::Shell;

/// Arguments of `xembody completions`.
#[derive(Clone, Debug, Args)]
pub struct CompletionsArgs {
    /// The shell to write the script for (e.g. `xembody completions bash > xembody.bash`).
    #[arg(value_enum)]
    pub shell: Shell,
}

impl Run for CompletionsArgs {
    fn run(self) -> Result<()> {
        clap_complete::generate(
            self.shell,
            &mut Cli::command(),
            "xembody",
            &mut std::io::stdout(),
        );
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bash_script_names_every_subcommand() {
        let mut out = Vec::new();
        clap_complete::generate(Shell::Bash, &mut Cli::command(), "xembody", &mut out);
        let script = String::from_utf8(out).unwrap();
        for sub in [
            "pipeline",
            "generate-data",
            "train-cyclevae",
            "diagnose",
            "completions",
        ] {
            assert!(script.contains(sub), "completion script lacks {sub}");
        }
    }
}
