//! A cache of the features extracted from a dataset, keyed by content hash,
//! so that `evaluate`, `train`, `sensitivity`, `repeatability` and
//! `features` extract a dataset's features once (issue 13).
//!
//! * **Where**: `--feature-cache DIR`, else `$XDG_CACHE_HOME/pepper-train/features`,
//!   else `$HOME/.cache/pepper-train/features`; `--no-feature-cache` turns it
//!   off. Never inside the input dataset (such a directory is refused).
//! * **Key**: a 128-bit hash (XXH3-128, which runs at memory speed; the
//!   two CRC-64s of format v1 took a second of CPU on a 0.7 GB dataset) of:
//!   a format tag; the running `pepper-train` executable's
//!   bytes (a rebuilt trainer, whose perception may differ, never reads old
//!   entries); the board profile (camera, segmentation thresholds, registration, as
//!   JSON); and the shots, in order: each label row and, for a dataset
//!   folder, the name, length and content of every file in the shot's
//!   folder (for `sim:SEED`, the seed: the renderer is part of the
//!   executable).
//! * **Entry**: `<key>.csv`, the records in the CSV form of
//!   [`crate::records`] (exact: `{}` of a float parses back to the same
//!   value), written through a temporary file (unique to the writing
//!   process: `.NAME.tmp-PID`) and a rename, so that a reader never sees half an
//!   entry and two processes filling the same entry at once both succeed
//!   (the last rename wins; both wrote the same records). An entry names its
//!   shots by what they are (variety, pepper id, repetition), never by
//!   where the dataset lies: a copied, moved or renamed dataset has the same
//!   key and reads the same entry.
//! * **Invalidation**: any change of the dataset's files, of the shots
//!   chosen, of the board profile or of the executable changes the key, so a
//!   stale entry is never read; entries are never deleted by the program
//!   (delete the directory to reclaim the space).
//! * **Failures**: a cache only saves time, so it never stops a command: a
//!   key that cannot be computed, an entry that cannot be read back or does
//!   not hold exactly the shots asked for (with their labels), and an entry
//!   that cannot be written are each a warning naming the file; the
//!   features are then extracted as without a cache, and a bad entry is
//!   replaced by the fresh one.

use std::collections::HashMap;
use std::io::Read;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use pepper_core::Variety;
use pepper_formats::board::BoardProfile;
use pepper_formats::dataset::{DatasetSpec, ShotLabel, Split, format_labels};
use rayon::prelude::*;

use crate::extract;
use crate::records::{self, PepperFeatures};

/// Bumped when the entry format, the key's inputs or its hash change (v2:
/// XXH3-128 instead of two CRC-64s; v3: the `visible_fraction` column; v4:
/// the `reveal_i` columns).
const FORMAT_TAG: &[u8] = b"pepper-train feature cache v4\n";

/// XXH3-128 over the key's fields.
struct Hasher(xxhash_rust::xxh3::Xxh3Default);

impl Hasher {
    fn new() -> Self {
        Self(xxhash_rust::xxh3::Xxh3Default::new())
    }
    fn update(&mut self, bytes: &[u8]) {
        self.0.update(bytes);
    }
    /// A length-prefixed field, so that fields cannot run into each other.
    fn field(&mut self, bytes: &[u8]) {
        self.update(&(bytes.len() as u64).to_le_bytes());
        self.update(bytes);
    }
    fn finish(self) -> u128 {
        self.0.digest128()
    }
}

/// Where the cache lives, from the flags and the environment; `None`: off.
pub fn directory(flag: Option<&Path>, disabled: bool) -> Option<PathBuf> {
    if disabled {
        return None;
    }
    if let Some(d) = flag {
        return Some(d.to_path_buf());
    }
    let base = std::env::var_os("XDG_CACHE_HOME")
        .filter(|v| !v.is_empty())
        .map(PathBuf::from)
        .or_else(|| {
            std::env::var_os("HOME")
                .filter(|v| !v.is_empty())
                .map(|h| PathBuf::from(h).join(".cache"))
        })?;
    Some(base.join("pepper-train").join("features"))
}

/// Hashes a file's name, length and content.
fn hash_file(h: &mut Hasher, path: &Path, name: &str) -> Result<()> {
    let mut f = std::fs::File::open(path).with_context(|| format!("opening {}", path.display()))?;
    h.field(name.as_bytes());
    let len = f
        .metadata()
        .with_context(|| format!("reading {}", path.display()))?
        .len();
    h.update(&len.to_le_bytes());
    let mut buf = vec![0u8; 1 << 20];
    let mut seen = 0u64;
    loop {
        let n = f
            .read(&mut buf)
            .with_context(|| format!("reading {}", path.display()))?;
        if n == 0 {
            break;
        }
        h.update(&buf[..n]);
        seen += n as u64;
    }
    if seen != len {
        bail!("{}: changed while being read", path.display());
    }
    Ok(())
}

/// The per-shot part of the key of a dataset folder: every file of the
/// shot's folder, by name.
fn shot_hash(root: &Path, label: &ShotLabel) -> Result<u128> {
    let dir = root.join(label.shot_dir());
    let mut h = Hasher::new();
    h.field(format_labels(std::slice::from_ref(label)).as_bytes());
    let mut names: Vec<(String, PathBuf)> = std::fs::read_dir(&dir)
        .with_context(|| format!("listing {}", dir.display()))?
        .map(|e| {
            let e = e.with_context(|| format!("listing {}", dir.display()))?;
            Ok((e.file_name().to_string_lossy().into_owned(), e.path()))
        })
        .collect::<Result<_>>()?;
    names.sort();
    for (name, path) in &names {
        if path.is_file() {
            hash_file(&mut h, path, name)?;
        }
    }
    Ok(h.finish())
}

/// The cache key of the features of `labels` (in this order) of the dataset
/// `spec` under `board`.
pub fn key(spec: &DatasetSpec, labels: &[ShotLabel], board: &BoardProfile) -> Result<u128> {
    let mut h = Hasher::new();
    h.update(FORMAT_TAG);
    let exe = std::env::current_exe().context("locating the pepper-train executable")?;
    hash_file(&mut h, &exe, "executable")?;
    h.field(serde_json::to_string(board)?.as_bytes());
    match spec {
        DatasetSpec::Sim { seed, scene } => {
            h.field(scene.spec_prefix().as_bytes());
            h.update(&seed.to_le_bytes());
            h.field(format_labels(labels).as_bytes());
        }
        DatasetSpec::Folder(root) => {
            h.field(b"folder");
            let shots: Vec<u128> = labels
                .par_iter()
                .map(|l| shot_hash(root, l))
                .collect::<Result<_>>()?;
            for s in shots {
                h.update(&s.to_le_bytes());
            }
        }
    }
    Ok(h.finish())
}

/// The entry file of `key` in `dir`.
pub fn entry(dir: &Path, key: u128) -> PathBuf {
    dir.join(format!("{key:032x}.csv"))
}

/// Reads the entry `path` and returns its records in the order of `labels`.
/// An error (naming the file and what does not fit) if the entry cannot be
/// read or does not hold exactly those shots, each with its label's class,
/// maturity and split; the caller then extracts afresh and replaces it.
pub fn read(path: &Path, labels: &[ShotLabel]) -> Result<Vec<PepperFeatures>> {
    let recs = records::read_csv_file(path)?;
    let held = recs.len();
    let mut by_key: HashMap<(Variety, u32, Option<u8>), PepperFeatures> = recs
        .into_iter()
        .map(|r| ((r.variety, r.pepper_id, r.repetition), r))
        .collect();
    let mut out = Vec::with_capacity(labels.len());
    for l in labels {
        let rep = extract::record_repetition(l);
        let Some(r) = by_key.remove(&(l.variety, l.pepper_id, rep)) else {
            bail!(
                "{}: the cache entry holds {held} shots but not {} pepper {}{}",
                path.display(),
                l.variety.name(),
                l.pepper_id,
                rep.map(|r| format!(" repetition {r}")).unwrap_or_default()
            );
        };
        if (r.class, r.mature, r.validation) != (l.class, l.mature, l.split == Split::Validation) {
            bail!(
                "{}: the cache entry's {} pepper {} differs from its label (class, maturity or split)",
                path.display(),
                l.variety.name(),
                l.pepper_id
            );
        }
        out.push(r);
    }
    if !by_key.is_empty() {
        bail!(
            "{}: the cache entry holds {held} shots, {} asked for",
            path.display(),
            labels.len()
        );
    }
    Ok(out)
}

/// Writes the entry `path` (creating the directory), through a temporary
/// file and a rename.
pub fn write(path: &Path, recs: &[PepperFeatures]) -> Result<()> {
    if let Some(d) = path.parent() {
        std::fs::create_dir_all(d).with_context(|| format!("creating {}", d.display()))?;
    }
    records::write_csv_file(path, recs)
}
