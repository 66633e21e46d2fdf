//! The subset of OMG CDR (XCDR1, plain) that ROS 2 messages use: primitives aligned to
//! their size, strings as a u32 length (including the terminating NUL) and bytes,
//! sequences as a u32 count and elements.
//!
//! A payload starts with a 4-byte encapsulation header: `00 01 00 00` for little endian
//! (what rosbag2 records on every common platform), `00 00 00 00` for big endian.
//! Alignment counts from after that header. Readers ignore bytes after the last field:
//! some middleware pads or appends to the serialised message.

/// Why a CDR payload could not be decoded; `what` names the field being read.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum CdrError {
    /// Fewer than the 4 bytes of the encapsulation header.
    #[error("{len} bytes is too short for a CDR encapsulation header")]
    NoHeader { len: usize },
    /// An encapsulation other than plain CDR.
    #[error(
        "unsupported CDR encapsulation {0:02x} {1:02x} (only plain CDR, big or little endian)"
    )]
    Encapsulation(u8, u8),
    /// The payload ends inside a field.
    #[error("payload ends at byte {len} while reading {what} at byte {at}")]
    Truncated { what: String, at: usize, len: usize },
    /// A sequence (or string) count larger than the bytes left could hold.
    #[error("{what}: sequence of {count} elements does not fit in the {left} bytes left")]
    Oversized {
        what: String,
        count: usize,
        left: usize,
    },
    /// A string without its terminating NUL.
    #[error("{what}: string is not NUL-terminated")]
    Unterminated { what: String },
    /// A string whose bytes are not UTF-8.
    #[error("{what}: string is not UTF-8")]
    NotUtf8 { what: String },
}

/// Result of a CDR read.
pub type CdrResult<T> = Result<T, CdrError>;

const HEADER_LE: [u8; 2] = [0x00, 0x01];
const HEADER_BE: [u8; 2] = [0x00, 0x00];

/// Reads fields from one CDR payload in order.
pub struct CdrReader<'a> {
    body: &'a [u8],
    pos: usize,
    little_endian: bool,
}

impl<'a> CdrReader<'a> {
    /// A reader over a whole payload, encapsulation header included.
    pub fn new(payload: &'a [u8]) -> CdrResult<Self> {
        if payload.len() < 4 {
            return Err(CdrError::NoHeader { len: payload.len() });
        }
        let little_endian = match [payload[0], payload[1]] {
            HEADER_LE => true,
            HEADER_BE => false,
            other => return Err(CdrError::Encapsulation(other[0], other[1])),
        };
        Ok(Self {
            body: &payload[4..],
            pos: 0,
            little_endian,
        })
    }

    /// Bytes of the body read so far (after the header).
    pub fn position(&self) -> usize {
        self.pos
    }

    fn align(&mut self, n: usize) {
        self.pos = self.pos.div_ceil(n) * n;
    }

    fn take<const N: usize>(&mut self, what: &str) -> CdrResult<[u8; N]> {
        self.align(N);
        let end = self.pos + N;
        let bytes = self
            .body
            .get(self.pos..end)
            .ok_or_else(|| CdrError::Truncated {
                what: what.to_string(),
                at: self.pos,
                len: self.body.len(),
            })?;
        self.pos = end;
        let mut out = [0u8; N];
        out.copy_from_slice(bytes);
        Ok(out)
    }

    /// One octet (uint8, byte, char, bool).
    pub fn u8(&mut self, what: &str) -> CdrResult<u8> {
        Ok(self.take::<1>(what)?[0])
    }

    /// An int32.
    pub fn i32(&mut self, what: &str) -> CdrResult<i32> {
        let b = self.take::<4>(what)?;
        Ok(if self.little_endian {
            i32::from_le_bytes(b)
        } else {
            i32::from_be_bytes(b)
        })
    }

    /// A uint32.
    pub fn u32(&mut self, what: &str) -> CdrResult<u32> {
        let b = self.take::<4>(what)?;
        Ok(if self.little_endian {
            u32::from_le_bytes(b)
        } else {
            u32::from_be_bytes(b)
        })
    }

    /// A uint16.
    pub fn u16(&mut self, what: &str) -> CdrResult<u16> {
        let b = self.take::<2>(what)?;
        Ok(if self.little_endian {
            u16::from_le_bytes(b)
        } else {
            u16::from_be_bytes(b)
        })
    }

    /// A uint64.
    pub fn u64(&mut self, what: &str) -> CdrResult<u64> {
        let b = self.take::<8>(what)?;
        Ok(if self.little_endian {
            u64::from_le_bytes(b)
        } else {
            u64::from_be_bytes(b)
        })
    }

    /// A float32.
    pub fn f32(&mut self, what: &str) -> CdrResult<f32> {
        let b = self.take::<4>(what)?;
        Ok(if self.little_endian {
            f32::from_le_bytes(b)
        } else {
            f32::from_be_bytes(b)
        })
    }

    /// A float64.
    pub fn f64(&mut self, what: &str) -> CdrResult<f64> {
        let b = self.take::<8>(what)?;
        Ok(if self.little_endian {
            f64::from_le_bytes(b)
        } else {
            f64::from_be_bytes(b)
        })
    }

    /// A sequence length, checked against the bytes left so a corrupt count cannot
    /// request a huge allocation.
    pub fn sequence_len(&mut self, what: &str, min_element_size: usize) -> CdrResult<usize> {
        let n = self.u32(what)? as usize;
        let left = self.body.len().saturating_sub(self.pos);
        if n.saturating_mul(min_element_size) > left {
            return Err(CdrError::Oversized {
                what: what.to_string(),
                count: n,
                left,
            });
        }
        Ok(n)
    }

    /// A string: u32 length including the NUL, then the bytes.
    pub fn string(&mut self, what: &str) -> CdrResult<String> {
        let n = self.sequence_len(what, 1)?;
        if n == 0 {
            // Some writers encode the empty string as length 0 without a NUL.
            return Ok(String::new());
        }
        let bytes = &self.body[self.pos..self.pos + n];
        self.pos += n;
        let (text, nul) = bytes.split_at(n - 1);
        if nul != [0] {
            return Err(CdrError::Unterminated {
                what: what.to_string(),
            });
        }
        String::from_utf8(text.to_vec()).map_err(|_| CdrError::NotUtf8 {
            what: what.to_string(),
        })
    }

    /// A sequence of strings.
    pub fn string_sequence(&mut self, what: &str) -> CdrResult<Vec<String>> {
        let n = self.sequence_len(what, 4)?;
        (0..n).map(|_| self.string(what)).collect()
    }

    /// A sequence of float64 (aligned to 8 before the first element, if any).
    pub fn f64_sequence(&mut self, what: &str) -> CdrResult<Vec<f64>> {
        let n = self.sequence_len(what, 8)?;
        (0..n).map(|_| self.f64(what)).collect()
    }
}

/// Writes a little-endian CDR payload, encapsulation header first.
pub struct CdrWriter {
    buf: Vec<u8>,
}

impl Default for CdrWriter {
    fn default() -> Self {
        Self::new()
    }
}

impl CdrWriter {
    /// An empty little-endian payload (header written).
    pub fn new() -> Self {
        Self {
            buf: vec![HEADER_LE[0], HEADER_LE[1], 0, 0],
        }
    }

    fn align(&mut self, n: usize) {
        let body = self.buf.len() - 4;
        let pad = body.div_ceil(n) * n - body;
        self.buf.resize(self.buf.len() + pad, 0);
    }

    /// One octet (uint8, byte, char).
    pub fn u8(&mut self, v: u8) {
        self.buf.push(v);
    }

    /// A bool (one octet, 0 or 1).
    pub fn bool(&mut self, v: bool) {
        self.buf.push(v as u8);
    }

    /// A float32.
    pub fn f32(&mut self, v: f32) {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }

    /// An int32.
    pub fn i32(&mut self, v: i32) {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }

    /// A uint32.
    pub fn u32(&mut self, v: u32) {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }

    /// A float64.
    pub fn f64(&mut self, v: f64) {
        self.align(8);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }

    /// A string (length with NUL, bytes, NUL).
    pub fn string(&mut self, s: &str) {
        self.u32(s.len() as u32 + 1);
        self.buf.extend_from_slice(s.as_bytes());
        self.buf.push(0);
    }

    /// A sequence of strings.
    pub fn string_sequence<S: AsRef<str>>(&mut self, v: &[S]) {
        self.u32(v.len() as u32);
        for s in v {
            self.string(s.as_ref());
        }
    }

    /// A sequence of float64.
    pub fn f64_sequence(&mut self, v: impl ExactSizeIterator<Item = f64>) {
        self.u32(v.len() as u32);
        for x in v {
            self.f64(x);
        }
    }

    /// The finished payload.
    pub fn finish(self) -> Vec<u8> {
        self.buf
    }
}
