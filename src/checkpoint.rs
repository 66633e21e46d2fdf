//! Checkpoints in the safetensors format, written atomically.
//!
//! A checkpoint is a set of named f32 tensors plus string metadata (configs as JSON,
//! training counters). safetensors stores little-endian F32 with the shape, so PyTorch
//! reads them with `safetensors.torch.load_file(path)`.
//!
//! safetensors itself carries no checksum, so a flipped bit in a weight or a digit of a
//! config would load silently. Every checkpoint written here therefore stores a CRC-32 of
//! its whole content (names, shapes, values and metadata) under [`CRC_KEY`], and
//! [`Checkpoint::load`] requires and verifies it: a file without it (written elsewhere,
//! or by an xembody before the CRC, or whose key itself was damaged) is refused, and
//! [`Checkpoint::load_unverified`] reads such a file deliberately.

use crate::data::normalize::NormStats;
use crate::data::Embodiment;
use crate::error::{Error, Result};
use crate::fsutil::write_atomic;
use crate::nn::Param;
use crate::tensor::{Device, Tensor};
use safetensors::tensor::{Dtype, TensorView};
use std::collections::{BTreeMap, HashMap};
use std::path::Path;

/// Metadata key of the content CRC-32 (hex) written by [`Checkpoint::save`].
pub const CRC_KEY: &str = "xembody.crc32";

/// Named tensors (host copies) and metadata, ready to save or just loaded.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Checkpoint {
    tensors: BTreeMap<String, (Vec<usize>, Vec<f32>)>,
    metadata: BTreeMap<String, String>,
}

impl Checkpoint {
    /// An empty checkpoint.
    pub fn new() -> Checkpoint {
        Checkpoint::default()
    }

    /// Stores a copy of `tensor` under `name`.
    pub fn put(&mut self, name: impl Into<String>, tensor: &Tensor) -> Result<()> {
        self.tensors
            .insert(name.into(), (tensor.shape().to_vec(), tensor.to_vec()?));
        Ok(())
    }

    /// Stores host values under `name`.
    pub fn put_values(
        &mut self,
        name: impl Into<String>,
        shape: &[usize],
        values: Vec<f32>,
    ) -> Result<()> {
        let name = name.into();
        if shape.iter().product::<usize>() != values.len() {
            return Err(Error::shape(
                "Checkpoint::put_values",
                format!("{name}: {} values for shape {shape:?}", values.len()),
            ));
        }
        self.tensors.insert(name, (shape.to_vec(), values));
        Ok(())
    }

    /// Stores the current value of every parameter under its name.
    pub fn put_params(&mut self, params: &[Param]) -> Result<()> {
        for p in params {
            self.put(p.name(), &p.get())?;
        }
        Ok(())
    }

    /// Sets a metadata entry.
    pub fn set_meta(&mut self, key: impl Into<String>, value: impl Into<String>) {
        self.metadata.insert(key.into(), value.into());
    }

    /// A metadata entry, if present.
    pub fn meta(&self, key: &str) -> Option<&str> {
        self.metadata.get(key).map(String::as_str)
    }

    /// The metadata keys, sorted.
    pub fn meta_keys(&self) -> impl Iterator<Item = &str> {
        self.metadata.keys().map(String::as_str)
    }

    /// Stores normalisation statistics as exact f64 JSON in metadata `key` (a reloaded
    /// model must normalise identically) and, with `tensors`, f32 copies as the tensors
    /// `key.mean` and `key.std` for readers of the safetensors file.
    pub fn put_norm_stats(&mut self, key: &str, stats: &NormStats, tensors: bool) -> Result<()> {
        let exact = serde_json::json!({ "mean": stats.mean, "std": stats.std });
        self.set_meta(key, exact.to_string());
        if tensors {
            let d = stats.dim();
            let f32s = |v: &[f64]| v.iter().map(|&x| x as f32).collect::<Vec<f32>>();
            self.put_values(format!("{key}.mean"), &[d], f32s(&stats.mean))?;
            self.put_values(format!("{key}.std"), &[d], f32s(&stats.std))?;
        }
        Ok(())
    }

    /// The statistics [`Checkpoint::put_norm_stats`] stored under `key`, for `embodiment`;
    /// an error names the key when they are missing, malformed or of another width.
    pub fn norm_stats(&self, key: &str, embodiment: Embodiment) -> Result<NormStats> {
        #[derive(serde::Deserialize)]
        struct Exact {
            mean: Vec<f64>,
            std: Vec<f64>,
        }
        let text = self
            .meta(key)
            .ok_or_else(|| Error::invalid("checkpoint", format!("no {key} metadata")))?;
        let exact: Exact = serde_json::from_str(text)
            .map_err(|e| Error::invalid(format!("checkpoint {key}"), e.to_string()))?;
        let d = embodiment.dim();
        if exact.mean.len() != d || exact.std.len() != d {
            return Err(Error::invalid(
                format!("checkpoint {key}"),
                format!(
                    "{} means and {} stds for the {d} {} channels",
                    exact.mean.len(),
                    exact.std.len(),
                    embodiment.name()
                ),
            ));
        }
        // A zero or negative std would write constant or mirrored trajectories.
        let channels = embodiment.channels();
        for (c, (m, s)) in exact.mean.iter().zip(&exact.std).enumerate() {
            if !(m.is_finite() && s.is_finite() && *s > 0.0) {
                return Err(Error::invalid(
                    format!("checkpoint {key}"),
                    format!(
                        "channel {c} ({}): mean {m}, std {s}; a std must be finite and positive",
                        channels.get(c).copied().unwrap_or("?")
                    ),
                ));
            }
        }
        Ok(NormStats {
            embodiment,
            mean: exact.mean,
            std: exact.std,
        })
    }

    /// Stores `config` as JSON in metadata `key` (a model's sizes and weights, so that
    /// [`Checkpoint::config`] rebuilds the same model).
    pub fn put_config<T: serde::Serialize>(&mut self, key: &str, config: &T) -> Result<()> {
        let text = serde_json::to_string(config).map_err(|e| Error::json(key, e))?;
        self.set_meta(key, text);
        Ok(())
    }

    /// The config [`Checkpoint::put_config`] stored under `key`; a checkpoint without it
    /// is "not a `kind` checkpoint".
    pub fn config<T: serde::de::DeserializeOwned>(&self, key: &str, kind: &str) -> Result<T> {
        let text = self.meta(key).ok_or_else(|| {
            Error::invalid("checkpoint", format!("no {key}: not a {kind} checkpoint"))
        })?;
        serde_json::from_str(text).map_err(|e| Error::json(format!("checkpoint {key}"), e))
    }

    /// The shape and values stored under `name`.
    pub fn values(&self, name: &str) -> Result<(&[usize], &[f32])> {
        self.tensors
            .get(name)
            .map(|(s, v)| (s.as_slice(), v.as_slice()))
            .ok_or_else(|| Error::invalid("checkpoint", format!("no tensor named {name:?}")))
    }

    /// The tensor stored under `name`, on `device`.
    pub fn tensor(&self, name: &str, device: &Device) -> Result<Tensor> {
        let (shape, values) = self.values(name)?;
        Tensor::from_vec(values.to_vec(), shape, device)
    }

    /// Sets every parameter from the tensor of the same name (shapes must match).
    pub fn load_params(&self, params: &[Param], device: &Device) -> Result<()> {
        for p in params {
            let (_, values) = self.values(p.name())?;
            // A NaN weight would surface much later as a NaN trajectory; name it here.
            if let Some(i) = values.iter().position(|v| !v.is_finite()) {
                return Err(Error::invalid(
                    format!("checkpoint tensor {}", p.name()),
                    format!("element {i} is {}; weights must be finite", values[i]),
                ));
            }
            let t = self.tensor(p.name(), device)?;
            p.set(t).map_err(|e| {
                Error::invalid(format!("checkpoint tensor {}", p.name()), e.to_string())
            })?;
        }
        Ok(())
    }

    /// Names of the stored tensors, sorted.
    pub fn names(&self) -> impl Iterator<Item = &str> {
        self.tensors.keys().map(String::as_str)
    }

    /// CRC-32 of everything the checkpoint holds, in a canonical order (tensors and
    /// metadata sorted by name; every field length-prefixed so no two contents collide by
    /// concatenation).
    fn content_crc(&self) -> u32 {
        let mut crc = crc32fast::Hasher::new();
        let mut field = |bytes: &[u8]| {
            crc.update(&(bytes.len() as u64).to_le_bytes());
            crc.update(bytes);
        };
        for (name, (shape, values)) in &self.tensors {
            field(name.as_bytes());
            let dims: Vec<u8> = shape
                .iter()
                .flat_map(|&d| (d as u64).to_le_bytes())
                .collect();
            field(&dims);
            let raw: Vec<u8> = values.iter().flat_map(|v| v.to_le_bytes()).collect();
            field(&raw);
        }
        for (key, value) in self.metadata.iter().filter(|(k, _)| *k != CRC_KEY) {
            field(key.as_bytes());
            field(value.as_bytes());
        }
        crc.finalize()
    }

    /// Writes the checkpoint to `path` atomically (temp file + rename), with its content
    /// CRC under [`CRC_KEY`].
    pub fn save(&self, path: &Path) -> Result<()> {
        let bytes: Vec<(String, Vec<u8>, Vec<usize>)> = self
            .tensors
            .iter()
            .map(|(name, (shape, values))| {
                let raw: Vec<u8> = values.iter().flat_map(|v| v.to_le_bytes()).collect();
                (name.clone(), raw, shape.clone())
            })
            .collect();
        let views = bytes
            .iter()
            .map(|(name, raw, shape)| {
                TensorView::new(Dtype::F32, shape.clone(), raw)
                    .map(|v| (name.as_str(), v))
                    .map_err(|e| Error::format(path, format!("tensor {name}: {e}")))
            })
            .collect::<Result<Vec<_>>>()?;
        let mut metadata: HashMap<String, String> = self.metadata.clone().into_iter().collect();
        metadata.insert(CRC_KEY.to_string(), format!("{:08x}", self.content_crc()));
        let buffer = safetensors::serialize(views, Some(metadata))
            .map_err(|e| Error::format(path, e.to_string()))?;
        write_atomic(path, &buffer)
    }

    /// Builds a model with `build` from the checkpoint at `path`: a checkpoint file, or a
    /// training folder holding one (see [`crate::train::checkpoint_path`]). Every error
    /// of `build` (not this kind of model, a bad config, a missing or misshapen tensor)
    /// names the file.
    pub fn load_model<T>(path: &Path, build: impl FnOnce(&Checkpoint) -> Result<T>) -> Result<T> {
        let file = if path.is_dir() {
            crate::train::checkpoint_path(path)
        } else {
            path.to_path_buf()
        };
        build(&Checkpoint::load(&file)?).map_err(|e| match e {
            Error::InvalidArgument { reason, what } => {
                Error::format(&file, format!("{what}: {reason}"))
            }
            e @ (Error::Shape { .. } | Error::NonFinite(_) | Error::Json { .. }) => {
                Error::format(&file, e.to_string())
            }
            other => other,
        })
    }

    /// Reads a checkpoint written by [`Checkpoint::save`], verifying its content CRC (a
    /// file without one is refused).
    pub fn load(path: &Path) -> Result<Checkpoint> {
        let buffer = std::fs::read(path).map_err(|e| Error::io(path, e))?;
        Checkpoint::from_bytes(path, &buffer)
    }

    /// Reads any F32 safetensors file (from PyTorch, say): a content CRC is verified
    /// when present, and its absence accepted.
    pub fn load_unverified(path: &Path) -> Result<Checkpoint> {
        let buffer = std::fs::read(path).map_err(|e| Error::io(path, e))?;
        Checkpoint::parse(path, &buffer, false)
    }

    /// [`Checkpoint::load`] of a file's bytes already in memory; `path` names them in
    /// errors.
    pub fn from_bytes(path: &Path, buffer: &[u8]) -> Result<Checkpoint> {
        Checkpoint::parse(path, buffer, true)
    }

    fn parse(path: &Path, buffer: &[u8], require_crc: bool) -> Result<Checkpoint> {
        let st = safetensors::SafeTensors::deserialize(buffer)
            .map_err(|e| Error::format(path, format!("not a safetensors file: {e}")))?;
        let (_, header) = safetensors::SafeTensors::read_metadata(buffer)
            .map_err(|e| Error::format(path, format!("bad safetensors header: {e}")))?;
        let mut ck = Checkpoint::new();
        if let Some(meta) = header.metadata() {
            ck.metadata = meta.clone().into_iter().collect();
        }
        for (name, view) in st.tensors() {
            if view.dtype() != Dtype::F32 {
                return Err(Error::format(
                    path,
                    format!(
                        "tensor {name} has dtype {:?}; only F32 is supported",
                        view.dtype()
                    ),
                ));
            }
            let values = view
                .data()
                .chunks_exact(4)
                .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
                .collect();
            ck.tensors.insert(name, (view.shape().to_vec(), values));
        }
        let stored = ck.metadata.remove(CRC_KEY);
        if stored.is_none() && require_crc {
            return Err(Error::format(
                path,
                format!(
                    "no content CRC ({CRC_KEY}): not written by this version of xembody, or damaged; retrain it (e.g. with --fresh), or read it deliberately with Checkpoint::load_unverified"
                ),
            ));
        }
        if let Some(stored) = stored {
            let computed = ck.content_crc();
            if u32::from_str_radix(&stored, 16).ok() != Some(computed) || stored.len() != 8 {
                return Err(Error::format(
                    path,
                    format!(
                        "damaged checkpoint: content CRC-32 {stored} stored, {computed:08x} computed"
                    ),
                ));
            }
        }
        Ok(ck)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn norm_stats_round_trip_exactly_and_check_the_width() {
        let stats = NormStats {
            embodiment: Embodiment::Robot,
            mean: (0..12).map(|i| 0.1 * i as f64 + 1e-12).collect(),
            std: (0..12).map(|i| 1.0 + 1.0 / 3.0 * i as f64).collect(),
        };
        let mut ck = Checkpoint::new();
        ck.put_norm_stats("norm.robot", &stats, true).unwrap();
        let back = ck.norm_stats("norm.robot", Embodiment::Robot).unwrap();
        assert_eq!(back.mean, stats.mean);
        assert_eq!(back.std, stats.std);
        let (shape, std32) = ck.values("norm.robot.std").unwrap();
        assert_eq!(shape, &[12]);
        assert_eq!(std32[3], 2.0);
        let err = ck
            .norm_stats("norm.robot", Embodiment::Human)
            .unwrap_err()
            .to_string();
        assert!(err.contains("norm.robot") && err.contains("31"), "{err}");
        let err = ck.norm_stats("norm.human", Embodiment::Human).unwrap_err();
        assert!(err.to_string().contains("no norm.human"), "{err}");
    }

    #[test]
    fn save_load_round_trip_is_bit_exact_and_bad_files_are_named() {
        let dir = std::env::temp_dir().join(format!("xembody-ck-{}", std::process::id()));
        let path = dir.join("a.safetensors");
        let dev = Device::cpu();
        let mut ck = Checkpoint::new();
        let t = Tensor::from_vec(
            vec![1.5, -0.0, f32::MIN_POSITIVE, 3.25e-7, 7.0, 1e30],
            &[2, 3],
            &dev,
        )
        .unwrap();
        ck.put("layer.weight", &t).unwrap();
        ck.put_values("step", &[1], vec![42.0]).unwrap();
        ck.set_meta("config", "{\"latent\":32}");
        ck.save(&path).unwrap();
        let back = Checkpoint::load(&path).unwrap();
        assert_eq!(back, ck);
        let bits: Vec<u32> = back
            .tensor("layer.weight", &dev)
            .unwrap()
            .to_vec()
            .unwrap()
            .iter()
            .map(|v| v.to_bits())
            .collect();
        let want: Vec<u32> = t.to_vec().unwrap().iter().map(|v| v.to_bits()).collect();
        assert_eq!(bits, want);
        assert!(back
            .tensor("missing", &dev)
            .unwrap_err()
            .to_string()
            .contains("missing"));
        std::fs::write(&path, b"not a checkpoint").unwrap();
        let err = Checkpoint::load(&path).unwrap_err().to_string();
        assert!(err.contains("a.safetensors"), "{err}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
