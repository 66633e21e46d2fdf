//! When batch-1 rollouts try a team of threads again after one gave up on a stalled
//! partner (`lockstep`): while other work holds the cores, teams keep stalling, and each
//! stall costs a wasted start.

use std::sync::atomic::{AtomicU32, Ordering};

/// Longest run of jobs done alone after teams kept giving up.
const MOST_SOLO_JOBS: u32 = 64;

/// When to try a team again: after a give-up the next job runs alone, after two in a row
/// the next two, then four, up to [`MOST_SOLO_JOBS`]; a team that finishes together ends
/// the streak. Shared by all callers (it tracks the machine's load, not a caller's), so
/// its counts are only approximate under races.
pub(crate) struct Backoff {
    /// Jobs still to run alone.
    solo_left: AtomicU32,
    /// Jobs to run alone after the next give-up.
    next_streak: AtomicU32,
}

impl Backoff {
    /// No give-ups yet.
    pub(crate) const fn new() -> Self {
        Backoff {
            solo_left: AtomicU32::new(0),
            next_streak: AtomicU32::new(1),
        }
    }

    /// Whether the next job may try a team (if not, it counts as one run alone).
    pub(crate) fn try_team(&self) -> bool {
        self.solo_left
            .fetch_update(Ordering::Relaxed, Ordering::Relaxed, |left| {
                left.checked_sub(1)
            })
            .is_err()
    }

    /// Records how a team's job ended.
    pub(crate) fn record(&self, together: bool) {
        if together {
            self.next_streak.store(1, Ordering::Relaxed);
        } else {
            let streak = self.next_streak.load(Ordering::Relaxed);
            self.solo_left.store(streak, Ordering::Relaxed);
            self.next_streak
                .store((streak * 2).min(MOST_SOLO_JOBS), Ordering::Relaxed);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn teams_are_tried_again_after_doubling_runs_alone_and_at_once_after_success() {
        let backoff = Backoff::new();
        let alone_before_next_try = |b: &Backoff| (0..).take_while(|_| !b.try_team()).count();
        assert_eq!(alone_before_next_try(&backoff), 0);
        let mut streaks = Vec::new();
        for _ in 0..9 {
            backoff.record(false);
            streaks.push(alone_before_next_try(&backoff));
        }
        assert_eq!(streaks, [1, 2, 4, 8, 16, 32, 64, 64, 64]);
        backoff.record(true);
        assert_eq!(alone_before_next_try(&backoff), 0);
        backoff.record(false);
        assert_eq!(alone_before_next_try(&backoff), 1);
    }
}
