//! The `.pcm` model file (std only). Byte layout (see `docs/model-format.md`):
//!
//! | bytes | content |
//! |---|---|
//! | 0..4 | magic `PEPM` |
//! | 4..6 | format version, `u16` little endian ([`FORMAT_VERSION`]) |
//! | 6..n-4 | the body, postcard-encoded (varints, zigzag for signed) |
//! | n-4..n | CRC-32/ISO-HDLC (crc catalogue `CRC_32_ISO_HDLC`, the zlib CRC) of bytes 0..n-4, little endian |
//!
//! A model file is untrusted input: [`ModelFile::from_bytes`] checks
//! everything and returns an error naming the field; it never panics.

use crate::policy_section::{PolicySection, PolicySectionError};
use pepper_core::Variety;
use pepper_core::model::{
    FEATURE_FRAC_BITS, Forest, ForestError, MAX_TREE_NODES, Model, ModelError, N_COMPONENTS,
    N_FEATURES, Node, Pca, PcaError, Regression, ViewpointTime,
};
use pepper_core::policy::Policy;
use pepper_core::viewpoint::CANDIDATES;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// The four magic bytes.
pub const MAGIC: [u8; 4] = *b"PEPM";
/// The newest format version, written for a model with a learned policy
/// (version 2 = version 1's body followed by the policy section). A model
/// without one is written as version 1, byte for byte as before.
pub const FORMAT_VERSION: u16 = 2;
/// The paper-only format, still read (and written for models without a policy).
pub const FORMAT_VERSION_1: u16 = 1;
/// Longest conventions string accepted, bytes.
pub const MAX_CONVENTIONS_LEN: usize = 256;
const CRC: crc::Crc<u32> = crc::Crc::<u32>::new(&crc::CRC_32_ISO_HDLC);

/// How the model was trained (informative; shown by `pepper-train inspect`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TrainingInfo {
    /// Random seed.
    pub seed: u64,
    /// Features sampled per split.
    pub m_try: u8,
    /// Peppers in the training set.
    pub n_peppers: u32,
    /// Training rows (peppers x viewpoint combinations).
    pub n_rows: u32,
    /// Share of the feature variance explained by each component.
    pub explained_variance: [f64; N_COMPONENTS],
}

/// The parts of a model, owned.
#[derive(Debug, Clone, PartialEq)]
pub struct ModelParts {
    /// Variety.
    pub variety: Variety,
    /// Feature and hue conventions (e.g. [`pepper_core::model::DEFAULT_CONVENTIONS`]).
    pub conventions: String,
    /// Quantised PCA.
    pub pca: Pca,
    /// All trees' nodes, tree after tree.
    pub nodes: Vec<Node>,
    /// Index of each tree's first node (root) in `nodes`.
    pub tree_starts: Vec<u32>,
    /// `p_adv` regression.
    pub regression: Regression,
    /// Viewpoint table the model was trained for (ids 1..=5).
    pub viewpoints: [ViewpointTime; CANDIDATES],
    /// Training metadata.
    pub training: TrainingInfo,
    /// The learned policy (format version 2); `None`: the paper's rule.
    pub policy: Option<PolicySection>,
}

/// A validated, owned model; [`ModelFile::model`] borrows it for inference.
#[derive(Debug, Clone, PartialEq)]
pub struct ModelFile {
    parts: ModelParts,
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
    /// Unsupported format version (bytes 4..6).
    #[error(
        "format version {found} (bytes 4..6) is not supported (this reader knows {FORMAT_VERSION_1} and {FORMAT_VERSION})"
    )]
    Version {
        /// Version found.
        found: u16,
    },
    /// The CRC does not match.
    #[error(
        "CRC-32 mismatch: stored {stored:#010x} in the last 4 bytes, computed {computed:#010x}"
    )]
    Crc {
        /// CRC stored.
        stored: u32,
        /// CRC of the content.
        computed: u32,
    },
    /// The body does not decode.
    #[error("body does not decode: {0}")]
    Decode(postcard::Error),
    /// Bytes left after the body.
    #[error("{0} unexpected bytes after the body")]
    Trailing(usize),
    /// Unsupported feature quantisation.
    #[error("feature_frac_bits is {0}, this reader uses {FEATURE_FRAC_BITS}")]
    FeatureBits(u8),
    /// The conventions string is empty, too long or not printable ASCII.
    #[error("conventions string {0:?} must be 1..={MAX_CONVENTIONS_LEN} printable ASCII bytes")]
    Conventions(String),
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
    /// A tree size is 0 or too large, or the sizes do not add up.
    #[error("tree_sizes: {0}")]
    TreeSizes(String),
    /// Bad forest.
    #[error("forest: {0}")]
    Forest(#[from] ForestError),
    /// Not 5 viewpoints.
    #[error("viewpoint table has {0} entries, expected {CANDIDATES}")]
    ViewpointCount(usize),
    /// Bad viewpoint table or regression.
    #[error("{0}")]
    Model(#[from] ModelError),
    /// Bad training metadata.
    #[error("training: {0}")]
    Training(String),
    /// The policy section does not decode.
    #[error("policy section (after the version 1 body) does not decode: {0}")]
    PolicyDecode(postcard::Error),
    /// A corrupt or inconsistent policy section.
    #[error("{0}")]
    Policy(#[from] PolicySectionError),
}

/// The postcard body, field by field (order = encoding order).
#[derive(Serialize, Deserialize)]
struct Body {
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

impl ModelFile {
    /// Validates parts into a model file.
    pub fn new(parts: ModelParts) -> Result<Self, ModelFileError> {
        let c = &parts.conventions;
        if c.is_empty()
            || c.len() > MAX_CONVENTIONS_LEN
            || !c.bytes().all(|b| (0x20..0x7f).contains(&b))
        {
            return Err(ModelFileError::Conventions(c.clone()));
        }
        Model::new(
            parts.variety,
            &parts.conventions,
            parts.pca,
            Forest::new(&parts.nodes, &parts.tree_starts)?,
            parts.regression,
            parts.viewpoints,
        )?;
        let t = &parts.training;
        for (component, &value) in t.explained_variance.iter().enumerate() {
            if !(0.0..=1.0).contains(&value) {
                return Err(ModelFileError::ExplainedVariance { component, value });
            }
        }
        if !(1..=N_COMPONENTS as u8).contains(&t.m_try) {
            return Err(ModelFileError::Training(format!(
                "m_try is {}, expected 1..={N_COMPONENTS}",
                t.m_try
            )));
        }
        if let Some(p) = &parts.policy {
            p.validate()?;
        }
        Ok(ModelFile { parts })
    }

    /// The format version [`to_bytes`](Self::to_bytes) writes: 2 with a
    /// policy, 1 without.
    pub fn version(&self) -> u16 {
        if self.parts.policy.is_some() {
            FORMAT_VERSION
        } else {
            FORMAT_VERSION_1
        }
    }

    /// The learned policy, `None` for a version 1 model (the paper's rule).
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
            Forest::from_validated(&p.nodes, &p.tree_starts),
            p.regression,
            p.viewpoints,
        )
    }

    /// Encodes the file.
    pub fn to_bytes(&self) -> Vec<u8> {
        let p = &self.parts;
        let sizes = (0..p.tree_starts.len())
            .map(|t| {
                let hi = p
                    .tree_starts
                    .get(t + 1)
                    .map_or(p.nodes.len() as u32, |&s| s);
                hi - p.tree_starts[t]
            })
            .collect();
        let body = Body {
            variety: p.variety,
            conventions: p.conventions.clone(),
            feature_frac_bits: FEATURE_FRAC_BITS as u8,
            pca_mean: *p.pca.mean(),
            pca_weights: *p.pca.weights(),
            pca_shift: *p.pca.shift(),
            tree_sizes: sizes,
            nodes: p.nodes.clone(),
            regression: p.regression,
            viewpoints: p.viewpoints.to_vec(),
            training: p.training,
        };
        let mut out = Vec::with_capacity(16 + 7 * p.nodes.len());
        out.extend_from_slice(&MAGIC);
        out.extend_from_slice(&self.version().to_le_bytes());
        // Serialising plain data into a Vec cannot fail.
        if let Ok(b) = postcard::to_stdvec(&body) {
            out.extend_from_slice(&b);
        }
        if let Some(policy) = &p.policy
            && let Ok(b) = postcard::to_stdvec(policy)
        {
            out.extend_from_slice(&b);
        }
        let crc = CRC.checksum(&out);
        out.extend_from_slice(&crc.to_le_bytes());
        out
    }

    /// Decodes and validates a file's bytes.
    pub fn from_bytes(bytes: &[u8]) -> Result<Self, ModelFileError> {
        let len = bytes.len();
        if len < 10 {
            return Err(ModelFileError::TooShort { len });
        }
        let found: [u8; 4] = [bytes[0], bytes[1], bytes[2], bytes[3]];
        if found != MAGIC {
            return Err(ModelFileError::Magic { found });
        }
        let version = u16::from_le_bytes([bytes[4], bytes[5]]);
        if version != FORMAT_VERSION && version != FORMAT_VERSION_1 {
            return Err(ModelFileError::Version { found: version });
        }
        let (content, tail) = bytes.split_at(len - 4);
        let stored = u32::from_le_bytes([tail[0], tail[1], tail[2], tail[3]]);
        let computed = CRC.checksum(content);
        if stored != computed {
            return Err(ModelFileError::Crc { stored, computed });
        }
        let (body, mut rest): (Body, _) =
            postcard::take_from_bytes(&content[6..]).map_err(ModelFileError::Decode)?;
        let mut policy = None;
        if version == FORMAT_VERSION {
            let (p, r): (PolicySection, _) =
                postcard::take_from_bytes(rest).map_err(ModelFileError::PolicyDecode)?;
            policy = Some(p);
            rest = r;
        }
        if !rest.is_empty() {
            return Err(ModelFileError::Trailing(rest.len()));
        }
        if u32::from(body.feature_frac_bits) != FEATURE_FRAC_BITS {
            return Err(ModelFileError::FeatureBits(body.feature_frac_bits));
        }
        let pca = Pca::new(body.pca_mean, body.pca_weights, body.pca_shift)?;
        let mut starts = Vec::with_capacity(body.tree_sizes.len());
        let mut total: usize = 0;
        for (t, &s) in body.tree_sizes.iter().enumerate() {
            if s == 0 || s as usize > MAX_TREE_NODES {
                return Err(ModelFileError::TreeSizes(format!(
                    "tree {t} has {s} nodes, expected 1..={MAX_TREE_NODES}"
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
        ModelFile::new(ModelParts {
            variety: body.variety,
            conventions: body.conventions,
            pca,
            nodes: body.nodes,
            tree_starts: starts,
            regression: body.regression,
            viewpoints,
            training: body.training,
            policy,
        })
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

    /// Writes the file through a temporary file in the same folder and a
    /// rename, so a reader never sees half a model.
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
mod tests {
    use super::*;
    use pepper_core::model::{Child, DEFAULT_CONVENTIONS, quantise_feature};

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
            nodes,
            tree_starts: vec![0, 3, 4],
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
        use pepper_core::policy::model::{MAX_PLAN, N_INPUTS};
        use pepper_core::policy::{DecisionCosts, PolicyModel};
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

    #[test]
    fn round_trip_is_identical() {
        let f = ModelFile::new(small_parts()).unwrap();
        let bytes = f.to_bytes();
        assert_eq!(&bytes[..4], b"PEPM");
        assert_eq!(&bytes[4..6], &[1, 0]);
        let g = ModelFile::from_bytes(&bytes).unwrap();
        assert_eq!(f, g);
        assert_eq!(g.to_bytes(), bytes);
        let m = g.model();
        assert_eq!(m.forest().n_trees(), 3);
        assert_eq!(m.variety(), Variety::Yellow);
        let x = [31.0; N_FEATURES];
        assert_eq!(m.classify(&x), f.model().classify(&x));
    }

    #[test]
    fn version_1_files_are_unchanged_and_version_2_carries_the_policy() {
        // Without a policy: version 1, and the bytes do not depend on this
        // code knowing version 2 (golden prefix: magic, 01 00, variety 1).
        let v1 = ModelFile::new(small_parts()).unwrap();
        let b1 = v1.to_bytes();
        assert_eq!(&b1[..7], &[b'P', b'E', b'P', b'M', 1, 0, 1]);
        assert!(ModelFile::from_bytes(&b1).unwrap().policy().is_none());
        let mut parts = small_parts();
        parts.policy = Some(small_policy());
        let v2 = ModelFile::new(parts).unwrap();
        let b2 = v2.to_bytes();
        assert_eq!(&b2[4..6], &[2, 0]);
        // Version 2 = version 1's body, then the policy section.
        assert_eq!(&b2[6..b1.len() - 4], &b1[6..b1.len() - 4]);
        let back = ModelFile::from_bytes(&b2).unwrap();
        assert_eq!(back, v2);
        let p = back.policy().unwrap();
        assert_eq!(
            p.calibrations[0],
            pepper_core::policy::Calibration::Platt { a: 0.8, b: 0.1 }
        );
        assert_eq!(
            back.parts()
                .policy
                .as_ref()
                .unwrap()
                .semantics
                .max_extra_views,
            2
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
    }

    #[test]
    fn corrupt_policy_sections_are_refused_naming_the_field() {
        let refuse = |edit: &dyn Fn(&mut PolicySection)| {
            let mut parts = small_parts();
            let mut p = small_policy();
            edit(&mut p);
            parts.policy = Some(p.clone());
            // Through the constructor and through the bytes (bypassing it).
            let e1 = ModelFile::new(parts).unwrap_err().to_string();
            let good = {
                let mut q = small_parts();
                q.policy = Some(small_policy());
                ModelFile::new(q).unwrap().to_bytes()
            };
            let base = ModelFile::new(small_parts()).unwrap().to_bytes();
            let mut b = good[..base.len() - 4].to_vec();
            b.extend(postcard::to_stdvec(&p).unwrap());
            b.extend([0; 4]);
            fix_crc(&mut b);
            let e2 = err(&b);
            assert_eq!(e1, e2);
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
    }

    #[test]
    fn crc_is_the_zlib_crc32() {
        assert_eq!(CRC.checksum(b"123456789"), 0xcbf4_3926);
    }

    #[test]
    fn every_byte_mutation_is_refused_or_valid_never_a_panic() {
        let mut parts = small_parts();
        parts.policy = Some(small_policy());
        let bytes = ModelFile::new(parts).unwrap().to_bytes();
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

    fn reencode(parts_edit: impl FnOnce(&mut Body)) -> Vec<u8> {
        let bytes = ModelFile::new(small_parts()).unwrap().to_bytes();
        let (mut body, _): (Body, _) =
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
    fn every_loader_error_names_the_problem() {
        let good = ModelFile::new(small_parts()).unwrap().to_bytes();
        assert!(err(&good[..5]).contains("too short"));
        let mut b = good.clone();
        b[0] = b'X';
        assert!(err(&b).contains("magic"));
        let mut b = good.clone();
        b[4] = 3;
        assert!(err(&b).contains("format version 3"));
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
