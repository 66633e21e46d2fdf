//! Writing Arrow record batches as one Parquet file, atomically.
//!
//! Files are written by arrow-rs's `ArrowWriter` without compression (the codecs are not
//! compiled in), with the Arrow schema embedded (`ARROW:schema`), so pyarrow reads back
//! the exact Arrow types (fixed-size lists included). Each batch is one row group.

use crate::error::{Error, Result};
use arrow_array::RecordBatch;
use arrow_schema::SchemaRef;
use parquet::arrow::ArrowWriter;
use parquet::file::metadata::KeyValue;
use std::path::Path;

/// Writes `batches` (all of `schema`) to `path` as Parquet, one row group per batch, with
/// `metadata` added to the file's key-value metadata; atomically.
pub fn write_parquet(
    path: &Path,
    schema: SchemaRef,
    batches: &[RecordBatch],
    metadata: &[(&str, String)],
) -> Result<()> {
    let fail = |e: parquet::errors::ParquetError| {
        Error::format(path, format!("could not encode Parquet: {e}"))
    };
    let mut bytes = Vec::new();
    let mut writer = ArrowWriter::try_new(&mut bytes, schema, None).map_err(fail)?;
    for b in batches {
        writer.write(b).map_err(fail)?;
        writer.flush().map_err(fail)?;
    }
    for (k, v) in metadata {
        writer.append_key_value_metadata(KeyValue::new(k.to_string(), v.clone()));
    }
    writer.close().map_err(fail)?;
    crate::fsutil::write_atomic(path, &bytes)
}
