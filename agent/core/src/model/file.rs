//! The `.pcm` model file read in place (format version 3): a borrowed,
//! zero-copy, allocation-free reader over `&[u8]` (a model in flash via
//! `include_bytes!`, or a file's bytes in memory), with every check the
//! `std` reader makes. The `std` reader (`pepper_formats::model_file`) reads
//! version 3 through [`ModelBytes::parse`] and converts versions 1 and 2
//! (whose forest is a postcard node table, see `docs/model-format.md`).
//!
//! | bytes | content |
//! |---|---|
//! | `0..4` | magic `PEPM` |
//! | `4..6` | format version, `u16` little endian |
//! | `6..n-4` | the body, postcard-encoded ([`BodyV3`]) |
//! | `n-4..n` | CRC-32/ISO-HDLC (the zlib CRC) of bytes `0..n-4`, little endian |

use super::{
    FEATURE_FRAC_BITS, Forest, ForestError, Model, ModelError, N_COMPONENTS, N_FEATURES, Pca,
    PcaError, Regression, ViewpointTime,
};
use crate::Variety;
use crate::viewpoint::CANDIDATES;
use serde::{Deserialize, Serialize};

/// The four magic bytes.
pub const MAGIC: [u8; 4] = *b"PEPM";
/// The format version written today: the 4-byte forest layout, the policy
/// section optional.
pub const FORMAT_VERSION: u16 = 3;
/// The paper-only format with the postcard node table (read by the `std`
/// reader and converted).
pub const FORMAT_VERSION_1: u16 = 1;
/// Version 1 followed by the policy section (read by the `std` reader and
/// converted).
pub const FORMAT_VERSION_2: u16 = 2;
/// Longest conventions string accepted, bytes.
pub const MAX_CONVENTIONS_LEN: usize = 256;
/// Smallest file: magic, version and CRC.
pub const MIN_FILE_LEN: usize = 10;
/// The file's CRC.
pub const CRC: crc::Crc<u32> = crc::Crc::<u32>::new(&crc::CRC_32_ISO_HDLC);

/// How the model was trained (informative; shown by `pepper-train inspect`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TrainingInfo {
    /// Random seed.
    pub seed: u64,
    /// Features sampled per split, `1..=5`.
    pub m_try: u8,
    /// Peppers in the training set.
    pub n_peppers: u32,
    /// Training rows (peppers x viewpoint combinations).
    pub n_rows: u32,
    /// Share of the feature variance explained by each component, `[0, 1]`.
    pub explained_variance: [f64; N_COMPONENTS],
}

impl TrainingInfo {
    /// Checks the shares and `m_try`.
    pub fn validate(&self) -> Result<(), FileError> {
        for (component, &value) in self.explained_variance.iter().enumerate() {
            if !(0.0..=1.0).contains(&value) {
                return Err(FileError::ExplainedVariance { component, value });
            }
        }
        if !(1..=N_COMPONENTS as u8).contains(&self.m_try) {
            return Err(FileError::MTry(self.m_try));
        }
        Ok(())
    }
}

/// What is wrong with a model file's bytes.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FileError {
    /// Too short to hold magic, version and CRC.
    #[error("{len} bytes is too short for a model file (at least 10)")]
    TooShort {
        /// Length found.
        len: usize,
    },
    /// Bytes 0..4 are not `PEPM`.
    #[error("bytes 0..4 are {found:02x?}, not the magic \"PEPM\"")]
    Magic {
        /// Bytes found.
        found: [u8; 4],
    },
    /// Unknown format version (bytes 4..6).
    #[error(
        "format version {found} (bytes 4..6) is not supported (this reader knows 1, 2 and {FORMAT_VERSION})"
    )]
    Version {
        /// Version found.
        found: u16,
    },
    /// A version 1 or 2 file given to the in-place reader.
    #[error(
        "format version {found} holds a postcard node table that is converted on load by the std reader (pepper-agent); the in-place reader needs version {FORMAT_VERSION}"
    )]
    Legacy {
        /// Version found.
        found: u16,
    },
    /// The CRC does not match.
    #[error(
        "CRC-32 mismatch: stored {stored:#010x} in the last 4 bytes, computed {computed:#010x}"
    )]
    Crc {
        /// CRC in the file.
        stored: u32,
        /// CRC of the content.
        computed: u32,
    },
    /// The body does not decode.
    #[error("body (from byte 6) does not decode: {0}")]
    Decode(postcard::Error),
    /// Bytes left after the body.
    #[error("{extra} unexpected bytes after the body, from byte {offset}")]
    Trailing {
        /// How many.
        extra: usize,
        /// Offset of the first in the file.
        offset: usize,
    },
    /// Unsupported feature quantisation.
    #[error("feature_frac_bits is {0}, this reader uses {FEATURE_FRAC_BITS}")]
    FeatureBits(u8),
    /// The conventions string is empty, too long or not printable ASCII.
    #[error(
        "conventions string of {len} bytes (first bad byte at {bad:?}) must be 1..={MAX_CONVENTIONS_LEN} printable ASCII bytes"
    )]
    Conventions {
        /// Its length.
        len: usize,
        /// Index of the first byte that is not printable ASCII.
        bad: Option<usize>,
    },
    /// Bad PCA.
    #[error("pca: {0}")]
    Pca(#[from] PcaError),
    /// An explained-variance share is not in [0, 1].
    #[error("explained_variance[{component}] = {value}, expected a share in [0, 1]")]
    ExplainedVariance {
        /// Component.
        component: usize,
        /// Value found.
        value: f64,
    },
    /// `m_try` out of range.
    #[error("training: m_try is {0}, expected 1..={N_COMPONENTS}")]
    MTry(u8),
    /// Bad forest.
    #[error("forest: {0}")]
    Forest(#[from] ForestError),
    /// Bad viewpoint table or regression.
    #[error("{0}")]
    Model(#[from] ModelError),
}

/// Checks a conventions string: 1..=256 printable ASCII bytes.
pub fn check_conventions(c: &str) -> Result<(), FileError> {
    let bad = c.bytes().position(|b| !(0x20..0x7f).contains(&b));
    if c.is_empty() || c.len() > MAX_CONVENTIONS_LEN || bad.is_some() {
        return Err(FileError::Conventions { len: c.len(), bad });
    }
    Ok(())
}

/// Checks length, magic, version (1, 2 or 3) and CRC; returns the version
/// and the body (bytes `6..n-4`).
pub fn envelope(bytes: &[u8]) -> Result<(u16, &[u8]), FileError> {
    let len = bytes.len();
    if len < MIN_FILE_LEN {
        return Err(FileError::TooShort { len });
    }
    let found = [bytes[0], bytes[1], bytes[2], bytes[3]];
    if found != MAGIC {
        return Err(FileError::Magic { found });
    }
    let version = u16::from_le_bytes([bytes[4], bytes[5]]);
    if !(FORMAT_VERSION_1..=FORMAT_VERSION).contains(&version) {
        return Err(FileError::Version { found: version });
    }
    let (content, tail) = bytes.split_at(len - 4);
    let stored = u32::from_le_bytes([tail[0], tail[1], tail[2], tail[3]]);
    let computed = CRC.checksum(content);
    if stored != computed {
        return Err(FileError::Crc { stored, computed });
    }
    Ok((version, &content[6..]))
}

/// The version 3 body, field by field in encoding order (postcard). The
/// byte runs are postcard byte strings (varint length, then the bytes).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct BodyV3<'a> {
    /// `0` red, `1` yellow.
    pub variety: Variety,
    /// Feature and hue conventions.
    pub conventions: &'a str,
    /// Must be [`FEATURE_FRAC_BITS`].
    pub feature_frac_bits: u8,
    /// Quantised PCA means.
    pub pca_mean: [i32; N_FEATURES],
    /// Quantised PCA weights, a row per component.
    pub pca_weights: [[i32; N_FEATURES]; N_COMPONENTS],
    /// Rounding shift per component.
    pub pca_shift: [u8; N_COMPONENTS],
    /// Tree starts, a `u32` little endian per tree.
    pub tree_starts: &'a [u8],
    /// Nodes in the 4-byte layout ([`super::packed`]).
    pub nodes: &'a [u8],
    /// `p_adv` regression.
    pub regression: Regression,
    /// Viewpoints 1..=5.
    pub viewpoints: [ViewpointTime; CANDIDATES],
    /// Training metadata.
    pub training: TrainingInfo,
    /// The policy section (postcard, `docs/model-format.md`), if any; decoded
    /// and checked by the `std` reader.
    pub policy: Option<&'a [u8]>,
}

/// A version 3 model file, validated, borrowing its bytes.
#[derive(Debug, Clone, Copy)]
pub struct ModelBytes<'a> {
    body: BodyV3<'a>,
    pca: Pca,
    forest: Forest<'a>,
}

impl<'a> ModelBytes<'a> {
    /// Checks everything (envelope, CRC, body, every field's range, the
    /// forest's bounds) and borrows the bytes; never panics, never allocates.
    pub fn parse(bytes: &'a [u8]) -> Result<Self, FileError> {
        let (version, body) = envelope(bytes)?;
        if version != FORMAT_VERSION {
            return Err(FileError::Legacy { found: version });
        }
        let (body, rest): (BodyV3<'a>, _) =
            postcard::take_from_bytes(body).map_err(FileError::Decode)?;
        if !rest.is_empty() {
            // The body ends where the CRC starts.
            return Err(FileError::Trailing {
                extra: rest.len(),
                offset: bytes.len() - 4 - rest.len(),
            });
        }
        if u32::from(body.feature_frac_bits) != FEATURE_FRAC_BITS {
            return Err(FileError::FeatureBits(body.feature_frac_bits));
        }
        check_conventions(body.conventions)?;
        let pca = Pca::new(body.pca_mean, body.pca_weights, body.pca_shift)?;
        let forest = Forest::new(body.nodes, body.tree_starts)?;
        Model::new(
            body.variety,
            body.conventions,
            pca,
            forest,
            body.regression,
            body.viewpoints,
        )?;
        body.training.validate()?;
        Ok(ModelBytes { body, pca, forest })
    }

    /// The decoded body.
    pub fn body(&self) -> &BodyV3<'a> {
        &self.body
    }
    /// The PCA.
    pub fn pca(&self) -> Pca {
        self.pca
    }
    /// The forest.
    pub fn forest(&self) -> Forest<'a> {
        self.forest
    }
    /// The training metadata.
    pub fn training(&self) -> TrainingInfo {
        self.body.training
    }
    /// The policy section's bytes, if the file has one.
    pub fn policy_bytes(&self) -> Option<&'a [u8]> {
        self.body.policy
    }
    /// The inference view.
    pub fn model(&self) -> Model<'a> {
        Model::from_validated(
            self.body.variety,
            self.body.conventions,
            self.pca,
            self.forest,
            self.body.regression,
            self.body.viewpoints,
        )
    }
}
