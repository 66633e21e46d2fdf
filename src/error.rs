//! The one error type of xembody.
//!
//! Each variant is something a caller can act on; messages name what was wrong
//! (the op and the shapes, the file and the reason, the joint, the channel).

use std::path::PathBuf;

/// Result with the xembody [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// Everything that can go wrong in xembody.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// Shapes that do not fit the op, e.g. `matmul: [2, 3] @ [4, 5]`.
    #[error("{op}: shape mismatch: {detail}")]
    Shape { op: &'static str, detail: String },

    /// An axis index out of range for the tensor's rank.
    #[error("{op}: axis {axis} is out of range for a tensor of shape {shape:?}")]
    Axis {
        op: &'static str,
        axis: usize,
        shape: Vec<usize>,
    },

    /// Operands live on different devices.
    #[error("{op}: operands are on different devices ({lhs} and {rhs}); move one with to_device")]
    DeviceMismatch {
        op: &'static str,
        lhs: String,
        rhs: String,
    },

    /// The requested device cannot be opened (no adapter, bad `XEMBODY_DEVICE`, ...).
    #[error("device unavailable: {0}")]
    DeviceUnavailable(String),

    /// A failure inside the GPU backend (shader, buffer mapping, device lost).
    #[error("gpu backend: {0}")]
    Gpu(String),

    /// A caller-supplied argument that is invalid for reasons other than shape.
    #[error("{what}: {reason}")]
    InvalidArgument { what: String, reason: String },

    /// A numeric failure: NaN/Inf where finite values are required.
    #[error("non-finite value: {0}")]
    NonFinite(String),

    /// Reading or writing a file failed.
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },

    /// A file that exists but whose contents are not what was expected.
    #[error("{path}: {reason}")]
    Format { path: PathBuf, reason: String },

    /// A value that could not be encoded or decoded as JSON (a config in a checkpoint,
    /// a metadata field), with what it was.
    #[error("{what}: {source}")]
    Json {
        what: String,
        #[source]
        source: serde_json::Error,
    },

    /// A robot description (URDF) problem: missing link or joint, bad limits.
    #[error("robot model: {0}")]
    Robot(String),

    /// A simulation that could not be run as asked.
    #[error("simulation: {0}")]
    Sim(String),
}

impl Error {
    /// Shorthand for [`Error::Shape`].
    pub fn shape(op: &'static str, detail: impl Into<String>) -> Self {
        Error::Shape {
            op,
            detail: detail.into(),
        }
    }

    /// Shorthand for [`Error::InvalidArgument`].
    pub fn invalid(what: impl Into<String>, reason: impl Into<String>) -> Self {
        Error::InvalidArgument {
            what: what.into(),
            reason: reason.into(),
        }
    }

    /// Shorthand for [`Error::Io`].
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Error::Io {
            path: path.into(),
            source,
        }
    }

    /// Shorthand for [`Error::Json`].
    pub fn json(what: impl Into<String>, source: serde_json::Error) -> Self {
        Error::Json {
            what: what.into(),
            source,
        }
    }

    /// Shorthand for [`Error::Format`].
    pub fn format(path: impl Into<PathBuf>, reason: impl Into<String>) -> Self {
        Error::Format {
            path: path.into(),
            reason: reason.into(),
        }
    }
}
