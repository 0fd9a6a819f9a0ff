//! The emulated arm's report: JSON lines, one `pepper` line per pepper (its
//! truth, the target named, the verdict received, retries and faults) and a final `summary`
//! line (every move request with how often it was executed, the faults
//! injected). `pepper-agent demo` and the bench tests read it.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::Write;
use std::path::Path;

use anyhow::{Context, Result};
use pepper_core::protocol::Verdict;
use pepper_formats::dataset::ShotLabel;
use serde::{Deserialize, Serialize};

use super::target::NamedTarget;

/// How a pepper ended for the controller.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PepperOutcome {
    /// A verdict arrived.
    Verdict,
    /// The agent answered with an error.
    Error,
    /// The agent recorded the pepper's views (`pepper-agent record`).
    Recorded,
    /// No answer after every attempt.
    Lost,
}

/// A verdict as received.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ReceivedVerdict {
    /// The Classify's sequence number.
    pub seq: u32,
    /// Mature.
    pub mature: bool,
    /// Certainty.
    pub certainty: f32,
    /// Viewpoints used.
    pub viewpoints: Vec<u8>,
    /// Expected gain of the extra view, EUR.
    pub expected_gain_eur: f32,
    /// Cost of the extra view, EUR.
    pub cost_eur: f32,
    /// A decided move did not complete.
    pub degraded: bool,
}

impl From<Verdict> for ReceivedVerdict {
    fn from(v: Verdict) -> Self {
        ReceivedVerdict {
            seq: v.seq,
            mature: v.mature,
            certainty: v.certainty,
            viewpoints: v.viewpoints.to_vec(),
            expected_gain_eur: v.expected_gain_eur,
            cost_eur: v.cost_eur,
            degraded: v.degraded,
        }
    }
}

/// One pepper.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PepperRecord {
    /// Line type, `pepper`.
    #[serde(rename = "type")]
    pub kind: String,
    /// The pepper.
    pub pepper_id: u32,
    /// Its variety.
    pub variety: String,
    /// Its maturity class (paper Table 1).
    pub class: u8,
    /// The truth.
    pub mature: bool,
    /// The target named in its `Classify` (none with `--no-target`).
    pub target: Option<NamedTarget>,
    /// How it ended.
    pub outcome: PepperOutcome,
    /// The verdict.
    pub verdict: Option<ReceivedVerdict>,
    /// The agent's error, if it answered with one.
    pub error: Option<String>,
    /// Classify requests sent for it (1 without faults).
    pub attempts: u32,
    /// Why earlier attempts failed.
    pub retries: Vec<String>,
    /// Moves executed for it.
    pub moves: u32,
    /// Session faults injected during it.
    pub faults: Vec<String>,
}

impl PepperRecord {
    /// A record for a shot, not yet answered.
    pub fn new(shot: &ShotLabel) -> Self {
        PepperRecord {
            kind: "pepper".into(),
            pepper_id: shot.pepper_id,
            variety: shot.variety.to_string(),
            class: shot.class,
            mature: shot.mature,
            target: None,
            outcome: PepperOutcome::Lost,
            verdict: None,
            error: None,
            attempts: 0,
            retries: Vec::new(),
            moves: 0,
            faults: Vec::new(),
        }
    }
}

/// One move request of the agent.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MoveRecord {
    /// The agent's boot nonce (16 hex digits).
    pub agent_nonce: String,
    /// The request's number.
    pub seq: u32,
    /// For which pepper.
    pub pepper_id: u32,
    /// Where to.
    pub viewpoint: u8,
    /// How often the arm executed (started) it: must be 1.
    pub executions: u32,
    /// What became of it.
    pub outcome: String,
}

/// The last line.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    /// Peppers reported.
    pub peppers: u32,
    /// Every move request received.
    pub moves: Vec<MoveRecord>,
    /// Faults injected, by kind.
    pub faults: BTreeMap<String, u64>,
    /// Reboots performed.
    pub reboots: u32,
    /// Disconnects performed.
    pub disconnects: u32,
    /// The arm's resends.
    pub resends: u64,
    /// Duplicate requests the arm received (acknowledged, not executed).
    pub duplicates: u64,
}

#[derive(Serialize)]
struct SummaryLine<'a> {
    #[serde(rename = "type")]
    kind: &'static str,
    #[serde(flatten)]
    summary: &'a Summary,
}

/// The report writer (a no-op without a file).
pub struct Report {
    file: Option<File>,
    peppers: u32,
}

impl Report {
    /// Creates (truncates) the report file.
    pub fn create(path: Option<&Path>) -> Result<Self> {
        let file = match path {
            Some(p) => Some(File::create(p).with_context(|| format!("report {}", p.display()))?),
            None => None,
        };
        Ok(Report { file, peppers: 0 })
    }

    /// Peppers written.
    pub fn peppers(&self) -> u32 {
        self.peppers
    }

    fn line<T: Serialize>(&mut self, value: &T) -> Result<()> {
        if let Some(f) = &mut self.file {
            let mut line = serde_json::to_vec(value)?;
            line.push(b'\n');
            f.write_all(&line)?;
            f.flush()?;
        }
        Ok(())
    }

    /// Appends a pepper line.
    pub fn pepper(&mut self, record: &PepperRecord) -> Result<()> {
        self.peppers += 1;
        self.line(record)
    }

    /// Appends the summary line.
    pub fn summary(&mut self, summary: &Summary) -> Result<()> {
        self.line(&SummaryLine {
            kind: "summary",
            summary,
        })
    }
}

/// A report read back.
#[derive(Debug, Clone, PartialEq)]
pub struct ReadReport {
    /// The pepper lines.
    pub peppers: Vec<PepperRecord>,
    /// The summary line, if the arm finished.
    pub summary: Option<Summary>,
}

/// Reads a report file.
pub fn read(path: &Path) -> Result<ReadReport> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("report {}", path.display()))?;
    let mut out = ReadReport {
        peppers: Vec::new(),
        summary: None,
    };
    for (i, line) in text.lines().enumerate() {
        let v: serde_json::Value = serde_json::from_str(line)
            .with_context(|| format!("{}:{}: not JSON", path.display(), i + 1))?;
        match v.get("type").and_then(|t| t.as_str()) {
            Some("pepper") => out.peppers.push(serde_json::from_value(v)?),
            Some("summary") => out.summary = Some(serde_json::from_value(v)?),
            other => anyhow::bail!("{}:{}: unknown line type {other:?}", path.display(), i + 1),
        }
    }
    Ok(out)
}
