//! Stated bounds on every size that comes from a file, a checkpoint's config or a flag.
//!
//! A size is checked against these before anything is allocated from it, so a crafted
//! file or a typo in a flag is a clear error instead of an abort on a terabyte
//! allocation. The bounds sit far above every configuration this project uses (the
//! paper-scale model has widths of 1,024 and about 9 M parameters) and far below what
//! would exhaust a workstation.

use crate::error::{Error, Result};

/// Widest layer of any model (encoder, decoder, map, transformer): 65,536 units.
pub const MAX_LAYER_WIDTH: usize = 1 << 16;

/// Most layers (or transformer blocks) of any model.
pub const MAX_LAYERS: usize = 256;

/// Most parameters of any model: 2^28 (1 GiB of f32 weights, 3 GiB with Adam's moments).
pub const MAX_PARAMETERS: usize = 1 << 28;

/// Most frames of any trajectory or model context: 65,536 (65 s at the 1 kHz control
/// rate, 2,600 s at the datasets' 25 Hz).
pub const MAX_FRAMES: usize = 1 << 16;

/// Most trajectories in one training batch.
pub const MAX_BATCH: usize = 1 << 16;

/// Most trajectories, demonstrations or tasks one command makes in one run: 20 times the
/// paper's 10,000 human demos. A 128-frame human demo is 16 KB in memory, so the bound
/// is 3.2 GB of demos; larger sets are several runs with different seeds.
pub const MAX_GENERATED: usize = 200_000;

/// Refuses `value` above `max`, naming `what` and the bound's name.
pub fn at_most(what: &str, value: usize, max: usize, bound: &str) -> Result<()> {
    if value > max {
        return Err(Error::invalid(
            what,
            format!("{value} is above the stated maximum {bound} = {max}"),
        ));
    }
    Ok(())
}

/// Refuses 0 and values above `max` (see [`at_most`]).
pub fn positive_at_most(what: &str, value: usize, max: usize, bound: &str) -> Result<()> {
    if value == 0 {
        return Err(Error::invalid(what, "must be at least 1, got 0"));
    }
    at_most(what, value, max, bound)
}

/// The parameter count of dense layers `widths[0] -> widths[1] -> ...` (weights and
/// biases), `None` on overflow.
pub fn dense_parameters(widths: &[usize]) -> Option<usize> {
    widths.windows(2).try_fold(0usize, |sum, w| {
        w[0].checked_mul(w[1])?.checked_add(w[1])?.checked_add(sum)
    })
}

/// Refuses a model whose parameter count overflows or exceeds [`MAX_PARAMETERS`].
pub fn parameter_budget(what: &str, count: Option<usize>) -> Result<()> {
    match count {
        Some(n) if n <= MAX_PARAMETERS => Ok(()),
        Some(n) => Err(Error::invalid(
            what,
            format!("{n} parameters, above the stated maximum MAX_PARAMETERS = {MAX_PARAMETERS}"),
        )),
        None => Err(Error::invalid(
            what,
            format!(
                "the parameter count overflows; sizes are far above MAX_PARAMETERS = {MAX_PARAMETERS}"
            ),
        )),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bounds_name_the_value_and_the_bound() {
        let e = at_most("--batch", 100_000_000, MAX_BATCH, "MAX_BATCH").unwrap_err();
        let text = e.to_string();
        assert!(
            text.contains("--batch") && text.contains("MAX_BATCH = 65536"),
            "{text}"
        );
        assert!(positive_at_most("--count", 0, 10, "X").is_err());
        assert!(positive_at_most("--count", 10, 10, "X").is_ok());
    }

    #[test]
    fn dense_parameter_counts_are_exact_and_overflow_is_none() {
        // 3*4+4 + 4*2+2 = 26.
        assert_eq!(dense_parameters(&[3, 4, 2]), Some(26));
        assert_eq!(dense_parameters(&[7]), Some(0));
        assert_eq!(dense_parameters(&[usize::MAX, 2]), None);
        assert!(parameter_budget("m", dense_parameters(&[3968, 4_000_000_000])).is_err());
        assert!(parameter_budget("m", dense_parameters(&[3968, 1024, 512])).is_ok());
    }
}
