//! A small command-line flag reader for the examples: `--name value` and `--switch`.
//!
//! Unknown flags and unparsable values are errors naming the flag, so a typo never
//! silently falls back to a default.

use crate::error::{Error, Result};
use crate::tensor::Device;
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::str::FromStr;

/// Parsed `--flag value` pairs and bare `--switch`es.
#[derive(Debug)]
pub struct Args {
    program: String,
    values: BTreeMap<String, Option<String>>,
    known: Vec<(&'static str, &'static str)>,
}

impl Args {
    /// Parses the process arguments; `known` lists `(flag, help)` pairs accepted.
    pub fn from_env(known: &[(&'static str, &'static str)]) -> Result<Args> {
        Args::parse(std::env::args(), known)
    }

    /// Parses `argv` (program name first).
    pub fn parse(
        argv: impl IntoIterator<Item = String>,
        known: &[(&'static str, &'static str)],
    ) -> Result<Args> {
        let mut it = argv.into_iter().peekable();
        let program = it.next().unwrap_or_else(|| "xembody".into());
        let mut values = BTreeMap::new();
        while let Some(arg) = it.next() {
            let Some(name) = arg.strip_prefix("--") else {
                return Err(Error::invalid(
                    "command line",
                    format!("unexpected argument {arg:?} (flags start with --)"),
                ));
            };
            if name == "help" {
                values.insert("help".to_string(), None);
                continue;
            }
            if !known.iter().any(|(k, _)| *k == name) {
                let list: Vec<&str> = known.iter().map(|(k, _)| *k).collect();
                return Err(Error::invalid(
                    "command line",
                    format!("unknown flag --{name}; known: --{}", list.join(", --")),
                ));
            }
            let value = match it.peek() {
                Some(v) if !v.starts_with("--") => it.next(),
                _ => None,
            };
            values.insert(name.to_string(), value);
        }
        Ok(Args {
            program,
            values,
            known: known.to_vec(),
        })
    }

    /// Whether `--help` was given; prints the flag list if so.
    pub fn help_requested(&self) -> bool {
        if self.values.contains_key("help") {
            println!("usage: {} [flags]", self.program);
            for (k, h) in &self.known {
                println!("  --{k:<16} {h}");
            }
            true
        } else {
            false
        }
    }

    /// Whether the switch `--name` was given.
    pub fn flag(&self, name: &str) -> bool {
        self.values.contains_key(name)
    }

    /// The value of `--name`, parsed, if given.
    pub fn opt<T: FromStr>(&self, name: &str) -> Result<Option<T>> {
        match self.values.get(name) {
            None => Ok(None),
            Some(None) => Err(Error::invalid(format!("--{name}"), "needs a value")),
            Some(Some(v)) => v
                .parse()
                .map(Some)
                .map_err(|_| Error::invalid(format!("--{name}"), format!("cannot parse {v:?}"))),
        }
    }

    /// The value of `--name`, parsed, or `default` when absent.
    pub fn get<T: FromStr>(&self, name: &str, default: T) -> Result<T> {
        Ok(self.opt(name)?.unwrap_or(default))
    }

    /// The device named by `--device`, else by `XEMBODY_DEVICE` (see [`Device::from_env`]).
    pub fn device(&self) -> Result<Device> {
        match self.opt::<String>("device")? {
            Some(choice) => Device::from_choice(&choice),
            None => Device::from_env(),
        }
    }

    /// The value of `--name` as a path, or `default`.
    pub fn path(&self, name: &str, default: &str) -> Result<PathBuf> {
        Ok(PathBuf::from(
            self.get::<String>(name, default.to_string())?,
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn args(v: &[&str]) -> Result<Args> {
        Args::parse(
            v.iter().map(|s| s.to_string()),
            &[("steps", "n"), ("fresh", "switch"), ("out", "dir")],
        )
    }

    #[test]
    fn parses_values_switches_and_rejects_typos() {
        let a = args(&["prog", "--steps", "12", "--fresh", "--out", "/tmp/x"]).unwrap();
        assert_eq!(a.get("steps", 1usize).unwrap(), 12);
        assert!(a.flag("fresh"));
        assert_eq!(a.path("out", "run").unwrap(), PathBuf::from("/tmp/x"));
        assert_eq!(a.get("missing", 5u32).unwrap_or(0), 5);
        assert!(args(&["prog", "--step", "3"])
            .unwrap_err()
            .to_string()
            .contains("--step"));
        assert!(args(&["prog", "--steps", "x"])
            .unwrap()
            .get("steps", 1usize)
            .is_err());
        assert!(args(&["prog", "stray"]).is_err());
    }
}
