//! The `.pcm` model file (std only). Byte layout (see `docs/model-format.md`):
//!
//! | bytes | content |
//! |---|---|
//! | 0..4 | magic `PEPM` |
//! | 4..6 | format version, `u16` little endian ([`FORMAT_VERSION`]) |
//! | 6..n-4 | the body, postcard-encoded (varints, zigzag for signed) |
//! | n-4..n | CRC-32/ISO-HDLC (crc catalogue `CRC_32_ISO_HDLC`, the zlib CRC) of bytes 0..n-4, little endian |
//!
//! Version 3 (written today) holds the forest in the 4-byte node layout and
//! is read by the core's in-place reader [`pepper_core::model::file::ModelBytes`]
//! (one place for the checks); versions 1 and 2 (a postcard node table, and
//! the policy section after it in version 2) are still read and converted.
//!
//! A model file is untrusted input: [`ModelFile::from_bytes`] checks
//! everything and returns an error naming the field; it never panics.

use crate::forest_table::ForestTable;
use crate::policy_section::{PolicySection, PolicySectionError};
use pepper_core::Variety;
use pepper_core::model::file::{BodyV3, CRC, FileError, ModelBytes, check_conventions, envelope};
pub use pepper_core::model::file::{
    FORMAT_VERSION, FORMAT_VERSION_1, FORMAT_VERSION_2, MAGIC, MAX_CONVENTIONS_LEN, TrainingInfo,
};
use pepper_core::model::{
    FEATURE_FRAC_BITS, ForestError, MAX_PACKED_TREE_NODES, Model, ModelError, N_COMPONENTS,
    N_FEATURES, Node, Pca, PcaError, Regression, ViewpointTime,
};
use pepper_core::policy::learned::Policy;
use pepper_core::viewpoint::CANDIDATES;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// The parts of a model, owned.
#[derive(Debug, Clone, PartialEq)]
pub struct ModelParts {
    /// Variety.
    pub variety: Variety,
    /// Feature and hue conventions (e.g. [`pepper_core::model::DEFAULT_CONVENTIONS`]).
    pub conventions: String,
    /// Quantised PCA.
    pub pca: Pca,
    /// The forest in the 4-byte layout ([`ForestTable::from_nodes`] converts
    /// a trainer's node table).
    pub forest: ForestTable,
    /// `p_adv` regression.
    pub regression: Regression,
    /// Viewpoint table the model was trained for (ids 1..=5).
    pub viewpoints: [ViewpointTime; CANDIDATES],
    /// Training metadata.
    pub training: TrainingInfo,
    /// The learned policy; `None`: the paper's rule.
    pub policy: Option<PolicySection>,
}

/// A validated, owned model; [`ModelFile::model`] borrows it for inference.
/// Two are equal when their parts are (whatever version they were read from).
#[derive(Debug, Clone)]
pub struct ModelFile {
    parts: ModelParts,
    /// The format version the file was read with (3 for a new model).
    read_version: u16,
}

impl PartialEq for ModelFile {
    fn eq(&self, other: &Self) -> bool {
        self.parts == other.parts
    }
}

/// What is wrong with a model file.
#[derive(Debug, thiserror::Error)]
pub enum ModelFileError {
    /// Error in a named file.
    #[error("model file {path}: {source}")]
    File {
        /// The file.
        path: PathBuf,
        /// The error.
        source: Box<ModelFileError>,
    },
    /// Reading or writing failed.
    #[error("i/o: {0}")]
    Io(#[from] std::io::Error),
    /// What the core's reader found (envelope, CRC, body, ranges, forest).
    #[error(transparent)]
    Format(#[from] FileError),
    /// A version 1 or 2 tree size is 0 or too large, or the sizes do not add up.
    #[error("tree_sizes: {0}")]
    TreeSizes(String),
    /// Not 5 viewpoints (versions 1 and 2).
    #[error("viewpoint table has {0} entries, expected {CANDIDATES}")]
    ViewpointCount(usize),
    /// The policy section does not decode.
    #[error("policy section does not decode: {0}")]
    PolicyDecode(postcard::Error),
    /// Bytes left after the policy section (inside its byte string in
    /// version 3, before the CRC in version 2).
    #[error("policy section: {extra} unexpected bytes after it, from byte {offset}")]
    PolicyTrailing {
        /// How many.
        extra: usize,
        /// Offset of the first in the file.
        offset: usize,
    },
    /// A corrupt or inconsistent policy section.
    #[error("{0}")]
    Policy(#[from] PolicySectionError),
}

impl From<ForestError> for ModelFileError {
    fn from(e: ForestError) -> Self {
        ModelFileError::Format(FileError::Forest(e))
    }
}

impl From<PcaError> for ModelFileError {
    fn from(e: PcaError) -> Self {
        ModelFileError::Format(FileError::Pca(e))
    }
}

impl From<ModelError> for ModelFileError {
    fn from(e: ModelError) -> Self {
        ModelFileError::Format(FileError::Model(e))
    }
}

/// The postcard body of versions 1 and 2, field by field (order = encoding
/// order); version 2 appends the policy section.
#[derive(Serialize, Deserialize)]
struct LegacyBody {
    variety: Variety,
    conventions: String,
    feature_frac_bits: u8,
    pca_mean: [i32; N_FEATURES],
    pca_weights: [[i32; N_FEATURES]; N_COMPONENTS],
    pca_shift: [u8; N_COMPONENTS],
    tree_sizes: Vec<u32>,
    nodes: Vec<Node>,
    regression: Regression,
    viewpoints: Vec<ViewpointTime>,
    training: TrainingInfo,
}

fn with_crc(mut out: Vec<u8>) -> Vec<u8> {
    let crc = CRC.checksum(&out);
    out.extend_from_slice(&crc.to_le_bytes());
    out
}

impl ModelFile {
    /// Validates parts into a model file.
    pub fn new(parts: ModelParts) -> Result<Self, ModelFileError> {
        check_conventions(&parts.conventions)?;
        Model::new(
            parts.variety,
            &parts.conventions,
            parts.pca,
            parts.forest.forest(),
            parts.regression,
            parts.viewpoints,
        )?;
        parts.training.validate()?;
        if let Some(p) = &parts.policy {
            p.validate()?;
        }
        Ok(ModelFile {
            parts,
            read_version: FORMAT_VERSION,
        })
    }

    /// The format version [`to_bytes`](Self::to_bytes) writes (3).
    pub fn version(&self) -> u16 {
        FORMAT_VERSION
    }

    /// The format version the file was read with: 1 or 2 for a converted
    /// older file, 3 otherwise.
    pub fn read_version(&self) -> u16 {
        self.read_version
    }

    /// The learned policy, `None` for a model without one (the paper's rule).
    pub fn policy(&self) -> Option<Policy<'_>> {
        self.parts.policy.as_ref().map(PolicySection::policy)
    }

    /// The parts.
    pub fn parts(&self) -> &ModelParts {
        &self.parts
    }

    /// Takes the parts back.
    pub fn into_parts(self) -> ModelParts {
        self.parts
    }

    /// A borrowed inference view.
    pub fn model(&self) -> Model<'_> {
        let p = &self.parts;
        Model::from_validated(
            p.variety,
            &p.conventions,
            p.pca,
            p.forest.forest(),
            p.regression,
            p.viewpoints,
        )
    }

    /// Encodes the file (format version 3).
    pub fn to_bytes(&self) -> Vec<u8> {
        let p = &self.parts;
        let policy = p.policy.as_ref().and_then(|s| postcard::to_stdvec(s).ok());
        let body = BodyV3 {
            variety: p.variety,
            conventions: &p.conventions,
            feature_frac_bits: FEATURE_FRAC_BITS as u8,
            pca_mean: *p.pca.mean(),
            pca_weights: *p.pca.weights(),
            pca_shift: *p.pca.shift(),
            tree_starts: p.forest.start_bytes(),
            nodes: p.forest.node_bytes(),
            regression: p.regression,
            viewpoints: p.viewpoints,
            training: p.training,
            policy: policy.as_deref(),
        };
        let mut out = Vec::with_capacity(1024 + p.forest.node_bytes().len());
        out.extend_from_slice(&MAGIC);
        out.extend_from_slice(&FORMAT_VERSION.to_le_bytes());
        // Serialising plain data into a Vec cannot fail.
        if let Ok(b) = postcard::to_stdvec(&body) {
            out.extend_from_slice(&b);
        }
        with_crc(out)
    }

    /// Encodes the file in the older format an agent before version 3 reads:
    /// version 1 without a policy, version 2 with one (the node table layout).
    pub fn to_legacy_bytes(&self) -> Vec<u8> {
        let p = &self.parts;
        let (nodes, starts) = p.forest.to_nodes();
        let tree_sizes = (0..starts.len())
            .map(|t| starts.get(t + 1).map_or(nodes.len() as u32, |&s| s) - starts[t])
            .collect();
        let body = LegacyBody {
            variety: p.variety,
            conventions: p.conventions.clone(),
            feature_frac_bits: FEATURE_FRAC_BITS as u8,
            pca_mean: *p.pca.mean(),
            pca_weights: *p.pca.weights(),
            pca_shift: *p.pca.shift(),
            tree_sizes,
            nodes,
            regression: p.regression,
            viewpoints: p.viewpoints.to_vec(),
            training: p.training,
        };
        let version = if p.policy.is_some() {
            FORMAT_VERSION_2
        } else {
            FORMAT_VERSION_1
        };
        let mut out = MAGIC.to_vec();
        out.extend_from_slice(&version.to_le_bytes());
        if let Ok(b) = postcard::to_stdvec(&body) {
            out.extend_from_slice(&b);
        }
        if let Some(policy) = &p.policy
            && let Ok(b) = postcard::to_stdvec(policy)
        {
            out.extend_from_slice(&b);
        }
        with_crc(out)
    }

    /// Decodes and validates a file's bytes (versions 1, 2 and 3).
    pub fn from_bytes(bytes: &[u8]) -> Result<Self, ModelFileError> {
        let (version, body) = envelope(bytes)?;
        if version == FORMAT_VERSION {
            return Self::from_view(&ModelBytes::parse(bytes)?, bytes.len());
        }
        Self::from_legacy(version, body)
    }

    /// Decodes the policy section at the start of `bytes`, which end where
    /// the CRC of a `file_len`-byte file starts; refuses bytes after it.
    fn policy_section(bytes: &[u8], file_len: usize) -> Result<PolicySection, ModelFileError> {
        let (p, rest): (PolicySection, _) =
            postcard::take_from_bytes(bytes).map_err(ModelFileError::PolicyDecode)?;
        if !rest.is_empty() {
            return Err(ModelFileError::PolicyTrailing {
                extra: rest.len(),
                offset: file_len - 4 - rest.len(),
            });
        }
        Ok(p)
    }

    /// Copies a checked in-place view of a `file_len`-byte file into an
    /// owned model, decoding and checking its policy section.
    fn from_view(v: &ModelBytes<'_>, file_len: usize) -> Result<Self, ModelFileError> {
        let b = v.body();
        // The policy is the body's last field: its byte string ends at the CRC.
        let policy = match v.policy_bytes() {
            None => None,
            Some(p) => Some(Self::policy_section(p, file_len)?),
        };
        let forest = ForestTable::from_packed(b.nodes.to_vec(), b.tree_starts.to_vec())?;
        let mut m = ModelFile::new(ModelParts {
            variety: b.variety,
            conventions: b.conventions.to_string(),
            pca: v.pca(),
            forest,
            regression: b.regression,
            viewpoints: b.viewpoints,
            training: b.training,
            policy,
        })?;
        m.read_version = FORMAT_VERSION;
        Ok(m)
    }

    /// Versions 1 and 2: the postcard node table, converted to the 4-byte
    /// layout (the votes stay the same, see [`ForestTable::from_nodes`]).
    fn from_legacy(version: u16, body: &[u8]) -> Result<Self, ModelFileError> {
        // `body` is bytes 6..n-4 of the file.
        let file_len = body.len() + 10;
        let (body, rest): (LegacyBody, _) =
            postcard::take_from_bytes(body).map_err(FileError::Decode)?;
        let mut policy = None;
        if version == FORMAT_VERSION_2 {
            policy = Some(Self::policy_section(rest, file_len)?);
        } else if !rest.is_empty() {
            return Err(FileError::Trailing {
                extra: rest.len(),
                offset: file_len - 4 - rest.len(),
            }
            .into());
        }
        if u32::from(body.feature_frac_bits) != FEATURE_FRAC_BITS {
            return Err(FileError::FeatureBits(body.feature_frac_bits).into());
        }
        check_conventions(&body.conventions)?;
        let pca = Pca::new(body.pca_mean, body.pca_weights, body.pca_shift)?;
        let mut starts = Vec::with_capacity(body.tree_sizes.len());
        let mut total: usize = 0;
        for (t, &s) in body.tree_sizes.iter().enumerate() {
            // The node table's links reach 32768 nodes, but every tree is
            // converted to the 4-byte layout, which holds 8186.
            if s == 0 || s as usize > MAX_PACKED_TREE_NODES {
                return Err(ModelFileError::TreeSizes(format!(
                    "tree {t} has {s} nodes, expected 1..={MAX_PACKED_TREE_NODES} (the most a tree holds in the layout a version {version} file is converted to)"
                )));
            }
            starts.push(total as u32);
            total += s as usize;
            if total > body.nodes.len() {
                return Err(ModelFileError::TreeSizes(format!(
                    "trees 0..={t} need {total} nodes, the file has {}",
                    body.nodes.len()
                )));
            }
        }
        if total != body.nodes.len() {
            return Err(ModelFileError::TreeSizes(format!(
                "trees use {total} nodes, the file has {}",
                body.nodes.len()
            )));
        }
        let viewpoints: [ViewpointTime; CANDIDATES] = body
            .viewpoints
            .as_slice()
            .try_into()
            .map_err(|_| ModelFileError::ViewpointCount(body.viewpoints.len()))?;
        let forest = ForestTable::from_nodes(&body.nodes, &starts)?;
        let mut m = ModelFile::new(ModelParts {
            variety: body.variety,
            conventions: body.conventions,
            pca,
            forest,
            regression: body.regression,
            viewpoints,
            training: body.training,
            policy,
        })?;
        m.read_version = version;
        Ok(m)
    }

    /// Reads and validates a file; errors name the path.
    pub fn read(path: &Path) -> Result<Self, ModelFileError> {
        let in_file = |e: ModelFileError| ModelFileError::File {
            path: path.to_path_buf(),
            source: Box::new(e),
        };
        let bytes = std::fs::read(path).map_err(|e| in_file(e.into()))?;
        Self::from_bytes(&bytes).map_err(in_file)
    }

    /// Writes the file (version 3) through a temporary file in the same
    /// folder and a rename, so a reader never sees half a model.
    pub fn write(&self, path: &Path) -> Result<(), ModelFileError> {
        let in_file = |e: std::io::Error| ModelFileError::File {
            path: path.to_path_buf(),
            source: Box::new(e.into()),
        };
        crate::safe_write::write_atomic(path, &self.to_bytes()).map_err(|e| match e {
            crate::safe_write::OutputError::Io { source, .. } => in_file(source),
            other => in_file(std::io::Error::other(other.to_string())),
        })
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use pepper_core::model::{Child, DEFAULT_CONVENTIONS, quantise_feature};

    const SMALL_STARTS: [u32; 3] = [0, 3, 4];

    pub(crate) fn small_parts() -> ModelParts {
        let mut mean = [0; N_FEATURES];
        mean[0] = quantise_feature(30.5);
        let mut w = [[0i32; N_FEATURES]; N_COMPONENTS];
        for (i, row) in w.iter_mut().enumerate() {
            row[i] = 1000 + i as i32;
            row[11 - i] = -77 * (i as i32 + 1);
        }
        let pca = Pca::new(mean, w, [16, 17, 18, 19, 20]).unwrap();
        let link = |i| Child::node(i).unwrap();
        let nodes = vec![
            Node {
                feature: 0,
                threshold: 10,
                left: link(1),
                right: link(2),
            },
            Node {
                feature: 1,
                threshold: -300,
                left: Child::leaf(true),
                right: Child::leaf(false),
            },
            Node {
                feature: 4,
                threshold: 20000,
                left: Child::leaf(false),
                right: Child::leaf(true),
            },
            Node {
                feature: 2,
                threshold: 0,
                left: Child::leaf(true),
                right: Child::leaf(false),
            },
            Node {
                feature: 3,
                threshold: 0,
                left: Child::leaf(false),
                right: Child::leaf(false),
            },
        ];
        ModelParts {
            variety: Variety::Yellow,
            conventions: DEFAULT_CONVENTIONS.into(),
            pca,
            forest: ForestTable::from_nodes(&nodes, &SMALL_STARTS).unwrap(),
            regression: Regression {
                intercept: 0.31,
                slope: 0.68,
            },
            viewpoints: [1, 2, 3, 4, 5].map(|id| ViewpointTime {
                id,
                t_av: 5.5 + f64::from(id),
            }),
            training: TrainingInfo {
                seed: 42,
                m_try: 2,
                n_peppers: 70,
                n_rows: 490,
                explained_variance: [0.9, 0.05, 0.03, 0.01, 0.005],
            },
            policy: None,
        }
    }

    pub(crate) fn small_policy() -> PolicySection {
        use crate::policy_section::{CalibrationMap, CostSemantics};
        use pepper_core::policy::learned::model::{MAX_PLAN, N_INPUTS};
        use pepper_core::policy::learned::{DecisionCosts, PolicyModel};
        let model = |k: f64| PolicyModel {
            mean: [0.5; N_INPUTS],
            scale: [2.0; N_INPUTS],
            intercept: core::array::from_fn(|t| k + t as f64 / 64.0),
            weights: [[0.25; N_INPUTS]; MAX_PLAN],
        };
        PolicySection {
            calibrations: [
                CalibrationMap::Platt { a: 0.8, b: 0.1 },
                CalibrationMap::Isotonic {
                    x: vec![0.1, 0.5, 0.9],
                    y: vec![0.2, 0.4, 0.95],
                },
                CalibrationMap::Platt { a: 1.1, b: -0.2 },
                CalibrationMap::Identity,
                CalibrationMap::Identity,
                CalibrationMap::Platt { a: 1.5, b: 0.0 },
            ],
            first: model(0.5),
            further: model(-0.5),
            semantics: CostSemantics {
                costs: DecisionCosts {
                    c_false_mature: 0.3,
                    c_false_immature: 0.1,
                    c_robot: 4.76e-4,
                },
                max_extra_views: 2,
            },
        }
    }

    fn fix_crc(b: &mut [u8]) {
        let n = b.len();
        let c = CRC.checksum(&b[..n - 4]);
        b[n - 4..].copy_from_slice(&c.to_le_bytes());
    }

    fn with_policy() -> ModelParts {
        let mut parts = small_parts();
        parts.policy = Some(small_policy());
        parts
    }

    #[test]
    fn round_trip_is_identical() {
        let f = ModelFile::new(small_parts()).unwrap();
        let bytes = f.to_bytes();
        assert_eq!(&bytes[..4], b"PEPM");
        assert_eq!(&bytes[4..6], &[3, 0]);
        let g = ModelFile::from_bytes(&bytes).unwrap();
        assert_eq!(f, g);
        assert_eq!(g.read_version(), 3);
        assert_eq!(g.to_bytes(), bytes);
        let m = g.model();
        assert_eq!(m.forest().n_trees(), 3);
        assert_eq!(m.forest().n_nodes(), 5);
        assert_eq!(m.variety(), Variety::Yellow);
        let x = [31.0; N_FEATURES];
        assert_eq!(m.classify(&x), f.model().classify(&x));
        // 4 bytes a node in the file: the node run is 20 bytes, in place.
        let v = ModelBytes::parse(&bytes).unwrap();
        assert_eq!(v.forest().node_bytes().len(), 20);
        assert_eq!(v.forest().node_bytes(), f.parts().forest.node_bytes());
        let w = ModelFile::new(with_policy()).unwrap();
        let back = ModelFile::from_bytes(&w.to_bytes()).unwrap();
        assert_eq!(back, w);
        assert!(back.policy().is_some());
    }

    #[test]
    fn version_1_and_2_files_are_read_and_converted() {
        // The legacy writer is the version 1 writer of before: magic, 01 00,
        // variety 1, the node table exactly as the trainer packed it.
        let v1 = ModelFile::new(small_parts()).unwrap();
        let b1 = v1.to_legacy_bytes();
        assert_eq!(&b1[..7], &[b'P', b'E', b'P', b'M', 1, 0, 1]);
        let (body, rest): (LegacyBody, _) = postcard::take_from_bytes(&b1[6..]).unwrap();
        assert_eq!(rest.len(), 4);
        assert_eq!(body.tree_sizes, vec![3, 1, 1]);
        let (nodes, starts) = small_parts().forest.to_nodes();
        assert_eq!(body.nodes, nodes);
        assert_eq!(starts, SMALL_STARTS);
        let r1 = ModelFile::from_bytes(&b1).unwrap();
        assert_eq!(r1.read_version(), 1);
        assert_eq!(r1, v1);
        assert!(r1.policy().is_none());
        assert_eq!(r1.to_bytes(), v1.to_bytes());
        let v2 = ModelFile::new(with_policy()).unwrap();
        let b2 = v2.to_legacy_bytes();
        assert_eq!(&b2[4..6], &[2, 0]);
        // Version 2 = version 1's body, then the policy section.
        assert_eq!(&b2[6..b1.len() - 4], &b1[6..b1.len() - 4]);
        let back = ModelFile::from_bytes(&b2).unwrap();
        assert_eq!(back.read_version(), 2);
        assert_eq!(back, v2);
        let p = back.policy().unwrap();
        assert_eq!(
            p.calibrations[0],
            pepper_core::policy::learned::Calibration::Platt { a: 0.8, b: 0.1 }
        );
        // A version 1 header on a version 2 body: trailing bytes.
        let mut b = b2.clone();
        b[4] = 1;
        fix_crc(&mut b);
        assert!(
            err(&b).contains("unexpected bytes after the body"),
            "{}",
            err(&b)
        );
        // A version 2 header without a policy section.
        let mut b = b1.clone();
        b[4] = 2;
        fix_crc(&mut b);
        assert!(err(&b).contains("policy section"), "{}", err(&b));
        // The in-place reader names the std reader for older files.
        let e = ModelBytes::parse(&b1).unwrap_err().to_string();
        assert!(
            e.contains("format version 1") && e.contains("std reader"),
            "{e}"
        );
    }

    /// The version 3 bytes of `small_parts` with a policy, the body edited.
    fn v3_edited<'x>(good: &'x [u8], edit: impl FnOnce(&mut BodyV3<'x>)) -> Vec<u8> {
        let view = ModelBytes::parse(good).unwrap();
        let mut body = *view.body();
        edit(&mut body);
        let mut out = good[..6].to_vec();
        out.extend(postcard::to_stdvec(&body).unwrap());
        out.extend([0; 4]);
        fix_crc(&mut out);
        out
    }

    #[test]
    fn corrupt_policy_sections_are_refused_naming_the_field() {
        let refuse = |edit: &dyn Fn(&mut PolicySection)| {
            let mut p = small_policy();
            edit(&mut p);
            let mut parts = small_parts();
            parts.policy = Some(p.clone());
            // Through the constructor, the version 3 bytes and the version 2
            // bytes (both bypassing it).
            let e1 = ModelFile::new(parts).unwrap_err().to_string();
            let pb = postcard::to_stdvec(&p).unwrap();
            let good = ModelFile::new(with_policy()).unwrap().to_bytes();
            let e3 = err(&v3_edited(&good, |b| b.policy = Some(&pb)));
            let base = ModelFile::new(small_parts()).unwrap().to_legacy_bytes();
            let mut b = base[..base.len() - 4].to_vec();
            b[4] = 2;
            b.extend(&pb);
            b.extend([0; 4]);
            fix_crc(&mut b);
            let e2 = err(&b);
            assert_eq!(e1, e2);
            assert_eq!(e1, e3);
            e1
        };
        use crate::policy_section::CalibrationMap;
        let e = refuse(&|p| p.semantics.costs.c_false_mature = -0.1);
        assert!(e.contains("c_false_mature = -0.1"), "{e}");
        let e = refuse(&|p| p.semantics.costs.c_robot = f64::NAN);
        assert!(e.contains("c_robot = NaN"), "{e}");
        let e = refuse(&|p| p.semantics.costs.c_false_immature = 0.0);
        assert!(e.contains("c_false_immature = 0"), "{e}");
        let e = refuse(&|p| p.semantics.max_extra_views = 6);
        assert!(e.contains("max_extra_views is 6"), "{e}");
        let e = refuse(&|p| {
            p.calibrations[1] = CalibrationMap::Isotonic {
                x: vec![0.5, 0.4],
                y: vec![0.1, 0.2],
            }
        });
        assert!(
            e.contains("calibration of 2 view(s)") && e.contains("knot 1"),
            "{e}"
        );
        let e = refuse(&|p| {
            p.calibrations[5] = CalibrationMap::Platt {
                a: f64::INFINITY,
                b: 0.0,
            }
        });
        assert!(e.contains("calibration of 6 view(s)"), "{e}");
        let e = refuse(&|p| p.further.scale[3] = -1.0);
        assert!(e.contains("further model") && e.contains("scale[3]"), "{e}");
        let e = refuse(&|p| p.first.intercept[7] = f64::NAN);
        assert!(
            e.contains("first model") && e.contains("intercept[7]"),
            "{e}"
        );
        // A policy that is not a policy section.
        let good = ModelFile::new(with_policy()).unwrap().to_bytes();
        let e = err(&v3_edited(&good, |b| b.policy = Some(&[1, 2, 3])));
        assert!(e.contains("policy section does not decode"), "{e}");
    }

    #[test]
    fn crc_is_the_zlib_crc32() {
        assert_eq!(CRC.checksum(b"123456789"), 0xcbf4_3926);
    }

    #[test]
    fn every_byte_mutation_is_refused_or_valid_never_a_panic() {
        let v = ModelFile::new(with_policy()).unwrap();
        for bytes in [v.to_bytes(), v.to_legacy_bytes()] {
            for i in 0..bytes.len() {
                for x in [0x01u8, 0x80, 0xff] {
                    let mut b = bytes.clone();
                    b[i] ^= x;
                    // Without fixing the CRC: always refused.
                    assert!(ModelFile::from_bytes(&b).is_err(), "byte {i} ^ {x:#x}");
                    // With the CRC fixed the body parser must still cope.
                    if i < b.len() - 4 {
                        fix_crc(&mut b);
                        if let Ok(m) = ModelFile::from_bytes(&b) {
                            // Valid mutants must still classify without panicking.
                            let _ = m.model().classify(&[12.0; N_FEATURES]);
                        }
                        if let Ok(m) = ModelBytes::parse(&b) {
                            let _ = m.model().classify(&[12.0; N_FEATURES]);
                        }
                    }
                }
            }
            for n in 0..bytes.len() {
                let mut b = bytes[..n].to_vec();
                assert!(ModelFile::from_bytes(&b).is_err(), "truncated to {n}");
                if n >= 10 {
                    fix_crc(&mut b);
                    assert!(
                        ModelFile::from_bytes(&b).is_err(),
                        "truncated to {n}, CRC fixed"
                    );
                }
            }
        }
    }

    fn reencode(parts_edit: impl FnOnce(&mut LegacyBody)) -> Vec<u8> {
        let bytes = ModelFile::new(small_parts()).unwrap().to_legacy_bytes();
        let (mut body, _): (LegacyBody, _) =
            postcard::take_from_bytes(&bytes[6..bytes.len() - 4]).unwrap();
        parts_edit(&mut body);
        let mut out = bytes[..6].to_vec();
        out.extend(postcard::to_stdvec(&body).unwrap());
        out.extend([0; 4]);
        fix_crc(&mut out);
        out
    }

    fn err(b: &[u8]) -> String {
        ModelFile::from_bytes(b).unwrap_err().to_string()
    }

    #[test]
    fn every_version_3_error_names_the_problem() {
        let good = ModelFile::new(small_parts()).unwrap().to_bytes();
        assert!(err(&good[..5]).contains("too short"));
        let mut b = good.clone();
        b[0] = b'X';
        assert!(err(&b).contains("magic"));
        let mut b = good.clone();
        b[4] = 4;
        assert!(err(&b).contains("format version 4"));
        let mut b = good.clone();
        let n = b.len();
        b[n - 1] ^= 1;
        assert!(err(&b).contains("CRC-32 mismatch"));
        let mut b = good.clone();
        b.insert(b.len() - 4, 0);
        fix_crc(&mut b);
        assert!(err(&b).contains("1 unexpected bytes"));
        let mut b = good[..good.len() - 8].to_vec();
        b.extend([0; 4]);
        fix_crc(&mut b);
        assert!(err(&b).contains("does not decode"));
        let with = ModelFile::new(with_policy()).unwrap().to_bytes();
        macro_rules! e {
            ($edit:expr) => {{
                let b = v3_edited(&with, $edit);
                let core = ModelBytes::parse(&b).unwrap_err().to_string();
                let std = err(&b);
                // One place for the checks: the std reader says what the core says.
                assert_eq!(core, std);
                std
            }};
        }
        assert!(e!(|b| b.feature_frac_bits = 8).contains("feature_frac_bits is 8"));
        assert!(e!(|b| b.conventions = "").contains("conventions"));
        assert!(e!(|b| b.conventions = "a\nb").contains("first bad byte at Some(1)"));
        assert!(e!(|b| b.pca_shift[3] = 70).contains("component 3 has shift 70"));
        let short = [0u8; 18];
        assert!(e!(|b| b.nodes = &short[..18]).contains("18 bytes, not a multiple of 4"));
        assert!(e!(|b| b.tree_starts = &short[..5]).contains("5 bytes"));
        assert!(e!(|b| b.tree_starts = &[]).contains("no trees"));
        let starts = [0, 0, 0, 0, 3, 0, 0, 0, 3, 0, 0, 0];
        assert!(e!(|b| b.tree_starts = &starts).contains("tree 2 starts at node 3"));
        let mut nodes = ModelFile::new(small_parts())
            .unwrap()
            .parts()
            .forest
            .node_bytes()
            .to_vec();
        nodes[10] |= 7; // node 2's feature bits
        assert!(e!(|b| b.nodes = &nodes).contains("tree 0 node 2 tests feature 7"));
        let mut nodes = ModelFile::new(small_parts())
            .unwrap()
            .parts()
            .forest
            .node_bytes()
            .to_vec();
        nodes[2] = 0x48; // node 0: link 9, right = node 3 of a 3-node tree
        assert!(e!(|b| b.nodes = &nodes).contains("links to node 3 of 3"));
        assert!(e!(|b| b.regression.slope = f64::NAN).contains("not finite"));
        assert!(e!(|b| b.viewpoints[2].id = 7).contains("entry 2 has id 7"));
        assert!(e!(|b| b.viewpoints[2].t_av = -1.0).contains("move time -1"));
        assert!(
            e!(|b| b.training.explained_variance[1] = f64::NAN).contains("explained_variance[1]")
        );
        assert!(e!(|b| b.training.m_try = 0).contains("m_try is 0"));
    }

    /// Issue 24: bytes after the policy section, inside its byte string in
    /// version 3 (CRC recomputed) and before the CRC in version 2, are
    /// refused naming the section and the byte offset.
    #[test]
    fn bytes_after_the_policy_section_are_refused_with_their_offset() {
        let good = ModelFile::new(with_policy()).unwrap().to_bytes();
        let pb = postcard::to_stdvec(&small_policy()).unwrap();
        for extra in [1usize, 3] {
            let mut longer = pb.clone();
            longer.extend(std::iter::repeat_n(0xAA, extra));
            let b = v3_edited(&good, |body| body.policy = Some(&longer));
            // The extra bytes end where the CRC starts.
            let offset = b.len() - 4 - extra;
            assert_eq!(&b[offset..b.len() - 4], &longer[pb.len()..]);
            let e = err(&b);
            assert_eq!(
                e,
                format!("policy section: {extra} unexpected bytes after it, from byte {offset}")
            );
            // The core's reader leaves the section's bytes to the std reader.
            assert!(ModelBytes::parse(&b).is_ok());
            // Version 2: the same bytes after the section, before the CRC.
            let mut b2 = ModelFile::new(with_policy()).unwrap().to_legacy_bytes();
            let n = b2.len();
            b2.splice(n - 4..n - 4, std::iter::repeat_n(0xAA, extra));
            fix_crc(&mut b2);
            assert_eq!(
                err(&b2),
                format!(
                    "policy section: {extra} unexpected bytes after it, from byte {}",
                    b2.len() - 4 - extra
                )
            );
        }
        // After the body of version 1 and 3: the offset too.
        let b1 = ModelFile::new(small_parts()).unwrap().to_legacy_bytes();
        let mut b = b1.clone();
        b.insert(b.len() - 4, 7);
        fix_crc(&mut b);
        assert_eq!(
            err(&b),
            format!(
                "1 unexpected bytes after the body, from byte {}",
                b1.len() - 4
            )
        );
    }

    /// Issue 24: version 1 trees that are not trees, child values outside
    /// the encodings, and trees larger than the converted layout holds.
    #[test]
    fn version_1_shapes_and_values_outside_the_format_are_refused() {
        // Child 5: neither leaf (1, 3) nor link (even).
        let e = err(&reencode(|b| b.nodes[1].right = Child::from_raw(5)));
        assert!(
            e.contains("tree 0 node 1: right child value 5 is not a defined encoding"),
            "{e}"
        );
        let e = err(&reencode(|b| b.nodes[3].left = Child::from_raw(0xffff)));
        assert!(e.contains("tree 1 node 0: left child value 65535"), "{e}");
        // Node 2 shared by nodes 0 and 1 (and node 1 still linked).
        let e = err(&reencode(|b| b.nodes[1].left = Child::node(2).unwrap()));
        assert!(
            e.contains("tree 0 node 2 is linked from node 1 and from another node"),
            "{e}"
        );
        // Node 1 unreachable.
        let e = err(&reencode(|b| b.nodes[0].left = Child::leaf(true)));
        assert!(e.contains("tree 0 node 1 is reached from no node"), "{e}");
        // A valid tree of 9000 nodes (a right chain): the declared size and
        // the limit.
        let chain = |n: usize| -> Vec<Node> {
            (0..n)
                .map(|i| Node {
                    feature: (i % 5) as u8,
                    threshold: i as i16,
                    left: Child::leaf(i % 2 == 0),
                    right: if i + 1 < n {
                        Child::node(i as u16 + 1).unwrap()
                    } else {
                        Child::leaf(true)
                    },
                })
                .collect()
        };
        for n in [8187usize, 9000] {
            let e = err(&reencode(|b| {
                b.tree_sizes = vec![n as u32];
                b.nodes = chain(n);
            }));
            assert!(
                e.contains(&format!("tree 0 has {n} nodes, expected 1..=8186")),
                "{e}"
            );
        }
        let m = ModelFile::from_bytes(&reencode(|b| {
            b.tree_sizes = vec![8186];
            b.nodes = chain(8186);
        }))
        .unwrap();
        assert_eq!(m.parts().forest.n_nodes(), 8186);
    }

    /// Version 3 node runs that are not one tree in pre-order.
    #[test]
    fn version_3_trees_that_are_not_trees_are_refused() {
        use pepper_core::model::packed::{PackedNode, pack_node};
        let good = ModelFile::new(small_parts()).unwrap().to_bytes();
        let node = |link| {
            pack_node(PackedNode {
                feature: 0,
                threshold: 0,
                link,
            })
        };
        // Tree 0: node 0 (left 1, right 2); node 1 (left leaf, right = next,
        // node 2): node 2 shared.
        let mut shared = Vec::new();
        for l in [8, 4, 1] {
            shared.extend(node(l));
        }
        shared.extend(node(1));
        shared.extend(node(0));
        let e = err(&v3_edited(&good, |b| b.nodes = &shared));
        assert!(
            e.contains(
                "tree 0 node 0: its right child is node 2, but its left subtree links to node 2"
            ),
            "{e}"
        );
        // Node 2 left out: node 0 has two leaves.
        let mut orphan = shared.clone();
        orphan[..4].copy_from_slice(&node(3));
        orphan[4..8].copy_from_slice(&node(1));
        let e = err(&v3_edited(&good, |b| b.nodes = &orphan));
        assert!(e.contains("tree 0 node 1 is reached from no node"), "{e}");
    }

    #[test]
    fn every_legacy_loader_error_names_the_problem() {
        assert!(err(&reencode(|b| b.feature_frac_bits = 8)).contains("feature_frac_bits is 8"));
        assert!(err(&reencode(|b| b.conventions.clear())).contains("conventions"));
        assert!(err(&reencode(|b| b.conventions = "a\nb".into())).contains("conventions"));
        assert!(err(&reencode(|b| b.pca_shift[3] = 70)).contains("component 3 has shift 70"));
        assert!(err(&reencode(|b| b.tree_sizes[1] = 0)).contains("tree 1 has 0 nodes"));
        assert!(err(&reencode(|b| b.tree_sizes[2] = 9)).contains("need"));
        assert!(
            err(&reencode(|b| b.tree_sizes.pop().map(|_| ()).unwrap()))
                .contains("trees use 4 nodes, the file has 5")
        );
        assert!(
            err(&reencode(|b| {
                b.tree_sizes.clear();
                b.nodes.clear();
            }))
            .contains("no trees")
        );
        assert!(err(&reencode(|b| b.nodes[2].feature = 9)).contains("tests feature 9"));
        assert!(
            err(&reencode(|b| b.nodes[1].left = Child::node(0).unwrap()))
                .contains("links to node 0")
        );
        assert!(
            err(&reencode(|b| b.nodes[0].right = Child::node(3).unwrap()))
                .contains("links to node 3 of 3")
        );
        assert!(err(&reencode(|b| b.regression.slope = f64::NAN)).contains("not finite"));
        assert!(
            err(&reencode(|b| {
                b.viewpoints.pop();
            }))
            .contains("4 entries")
        );
        assert!(err(&reencode(|b| b.viewpoints[2].id = 7)).contains("entry 2 has id 7"));
        assert!(err(&reencode(|b| b.viewpoints[2].t_av = -1.0)).contains("move time -1"));
        assert!(
            err(&reencode(|b| b.training.explained_variance[1] = f64::NAN))
                .contains("explained_variance[1]")
        );
        assert!(err(&reencode(|b| b.training.m_try = 0)).contains("m_try is 0"));
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("missing.pcm");
        let e = ModelFile::read(&p).unwrap_err().to_string();
        assert!(e.contains("missing.pcm"), "{e}");
        let p = dir.path().join("m.pcm");
        ModelFile::new(small_parts()).unwrap().write(&p).unwrap();
        assert_eq!(
            ModelFile::read(&p).unwrap(),
            ModelFile::new(small_parts()).unwrap()
        );
    }
}
