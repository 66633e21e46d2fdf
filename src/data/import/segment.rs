//! Cutting a recording into demonstrations aligned as the synthetic ones are.
//!
//! A synthetic demonstration is [`STEPS`] frames at [`DT`] with its release at
//! `release_phase` of its duration, `release_phase` in 0.33-0.43 (`TaskParams::sample`).
//! An imported toss gets the window that puts its release at [`RELEASE_PHASE`], the
//! middle of that range, or, near the ends of the recording or another toss, the nearest
//! phase inside the range that fits; a toss with no such window is rejected with the
//! reason.

use crate::data::channels::{DT, STEPS};

/// Preferred release phase of an imported demonstration.
pub const RELEASE_PHASE: f64 = 0.38;
/// The release phases the synthetic data covers.
pub const RELEASE_PHASE_RANGE: (f64, f64) = (0.33, 0.43);

/// A demonstration's span, s.
pub fn duration() -> f64 {
    (STEPS - 1) as f64 * DT
}

/// Where one toss's demonstration lies in the recording.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Window {
    /// Time of the first frame, s.
    pub start: f64,
    /// Release time as a fraction of the duration.
    pub release_phase: f64,
}

/// The window of the toss released at `release` and caught at `catch`, inside the
/// recording's span `[first, last]` (where arm and ball are known), not overlapping the
/// flights in `others`; or why there is none.
pub fn window(
    release: f64,
    catch: f64,
    span: (f64, f64),
    others: &[(f64, f64)],
) -> Result<Window, String> {
    let d = duration();
    let fits = |start: f64| {
        start >= span.0 - 1e-9
            && start + d <= span.1 + 1e-9
            && others.iter().all(|&(a, b)| b < start || a > start + d)
            && catch < start + d
    };
    // The preferred phase, then the others in the range, nearest first (5 ms steps).
    let mut phases: Vec<f64> = (0..=20)
        .map(|k| RELEASE_PHASE_RANGE.0 + k as f64 * 0.005)
        .collect();
    phases.sort_by(|a, b| {
        (a - RELEASE_PHASE)
            .abs()
            .total_cmp(&(b - RELEASE_PHASE).abs())
    });
    if let Some(&phase) = phases.iter().find(|&&p| fits(release - p * d)) {
        return Ok(Window {
            start: release - phase * d,
            release_phase: phase,
        });
    }
    let before = release - span.0;
    let after = span.1 - release;
    Err(format!(
        "no {d:.2} s window with the release at {:.2}-{:.2} of it: the recording has {before:.2} s before the release and {after:.2} s after it, and the window may not hold another toss",
        RELEASE_PHASE_RANGE.0, RELEASE_PHASE_RANGE.1
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_release_lands_at_the_preferred_phase_when_there_is_room() {
        let w = window(5.0, 5.4, (0.0, 20.0), &[]).unwrap();
        assert!((w.release_phase - RELEASE_PHASE).abs() < 1e-12);
        assert!((w.start + RELEASE_PHASE * duration() - 5.0).abs() < 1e-12);
    }

    #[test]
    fn near_the_start_the_phase_moves_inside_its_range_or_the_toss_is_rejected() {
        // 0.9 s before the release: phase 0.38 needs 0.965 s, 0.355 needs 0.902 s.
        let w = window(0.9, 1.3, (0.0, 20.0), &[]).unwrap();
        assert!(w.start >= 0.0 && w.release_phase <= 0.355 + 1e-9, "{w:?}");
        let err = window(0.5, 0.9, (0.0, 20.0), &[]).unwrap_err();
        assert!(err.contains("0.50 s before the release"), "{err}");
        // Another toss right after this one leaves no window.
        assert!(window(5.0, 5.4, (0.0, 20.0), &[(6.0, 6.4)]).is_err());
    }
}
