//! A few threads running the same loop in lock step, meeting at spinning barriers, and
//! the buffer they share between barriers. The batch-1 rollout (`decode.rs`) splits its
//! heads and each product's columns between two such threads: its steps are a few microseconds of work
//! between hand-offs, far below what waking a sleeping thread costs, so the members spin.
//! Spinning only pays while every member has a core: on a busy two-core host a partner
//! is at times descheduled, or placed on the caller's core, and the caller would spin
//! for whole time slices. So the caller (the leader) keeps account, and once it has
//! waited longer than it has worked it gives up on the team and does the job alone.

use std::cell::UnsafeCell;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

/// Spins before a waiting member starts yielding its core (a partner that was descheduled
/// costs a time slice either way; yielding lets it run if it shares our core).
const SPINS_BEFORE_YIELD: u32 = 1 << 11;

/// Spins between two looks at the clock while the leader waits.
const SPINS_PER_CLOCK_READ: u32 = 64;

/// How much longer than it has worked a leader may usually have waited before it gives
/// up on its partners: room for a partner's start (a rayon worker waking) and a few late
/// phases. Past it the team is slower than the leader alone would have been.
pub(crate) const WAIT_ALLOWANCE: Duration = Duration::from_micros(250);

/// One member's count of barriers reached, alone on its cache line so members' stores do
/// not invalidate each other's counters.
#[repr(align(128))]
struct Epoch(AtomicU64);

/// The members' shared state.
struct Team {
    epochs: Vec<Epoch>,
    /// Set when a member panicked, so the others stop waiting for it.
    failed: AtomicBool,
    /// Set when the leader gave up on the team, so the others stop too.
    abandoned: AtomicBool,
}

impl Team {
    /// `count >= 1` members, none at a barrier yet.
    fn new(count: usize) -> Self {
        Team {
            epochs: (0..count.max(1))
                .map(|_| Epoch(AtomicU64::new(0)))
                .collect(),
            failed: AtomicBool::new(false),
            abandoned: AtomicBool::new(false),
        }
    }
}

/// The leader stopped waiting for a stalled partner: a partner was descheduled, shares
/// the leader's core, or started late. The member's work is to stop at once; the
/// leader then does the whole job alone.
#[derive(Debug)]
pub(crate) struct Abandoned;

/// Member 0's account of its time, to tell when waiting costs more than sharing saves.
struct Clock {
    /// When the member last came out of a barrier (or started).
    since: Instant,
    worked: Duration,
    waited: Duration,
}

/// One thread's handle: its index and the barrier.
pub(crate) struct Member<'a> {
    team: &'a Team,
    index: usize,
    reached: u64,
    /// The leader's clock (member 0 of a team of two or more); `None` for the others.
    clock: Option<Clock>,
    /// How much longer than it worked the leader may wait.
    allowance: Duration,
}

impl Member<'_> {
    /// This member's index, `0..count`.
    pub(crate) fn index(&self) -> usize {
        self.index
    }

    /// Members in the team.
    pub(crate) fn count(&self) -> usize {
        self.team.epochs.len()
    }

    /// Returns once every member has called `wait` as often as this one: what a member
    /// wrote before its call is visible to every member after theirs. Fails when the
    /// leader gave up on the team (the leader itself fails when, counting this wait, it
    /// has waited longer than it has worked by more than the run's allowance).
    pub(crate) fn wait(&mut self) -> Result<(), Abandoned> {
        let entered = self.clock.as_ref().map(|_| Instant::now());
        if let (Some(clock), Some(now)) = (&mut self.clock, entered) {
            clock.worked += now - clock.since;
        }
        let team = self.team;
        if entered.is_none() && team.abandoned.load(Ordering::Relaxed) {
            return Err(Abandoned);
        }
        self.reached += 1;
        team.epochs[self.index]
            .0
            .store(self.reached, Ordering::Release);
        for (i, other) in team.epochs.iter().enumerate() {
            if i == self.index {
                continue;
            }
            let mut spins = 0u32;
            while other.0.load(Ordering::Acquire) < self.reached {
                if team.failed.load(Ordering::Relaxed) {
                    panic!("a lock-step partner thread panicked");
                }
                spins = spins.saturating_add(1);
                if let (Some(clock), Some(entered)) = (&self.clock, entered) {
                    if spins.is_multiple_of(SPINS_PER_CLOCK_READ)
                        && clock.waited + entered.elapsed() > clock.worked + self.allowance
                    {
                        team.abandoned.store(true, Ordering::Relaxed);
                        return Err(Abandoned);
                    }
                } else if team.abandoned.load(Ordering::Relaxed) {
                    return Err(Abandoned);
                }
                if spins < SPINS_BEFORE_YIELD {
                    std::hint::spin_loop();
                } else {
                    std::thread::yield_now();
                }
            }
        }
        if let (Some(clock), Some(entered)) = (&mut self.clock, entered) {
            let now = Instant::now();
            clock.waited += now - entered;
            clock.since = now;
        }
        Ok(())
    }
}

/// Marks the team failed when its member unwinds.
struct PanicFlag<'a>(&'a AtomicBool);

impl Drop for PanicFlag<'_> {
    fn drop(&mut self) {
        if std::thread::panicking() {
            self.0.store(true, Ordering::Relaxed);
        }
    }
}

/// How a team's run ended.
#[derive(Debug, PartialEq)]
pub(crate) enum Finish<R> {
    /// Every member's result, in member order.
    Together(Vec<R>),
    /// The leader gave up on its partners and did the job alone; that result.
    Alone(R),
}

/// Runs `work` on `count >= 1` members: the calling thread is member 0, the leader, and
/// the others are jobs on rayon's pool (call it from outside the pool: a worker waiting
/// for a job queued behind itself would wait for nothing). When the leader gives up on
/// the team (see [`Member::wait`]; `allowance` is usually [`WAIT_ALLOWANCE`]) it runs
/// `alone` instead, while the others stop at their next barrier. `work` must pass on the
/// error of a failed wait at once (with `?`). Returns once every member has stopped; a
/// panic in any member reaches the caller.
pub(crate) fn run<R: Send>(
    count: usize,
    allowance: Duration,
    work: impl Fn(Member) -> Result<R, Abandoned> + Sync,
    alone: impl FnOnce() -> R,
) -> Finish<R> {
    let team = Team::new(count);
    let member = |index, clock| {
        let _flag = PanicFlag(&team.failed);
        if team.abandoned.load(Ordering::Relaxed) {
            return Err(Abandoned);
        }
        work(Member {
            team: &team,
            index,
            reached: 0,
            clock,
            allowance,
        })
    };
    let mut others: Vec<Option<Result<R, Abandoned>>> =
        (1..team.epochs.len()).map(|_| None).collect();
    let mut leader = None;
    rayon::in_place_scope(|s| {
        for (i, slot) in others.iter_mut().enumerate() {
            let member = &member;
            s.spawn(move |_| *slot = Some(member(i + 1, None)));
        }
        let clock = (team.epochs.len() > 1).then(|| Clock {
            since: Instant::now(),
            worked: Duration::ZERO,
            waited: Duration::ZERO,
        });
        leader = Some(match member(0, clock) {
            Ok(r) => Ok(r),
            // Alone while the others wind down: a descheduled partner costs nothing
            // meanwhile. (A partner whose job has not reached a worker yet is still
            // waited for when the scope ends, as any job on a busy pool would be.)
            Err(Abandoned) => Err(alone()),
        });
    });
    // Invariant: the scope ran the leader and joined every job, each filling its slot.
    match leader.expect("the leader ran in the scope") {
        Err(r) => Finish::Alone(r),
        Ok(r) => {
            let mut results = vec![r];
            for slot in others {
                match slot.expect("every member's job ran in the scope") {
                    Ok(r) => results.push(r),
                    // Only the leader abandons, and it did not: a partner cannot fail.
                    Err(Abandoned) => unreachable!("a partner stopped while the leader went on"),
                }
            }
            Finish::Together(results)
        }
    }
}

/// Runs `work` as a team of one on the calling thread (its waits return at once).
pub(crate) fn solo<R>(work: impl FnOnce(Member) -> Result<R, Abandoned>) -> R {
    let team = Team::new(1);
    let member = Member {
        team: &team,
        index: 0,
        reached: 0,
        clock: None,
        allowance: Duration::ZERO,
    };
    // Invariant: a lone member has no partner to stall, so nobody abandons.
    work(member).unwrap_or_else(|Abandoned| unreachable!("a team of one gave up"))
}

/// A buffer the members write in disjoint parts between two barriers and read whole
/// after the next one.
pub(crate) struct PhaseBuffer {
    cells: Box<[UnsafeCell<f32>]>,
}

// SAFETY: access goes through the unsafe methods below, whose callers keep writes of one
// phase disjoint and apart from reads (the barrier orders the phases).
unsafe impl Sync for PhaseBuffer {}

impl PhaseBuffer {
    /// `len` zeros.
    pub(crate) fn new(len: usize) -> Self {
        PhaseBuffer {
            cells: (0..len).map(|_| UnsafeCell::new(0.0)).collect(),
        }
    }

    /// Values `at..at + len` to write.
    ///
    /// # Safety
    /// Until the next barrier no other member reads or writes these values.
    #[allow(clippy::mut_from_ref)]
    pub(crate) unsafe fn part_mut(&self, at: usize, len: usize) -> &mut [f32] {
        let part = &self.cells[at..at + len];
        // SAFETY: UnsafeCell<f32> has f32's layout; the caller gives this member sole
        // access to the span.
        unsafe { std::slice::from_raw_parts_mut(UnsafeCell::raw_get(part.as_ptr()), len) }
    }

    /// The first `len` values to read.
    ///
    /// # Safety
    /// Until the next barrier no member writes any of them.
    pub(crate) unsafe fn read(&self, len: usize) -> &[f32] {
        let all = &self.cells[..len];
        // SAFETY: as for `part_mut`; every member only reads these values in this phase.
        unsafe { std::slice::from_raw_parts(UnsafeCell::raw_get(all.as_ptr()), len) }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Patience no test's host exhausts: the team never gives up.
    const FOREVER: Duration = Duration::from_secs(3600);

    #[test]
    fn members_see_each_others_writes_after_every_barrier() {
        // Each round every member writes its slot with the round number, then after the
        // barrier checks all slots; a missing barrier or ordering shows as a stale value.
        for count in [1, 2, 3] {
            let buffer = PhaseBuffer::new(count);
            let rounds = 2000;
            let finish = run(
                count,
                FOREVER,
                |mut m| {
                    let mut seen = 0.0f64;
                    for round in 0..rounds {
                        // SAFETY: slot `index` is this member's alone in the write phase.
                        unsafe { m.index_slot(&buffer)[0] = round as f32 };
                        m.wait()?;
                        // SAFETY: nobody writes until the next barrier.
                        let all = unsafe { buffer.read(count) };
                        assert!(
                            all.iter().all(|&v| v == round as f32),
                            "round {round}: {all:?}"
                        );
                        seen += all.iter().map(|&v| v as f64).sum::<f64>();
                        m.wait()?;
                    }
                    Ok((m.index(), m.count(), seen))
                },
                || unreachable!("a team with no deadline went on alone"),
            );
            let Finish::Together(sums) = finish else {
                panic!("{count} members did not finish together");
            };
            let expected = count as f64 * (rounds * (rounds - 1) / 2) as f64;
            assert_eq!(sums.len(), count);
            for (i, &(index, c, seen)) in sums.iter().enumerate() {
                assert_eq!((index, c), (i, count));
                assert_eq!(seen, expected);
            }
        }
    }

    #[test]
    fn the_leader_goes_on_alone_when_a_partner_stalls_and_the_partner_stops() {
        // Member 1 sleeps through its first phase: far longer than the leader's allowance
        // over its own (near zero) work, so the leader gives up at the first barrier, and
        // member 1, waking, stops at its next barrier instead of waiting forever (or does
        // not start at all, if its job reached a worker after the leader gave up).
        let partner_went_on = AtomicBool::new(false);
        let finish = run(
            2,
            Duration::from_millis(1),
            |mut m| {
                if m.index() == 1 {
                    std::thread::sleep(Duration::from_millis(50));
                    let outcome = m.wait();
                    partner_went_on.store(outcome.is_ok(), Ordering::Relaxed);
                    outcome?;
                } else {
                    m.wait()?;
                }
                Ok("together")
            },
            || "alone",
        );
        assert_eq!(finish, Finish::Alone("alone"));
        assert!(!partner_went_on.load(Ordering::Relaxed));
    }

    #[test]
    fn a_panicking_member_reaches_the_caller_instead_of_hanging_the_others() {
        let outcome = std::panic::catch_unwind(|| {
            run(
                2,
                FOREVER,
                |mut m| {
                    if m.index() == 1 {
                        panic!("member 1 fails");
                    }
                    m.wait()
                },
                || (),
            )
        });
        assert!(outcome.is_err());
    }

    impl Member<'_> {
        /// This member's one-value slot of a buffer with a slot per member.
        #[allow(clippy::mut_from_ref)]
        unsafe fn index_slot<'b>(&self, b: &'b PhaseBuffer) -> &'b mut [f32] {
            // SAFETY: forwarded to the caller.
            unsafe { b.part_mut(self.index, 1) }
        }
    }
}
