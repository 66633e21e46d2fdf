//! Trial records as bytes, exactly: what an evaluation shard hands to its merge, so that
//! the merge summarises, tabulates and pictures the very values an unsharded run holds in
//! memory.
//!
//! Little endian; integers as u64; floats by their bits (NaN and -0.0 survive); a string
//! or list is its length, then its items; an option is a 0/1 byte, then the value. Each
//! type writes its fields in declaration order, destructuring the struct, so a field
//! added to a record type does not compile until it is written here too.

use super::harness::{TrajectoryFacts, TrialPart, TrialRecord};
use crate::data::{Embodiment, Trajectory};
use crate::error::{Error, Result};
use crate::platform::{PlannerStats, PlatformRecord, PredictionError};
use crate::sim::{LimitKind, LimitViolation};
use nalgebra::Point3;
use std::path::Path;

/// Bytes being written.
#[derive(Debug, Default)]
pub struct Encoder {
    bytes: Vec<u8>,
}

impl Encoder {
    /// An empty buffer.
    pub fn new() -> Encoder {
        Encoder::default()
    }

    /// The bytes written.
    pub fn into_bytes(self) -> Vec<u8> {
        self.bytes
    }

    /// Appends `bytes` as they are (a file's magic).
    pub fn raw(&mut self, bytes: &[u8]) {
        self.bytes.extend_from_slice(bytes);
    }

    /// Appends `value`.
    pub fn put<T: Codec>(&mut self, value: &T) {
        value.encode(self);
    }
}

/// Bytes being read, with the file they came from (for errors).
#[derive(Debug)]
pub struct Decoder<'a> {
    bytes: &'a [u8],
    at: usize,
    path: &'a Path,
}

impl<'a> Decoder<'a> {
    /// Reads `bytes`, which came from `path`.
    pub fn new(bytes: &'a [u8], path: &'a Path) -> Decoder<'a> {
        Decoder { bytes, at: 0, path }
    }

    /// An error at the current position, naming the file.
    pub fn error(&self, reason: impl std::fmt::Display) -> Error {
        Error::format(self.path, format!("at byte {}: {reason}", self.at))
    }

    /// The next `n` bytes.
    pub fn take(&mut self, n: usize) -> Result<&'a [u8]> {
        if self.bytes.len() - self.at < n {
            return Err(self.error(format!(
                "ends after {} bytes, {n} more expected (a truncated file?)",
                self.bytes.len()
            )));
        }
        let out = &self.bytes[self.at..self.at + n];
        self.at += n;
        Ok(out)
    }

    /// Reads a `T`.
    pub fn get<T: Codec>(&mut self) -> Result<T> {
        T::decode(self)
    }

    /// Refuses bytes after the last value.
    pub fn finish(&self) -> Result<()> {
        if self.at != self.bytes.len() {
            return Err(self.error(format!(
                "{} bytes after the last record",
                self.bytes.len() - self.at
            )));
        }
        Ok(())
    }

    fn array<const N: usize>(&mut self) -> Result<[u8; N]> {
        let mut out = [0u8; N];
        out.copy_from_slice(self.take(N)?);
        Ok(out)
    }

    /// A list length, refused where the rest of the file cannot hold that many items.
    fn len(&mut self) -> Result<usize> {
        let n: usize = self.get()?;
        if n > self.bytes.len() - self.at {
            return Err(self.error(format!(
                "a list of {n} items, but {} bytes are left (a truncated file?)",
                self.bytes.len() - self.at
            )));
        }
        Ok(n)
    }
}

/// A value written to and read back from bytes exactly.
pub trait Codec: Sized {
    /// Appends the value.
    fn encode(&self, e: &mut Encoder);
    /// Reads a value written by [`Codec::encode`].
    fn decode(d: &mut Decoder<'_>) -> Result<Self>;
}

impl Codec for u8 {
    fn encode(&self, e: &mut Encoder) {
        e.bytes.push(*self);
    }
    fn decode(d: &mut Decoder<'_>) -> Result<Self> {
        Ok(d.array::<1>()?[0])
    }
}

impl Codec for u64 {
    fn encode(&self, e: &mut Encoder) {
        e.bytes.extend_from_slice(&self.to_le_bytes());
    }
    fn decode(d: &mut Decoder<'_>) -> Result<Self> {
        Ok(u64::from_le_bytes(d.array()?))
    }
}

impl Codec for usize {
    fn encode(&self, e: &mut Encoder) {
        e.put(&(*self as u64));
    }
    fn decode(d: &mut Decoder<'_>) -> Result<Self> {
        let v: u64 = d.get()?;
        usize::try_from(v).map_err(|_| d.error(format!("{v} does not fit this machine's usize")))
    }
}

impl Codec for bool {
    fn encode(&self, e: &mut Encoder) {
        e.put(&u8::from(*self));
    }
    fn decode(d: &mut Decoder<'_>) -> Result<Self> {
        match d.get::<u8>()? {
            0 => Ok(false),
            1 => Ok(true),
            b => Err(d.error(format!("{b} is not a boolean (0 or 1)"))),
        }
    }
}

impl Codec for f32 {
    fn encode(&self, e: &mut Encoder) {
        e.bytes.extend_from_slice(&self.to_bits().to_le_bytes());
    }
    fn decode(d: &mut Decoder<'_>) -> Result<Self> {
        Ok(f32::from_bits(u32::from_le_bytes(d.array()?)))
    }
}

impl Codec for f64 {
    fn encode(&self, e: &mut Encoder) {
        e.put(&self.to_bits());
    }
    fn decode(d: &mut Decoder<'_>) -> Result<Self> {
        Ok(f64::from_bits(d.get()?))
    }
}

impl Codec for String {
    fn encode(&self, e: &mut Encoder) {
        e.put(&self.len());
        e.raw(self.as_bytes());
    }
    fn decode(d: &mut Decoder<'_>) -> Result<Self> {
        let n = d.len()?;
        let bytes = d.take(n)?;
        String::from_utf8(bytes.to_vec()).map_err(|_| d.error("a string that is not UTF-8"))
    }
}

impl<T: Codec> Codec for Option<T> {
    fn encode(&self, e: &mut Encoder) {
        e.put(&self.is_some());
        if let Some(v) = self {
            e.put(v);
        }
    }
    fn decode(d: &mut Decoder<'_>) -> Result<Self> {
        Ok(if d.get::<bool>()? {
            Some(d.get()?)
        } else {
            None
        })
    }
}

impl<T: Codec> Codec for Vec<T> {
    fn encode(&self, e: &mut Encoder) {
        e.put(&self.len());
        for v in self {
            e.put(v);
        }
    }
    fn decode(d: &mut Decoder<'_>) -> Result<Self> {
        let n = d.len()?;
        (0..n).map(|_| d.get()).collect()
    }
}

impl<A: Codec, B: Codec> Codec for (A, B) {
    fn encode(&self, e: &mut Encoder) {
        e.put(&self.0);
        e.put(&self.1);
    }
    fn decode(d: &mut Decoder<'_>) -> Result<Self> {
        Ok((d.get()?, d.get()?))
    }
}

impl<A: Codec, B: Codec, C: Codec> Codec for (A, B, C) {
    fn encode(&self, e: &mut Encoder) {
        e.put(&self.0);
        e.put(&self.1);
        e.put(&self.2);
    }
    fn decode(d: &mut Decoder<'_>) -> Result<Self> {
        Ok((d.get()?, d.get()?, d.get()?))
    }
}

impl Codec for Point3<f64> {
    fn encode(&self, e: &mut Encoder) {
        e.put(&(self.x, self.y, self.z));
    }
    fn decode(d: &mut Decoder<'_>) -> Result<Self> {
        let (x, y, z) = d.get()?;
        Ok(Point3::new(x, y, z))
    }
}

impl Codec for Embodiment {
    fn encode(&self, e: &mut Encoder) {
        let tag: u8 = match self {
            Embodiment::Human => 0,
            Embodiment::Robot => 1,
        };
        e.put(&tag);
    }
    fn decode(d: &mut Decoder<'_>) -> Result<Self> {
        match d.get::<u8>()? {
            0 => Ok(Embodiment::Human),
            1 => Ok(Embodiment::Robot),
            b => Err(d.error(format!("{b} names no embodiment"))),
        }
    }
}

impl Codec for Trajectory {
    fn encode(&self, e: &mut Encoder) {
        let Trajectory {
            embodiment,
            dt,
            values,
        } = self;
        e.put(embodiment);
        e.put(dt);
        e.put(values);
    }
    fn decode(d: &mut Decoder<'_>) -> Result<Self> {
        let embodiment: Embodiment = d.get()?;
        let dt = d.get()?;
        let values: Vec<f32> = d.get()?;
        if !values.len().is_multiple_of(embodiment.dim()) {
            return Err(d.error(format!(
                "{} values do not make whole {}-channel frames",
                values.len(),
                embodiment.dim()
            )));
        }
        // Exactly the values written (no finiteness check: what the run held, it gets).
        Ok(Trajectory {
            embodiment,
            dt,
            values,
        })
    }
}

impl Codec for LimitKind {
    fn encode(&self, e: &mut Encoder) {
        // The position in `LimitKind::ALL`.
        let i: usize = match self {
            LimitKind::Position => 0,
            LimitKind::Velocity => 1,
            LimitKind::Acceleration => 2,
            LimitKind::Jerk => 3,
            LimitKind::Torque => 4,
            LimitKind::TorqueRate => 5,
        };
        e.put(&i);
    }
    fn decode(d: &mut Decoder<'_>) -> Result<Self> {
        let i: usize = d.get()?;
        LimitKind::ALL
            .get(i)
            .copied()
            .ok_or_else(|| d.error(format!("{i} names no limit kind")))
    }
}

impl Codec for LimitViolation {
    fn encode(&self, e: &mut Encoder) {
        let LimitViolation {
            joint,
            kind,
            start,
            time,
            duration,
            value,
            limit,
        } = self;
        e.put(joint);
        e.put(kind);
        e.put(&(*start, *time, *duration));
        e.put(&(*value, *limit));
    }
    fn decode(d: &mut Decoder<'_>) -> Result<Self> {
        let joint = d.get()?;
        let kind = d.get()?;
        let (start, time, duration) = d.get()?;
        let (value, limit) = d.get()?;
        Ok(LimitViolation {
            joint,
            kind,
            start,
            time,
            duration,
            value,
            limit,
        })
    }
}

impl Codec for PlannerStats {
    fn encode(&self, e: &mut Encoder) {
        let PlannerStats {
            updates,
            planned,
            infeasible,
            seconds,
            max_seconds,
        } = self;
        e.put(&(*updates, *planned, *infeasible));
        e.put(&(*seconds, *max_seconds));
    }
    fn decode(d: &mut Decoder<'_>) -> Result<Self> {
        let (updates, planned, infeasible) = d.get()?;
        let (seconds, max_seconds) = d.get()?;
        Ok(PlannerStats {
            updates,
            planned,
            infeasible,
            seconds,
            max_seconds,
        })
    }
}

impl Codec for PredictionError {
    fn encode(&self, e: &mut Encoder) {
        let PredictionError {
            before_catch,
            horizontal,
            time,
        } = self;
        e.put(&(*before_catch, *horizontal, *time));
    }
    fn decode(d: &mut Decoder<'_>) -> Result<Self> {
        let (before_catch, horizontal, time) = d.get()?;
        Ok(PredictionError {
            before_catch,
            horizontal,
            time,
        })
    }
}

impl Codec for PlatformRecord {
    fn encode(&self, e: &mut Encoder) {
        let PlatformRecord {
            fused,
            rejected,
            missed,
            predictions,
            planner,
            first_plan_tick,
            prediction_errors,
        } = self;
        e.put(&(*fused, *rejected, *missed));
        e.put(predictions);
        e.put(planner);
        e.put(first_plan_tick);
        e.put(prediction_errors);
    }
    fn decode(d: &mut Decoder<'_>) -> Result<Self> {
        let (fused, rejected, missed) = d.get()?;
        Ok(PlatformRecord {
            fused,
            rejected,
            missed,
            predictions: d.get()?,
            planner: d.get()?,
            first_plan_tick: d.get()?,
            prediction_errors: d.get()?,
        })
    }
}

impl Codec for TrialRecord {
    fn encode(&self, e: &mut Encoder) {
        let TrialRecord {
            index,
            success,
            failure,
            aborted,
            smoothness,
            ball_height,
            release_time,
            catch_time,
            executed,
            commanded,
            platform,
        } = self;
        e.put(index);
        e.put(success);
        e.put(failure);
        e.put(aborted);
        e.put(smoothness);
        e.put(ball_height);
        e.put(release_time);
        e.put(catch_time);
        e.put(executed);
        e.put(commanded);
        e.put(platform);
    }
    fn decode(d: &mut Decoder<'_>) -> Result<Self> {
        Ok(TrialRecord {
            index: d.get()?,
            success: d.get()?,
            failure: d.get()?,
            aborted: d.get()?,
            smoothness: d.get()?,
            ball_height: d.get()?,
            release_time: d.get()?,
            catch_time: d.get()?,
            executed: d.get()?,
            commanded: d.get()?,
            platform: d.get()?,
        })
    }
}

impl Codec for TrajectoryFacts {
    fn encode(&self, e: &mut Encoder) {
        let TrajectoryFacts {
            gen_seconds,
            passes_limits,
            paired,
        } = self;
        e.put(gen_seconds);
        e.put(passes_limits);
        e.put(paired);
    }
    fn decode(d: &mut Decoder<'_>) -> Result<Self> {
        Ok(TrajectoryFacts {
            gen_seconds: d.get()?,
            passes_limits: d.get()?,
            paired: d.get()?,
        })
    }
}

impl Codec for TrialPart {
    fn encode(&self, e: &mut Encoder) {
        let TrialPart { facts, records } = self;
        e.put(facts);
        e.put(records);
    }
    fn decode(d: &mut Decoder<'_>) -> Result<Self> {
        Ok(TrialPart {
            facts: d.get()?,
            records: d.get()?,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn trajectory(seed: f32) -> Trajectory {
        Trajectory {
            embodiment: Embodiment::Robot,
            dt: 0.02,
            values: (0..24).map(|i| seed + i as f32 * 0.1).collect(),
        }
    }

    /// A part with every field set, and the awkward floats (NaN, -0.0, infinity).
    fn part() -> TrialPart {
        let full = TrialRecord {
            index: 0,
            success: false,
            failure: Some("limit".into()),
            aborted: Some(LimitViolation {
                joint: 3,
                kind: LimitKind::Jerk,
                start: 0.5,
                time: 0.51,
                duration: 0.002,
                value: -7600.25,
                limit: 7500.0,
            }),
            smoothness: Some(1.0 / 3.0),
            ball_height: vec![(0.0, 0.1), (0.005, -0.0), (0.01, f64::NAN)],
            release_time: Some(0.7),
            catch_time: None,
            executed: Some(trajectory(1.0)),
            commanded: Some(trajectory(-2.0)),
            platform: Some(PlatformRecord {
                fused: 4,
                rejected: 1,
                missed: 2,
                predictions: vec![(0.8, 1.1, Point3::new(0.7, f64::INFINITY, 0.45))],
                planner: PlannerStats {
                    updates: 5,
                    planned: 3,
                    infeasible: 1,
                    seconds: 1e-3,
                    max_seconds: 4e-4,
                },
                first_plan_tick: Some(812),
                prediction_errors: vec![PredictionError {
                    before_catch: 0.3,
                    horizontal: 0.012,
                    time: -0.004,
                }],
            }),
        };
        let bare = TrialRecord {
            index: 1,
            success: true,
            failure: None,
            aborted: None,
            smoothness: None,
            ball_height: vec![],
            release_time: None,
            catch_time: Some(1.25),
            executed: None,
            commanded: None,
            platform: Some(PlatformRecord::default()),
        };
        TrialPart {
            facts: vec![
                TrajectoryFacts {
                    gen_seconds: 0.125,
                    passes_limits: false,
                    paired: Some((0.3, 0.02)),
                },
                TrajectoryFacts {
                    gen_seconds: 0.0,
                    passes_limits: true,
                    paired: None,
                },
            ],
            records: vec![vec![full.clone(), bare.clone()], vec![bare, full]],
        }
    }

    #[test]
    fn a_part_comes_back_bit_for_bit() {
        let original = part();
        let mut e = Encoder::new();
        e.put(&original);
        e.put(&"Ours (CycleVAE), cpu".to_string());
        let bytes = e.into_bytes();
        let mut d = Decoder::new(&bytes, Path::new("records.bin"));
        let back: TrialPart = d.get().unwrap();
        assert_eq!(d.get::<String>().unwrap(), "Ours (CycleVAE), cpu");
        d.finish().unwrap();
        // Debug prints every float in its shortest round-trip form, -0.0 and NaN included.
        assert_eq!(format!("{back:?}"), format!("{original:?}"));
        let z = back.records[0][0].ball_height[1].1;
        assert!(z == 0.0 && z.is_sign_negative());
        assert!(back.records[0][0].ball_height[2].1.is_nan());
    }

    #[test]
    fn every_limit_kind_and_embodiment_comes_back() {
        let path = Path::new("x");
        for kind in LimitKind::ALL {
            let mut e = Encoder::new();
            e.put(&kind);
            let bytes = e.into_bytes();
            assert_eq!(Decoder::new(&bytes, path).get::<LimitKind>().unwrap(), kind);
        }
        for embodiment in [Embodiment::Human, Embodiment::Robot] {
            let mut e = Encoder::new();
            e.put(&embodiment);
            let bytes = e.into_bytes();
            let back: Embodiment = Decoder::new(&bytes, path).get().unwrap();
            assert_eq!(back, embodiment);
        }
    }

    #[test]
    fn a_damaged_file_is_an_error_naming_it() {
        let mut e = Encoder::new();
        e.put(&part());
        let bytes = e.into_bytes();
        let path = Path::new("shard-1-of-3/records.bin");
        for cut in [0, 7, bytes.len() / 2, bytes.len() - 1] {
            let err = Decoder::new(&bytes[..cut], path)
                .get::<TrialPart>()
                .unwrap_err()
                .to_string();
            assert!(err.contains("shard-1-of-3/records.bin"), "{err}");
        }
        let mut longer = bytes.clone();
        longer.push(0);
        let mut d = Decoder::new(&longer, path);
        d.get::<TrialPart>().unwrap();
        assert!(d
            .finish()
            .unwrap_err()
            .to_string()
            .contains("1 bytes after"));
        // A huge list length is refused before anything is allocated for it.
        let mut e = Encoder::new();
        e.put(&u64::MAX);
        let bytes = e.into_bytes();
        let err = Decoder::new(&bytes, path).get::<Vec<f64>>().unwrap_err();
        assert!(
            err.to_string()
                .contains("a list of 18446744073709551615 items"),
            "{err}"
        );
    }
}
