//! An MCAP file read into memory, with record iteration that reports problems by file.

use mcap::records::{Metadata, Record};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use crate::error::{Error, Result};

/// A channel of an MCAP file, with its schema's name and encoding.
#[derive(Clone, Debug, PartialEq)]
pub struct ChannelInfo {
    /// Channel id within the file.
    pub id: u16,
    /// Topic name.
    pub topic: String,
    /// Message encoding (`cdr`, `json`, ...).
    pub message_encoding: String,
    /// Schema name (`sensor_msgs/msg/JointState`, ...), empty without a schema.
    pub schema_name: String,
    /// Schema encoding (`ros2msg`, `jsonschema`, ...), empty without a schema.
    pub schema_encoding: String,
}

impl ChannelInfo {
    /// `topic (schema, encoding)`, for error messages.
    pub fn describe(&self) -> String {
        let schema = if self.schema_name.is_empty() {
            "no schema"
        } else {
            &self.schema_name
        };
        format!("{} ({schema}, {})", self.topic, self.message_encoding)
    }
}

/// Largest record the reader accepts, compressed or decompressed, bytes (256 MiB). The
/// datasets' chunks are a few MiB, rosbag2's default chunk is 768 KiB; a length field
/// beyond this is damage, and is refused before anything that size is allocated.
pub const MAX_RECORD_BYTES: usize = 1 << 28;

/// The bytes of one MCAP file, verified: every CRC the file carries (chunks, data
/// section, summary section) matches, and no record is longer than [`MAX_RECORD_BYTES`].
pub struct McapSource {
    path: PathBuf,
    bytes: Vec<u8>,
}

impl McapSource {
    /// Reads `path`, checking that it starts like an MCAP file and verifying it (see the
    /// type's docs).
    pub fn open(path: &Path) -> Result<Self> {
        let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
        Self::from_bytes(path, bytes)
    }

    /// The file's `bytes` already in memory, verified as [`McapSource::open`] does;
    /// `path` names them in errors.
    pub fn from_bytes(path: &Path, bytes: Vec<u8>) -> Result<Self> {
        if !bytes.starts_with(mcap::MAGIC) {
            return Err(Error::format(
                path,
                "not an MCAP file (it does not start with the MCAP magic bytes)",
            ));
        }
        let source = Self {
            path: path.to_path_buf(),
            bytes,
        };
        source.verify()?;
        Ok(source)
    }

    /// One pass over the file with every CRC check and the record length limit on. A
    /// CRC of 0 means "not computed" in MCAP and is not checked.
    fn verify(&self) -> Result<()> {
        use mcap::sans_io::linear_reader::{LinearReadEvent, LinearReader, LinearReaderOptions};
        let options = LinearReaderOptions::default()
            .with_prevalidate_chunk_crcs(true)
            .with_validate_data_section_crc(true)
            .with_validate_summary_section_crc(true)
            .with_record_length_limit(MAX_RECORD_BYTES);
        let mut reader = LinearReader::new_with_options(options);
        let mut offset = 0;
        while let Some(event) = reader.next_event() {
            match event.map_err(|e| {
                self.error(format!(
                    "truncated or damaged MCAP file (verified up to byte {offset} of {}): {e}",
                    self.bytes.len()
                ))
            })? {
                LinearReadEvent::ReadRequest(need) => {
                    let n = need.min(self.bytes.len() - offset);
                    reader
                        .insert(n)
                        .copy_from_slice(&self.bytes[offset..offset + n]);
                    reader.notify_read(n);
                    offset += n;
                }
                LinearReadEvent::Record { .. } => {}
            }
        }
        Ok(())
    }

    /// The file's path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// An error about this file.
    pub fn error(&self, reason: impl Into<String>) -> Error {
        Error::format(&self.path, reason)
    }

    fn damaged(&self, e: mcap::McapError) -> Error {
        self.error(format!("truncated or damaged MCAP file: {e}"))
    }

    /// All metadata records, in file order (read without decompressing chunks, since
    /// metadata records never sit inside chunks).
    pub fn metadata(&self) -> Result<Vec<Metadata>> {
        let mut out = Vec::new();
        let reader = mcap::read::LinearReader::new(&self.bytes).map_err(|e| self.damaged(e))?;
        for record in reader {
            if let Record::Metadata(m) = record.map_err(|e| self.damaged(e))? {
                out.push(m);
            }
        }
        Ok(out)
    }

    /// Visits every message in file order with its channel; `visit` may fail.
    pub fn for_each_message(
        &self,
        visit: impl FnMut(&ChannelInfo, u64, &[u8]) -> Result<()>,
    ) -> Result<()> {
        self.scan(|_| {}, visit)
    }

    /// Every channel of the file, by id (from a full pass over the records).
    pub fn channels(&self) -> Result<BTreeMap<u16, ChannelInfo>> {
        let mut out = BTreeMap::new();
        self.scan(
            |c| {
                out.insert(c.id, c.clone());
            },
            |_, _, _| Ok(()),
        )?;
        Ok(out)
    }

    /// One pass over all records: channels as they are defined, then messages.
    ///
    /// Schemas and channels are collected as they appear (the MCAP spec requires them
    /// before the messages that use them); a truncated file fails at the cut.
    fn scan(
        &self,
        mut on_channel: impl FnMut(&ChannelInfo),
        mut on_message: impl FnMut(&ChannelInfo, u64, &[u8]) -> Result<()>,
    ) -> Result<()> {
        let mut schemas: BTreeMap<u16, (String, String)> = BTreeMap::new();
        let mut channels: BTreeMap<u16, ChannelInfo> = BTreeMap::new();
        let reader = mcap::read::ChunkFlattener::new(&self.bytes).map_err(|e| self.damaged(e))?;
        for record in reader {
            match record.map_err(|e| self.damaged(e))? {
                Record::Schema { header, .. } => {
                    schemas.insert(header.id, (header.name, header.encoding));
                }
                Record::Channel(c) => {
                    let (schema_name, schema_encoding) = match c.schema_id {
                        0 => (String::new(), String::new()),
                        id => schemas.get(&id).cloned().ok_or_else(|| {
                            self.error(format!(
                                "channel {} refers to schema {id}, which is not defined before it",
                                c.topic
                            ))
                        })?,
                    };
                    let info = ChannelInfo {
                        id: c.id,
                        topic: c.topic,
                        message_encoding: c.message_encoding,
                        schema_name,
                        schema_encoding,
                    };
                    on_channel(&info);
                    channels.insert(c.id, info);
                }
                Record::Message { header, data } => {
                    let channel = channels.get(&header.channel_id).ok_or_else(|| {
                        self.error(format!(
                            "a message refers to channel {}, which is not defined",
                            header.channel_id
                        ))
                    })?;
                    on_message(channel, header.log_time, &data)?;
                }
                _ => {}
            }
        }
        Ok(())
    }
}
