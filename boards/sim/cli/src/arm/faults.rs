//! Fault injection of the emulated arm: `--fault KIND[=RATE]`, seeded by
//! `--fault-seed`.
//!
//! Wire faults act on every outgoing frame (byte level, [`FaultyIo`]):
//! `drop` (also loses incoming messages at the same rate), `corrupt` (flips a
//! bit), `duplicate` (sends the frame twice), `garbage` (random bytes before
//! the frame). Move faults act per `MoveTo`: `delay` (Arrived comes
//! `--delay-s` after the move, past the agent's arrival timeout), `no-arrival`
//! (never answered). Session faults act per pepper, at a random moment while
//! it is being classified: `reboot` (a new boot nonce, everything forgotten),
//! `disconnect` (the port is closed and reopened).

use std::collections::BTreeMap;
use std::pin::Pin;
use std::sync::{Arc, Mutex};
use std::task::{Context, Poll};

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tokio::io::{AsyncRead, AsyncWrite, ReadBuf};

/// A kind of fault.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum FaultKind {
    /// Lose frames (outgoing at byte level, incoming as messages).
    Drop,
    /// Flip one bit of a frame.
    Corrupt,
    /// Send a frame twice.
    Duplicate,
    /// Random bytes between frames.
    Garbage,
    /// Arrive later than the agent waits.
    Delay,
    /// Never answer a move.
    NoArrival,
    /// Reboot mid-pepper (new nonce).
    Reboot,
    /// Close and reopen the port mid-pepper.
    Disconnect,
}

impl FaultKind {
    /// Every kind, in CLI order.
    pub const ALL: [FaultKind; 8] = [
        FaultKind::Drop,
        FaultKind::Corrupt,
        FaultKind::Duplicate,
        FaultKind::Garbage,
        FaultKind::Delay,
        FaultKind::NoArrival,
        FaultKind::Reboot,
        FaultKind::Disconnect,
    ];

    /// The CLI name.
    pub fn name(self) -> &'static str {
        match self {
            FaultKind::Drop => "drop",
            FaultKind::Corrupt => "corrupt",
            FaultKind::Duplicate => "duplicate",
            FaultKind::Garbage => "garbage",
            FaultKind::Delay => "delay",
            FaultKind::NoArrival => "no-arrival",
            FaultKind::Reboot => "reboot",
            FaultKind::Disconnect => "disconnect",
        }
    }

    /// The rate used when `--fault KIND` gives none.
    pub fn default_rate(self) -> f64 {
        match self {
            FaultKind::Drop | FaultKind::Corrupt | FaultKind::Duplicate | FaultKind::Garbage => 0.1,
            _ => 0.5,
        }
    }
}

/// One `--fault KIND[=RATE]` argument.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FaultSpec {
    /// The kind.
    pub kind: FaultKind,
    /// Probability per frame, move or pepper, 0..=1.
    pub rate: f64,
}

impl std::str::FromStr for FaultSpec {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let (name, rate) = match s.split_once('=') {
            Some((n, r)) => (n, Some(r)),
            None => (s, None),
        };
        let kind = FaultKind::ALL
            .into_iter()
            .find(|k| k.name() == name)
            .ok_or_else(|| {
                let names: Vec<_> = FaultKind::ALL.iter().map(|k| k.name()).collect();
                format!(
                    "unknown fault `{name}`; expected one of {}",
                    names.join(", ")
                )
            })?;
        let rate = match rate {
            None => kind.default_rate(),
            Some(r) => r
                .parse::<f64>()
                .ok()
                .filter(|r| (0.0..=1.0).contains(r))
                .ok_or_else(|| format!("fault `{name}`: rate `{r}` is not a number in 0..=1"))?,
        };
        Ok(FaultSpec { kind, rate })
    }
}

/// The seeded dice and the counts of injected faults, shared by the wire
/// wrapper and the arm.
#[derive(Debug)]
pub struct FaultPlan {
    rates: BTreeMap<FaultKind, f64>,
    rng: ChaCha8Rng,
    injected: BTreeMap<FaultKind, u64>,
}

/// A [`FaultPlan`] shared between the wire and the arm.
pub type SharedPlan = Arc<Mutex<FaultPlan>>;

impl FaultPlan {
    /// A plan for these faults (a kind given twice keeps the last rate).
    pub fn new(specs: &[FaultSpec], seed: u64) -> Self {
        FaultPlan {
            rates: specs.iter().map(|s| (s.kind, s.rate)).collect(),
            rng: ChaCha8Rng::seed_from_u64(seed),
            injected: BTreeMap::new(),
        }
    }

    /// Shared.
    pub fn shared(self) -> SharedPlan {
        Arc::new(Mutex::new(self))
    }

    /// Whether `kind` is configured at all.
    pub fn has(&self, kind: FaultKind) -> bool {
        self.rates.get(&kind).is_some_and(|&r| r > 0.0)
    }

    /// Rolls the dice for `kind`; counts it when it fires.
    pub fn roll(&mut self, kind: FaultKind) -> bool {
        let rate = self.rates.get(&kind).copied().unwrap_or(0.0);
        let fire = rate > 0.0 && self.rng.random_bool(rate.min(1.0));
        if fire {
            *self.injected.entry(kind).or_default() += 1;
        }
        fire
    }

    /// A uniform number in `0..n` (n > 0).
    pub fn below(&mut self, n: u64) -> u64 {
        self.rng.random_range(0..n.max(1))
    }

    /// Faults injected so far, by kind name.
    pub fn injected(&self) -> BTreeMap<&'static str, u64> {
        self.injected.iter().map(|(k, &n)| (k.name(), n)).collect()
    }

    /// The bytes to put on the wire for one outgoing frame.
    pub fn mangle(&mut self, frame: &[u8], out: &mut Vec<u8>) {
        if self.roll(FaultKind::Drop) {
            return;
        }
        if self.roll(FaultKind::Garbage) {
            let n = 1 + self.below(24) as usize;
            for _ in 0..n {
                out.push(self.rng.random());
            }
        }
        let start = out.len();
        out.extend_from_slice(frame);
        if !frame.is_empty() && self.roll(FaultKind::Corrupt) {
            let i = start + self.below(frame.len() as u64) as usize;
            out[i] ^= 1 << self.below(8);
        }
        if self.roll(FaultKind::Duplicate) {
            out.extend_from_slice(frame);
        }
    }
}

/// A byte stream whose outgoing frames pass through a [`FaultPlan`]: bytes
/// written are collected until `flush` (the links write one frame, then
/// flush) and then mangled as one frame.
pub struct FaultyIo<S> {
    inner: S,
    plan: SharedPlan,
    frame: Vec<u8>,
    out: Vec<u8>,
    sent: usize,
}

impl<S> FaultyIo<S> {
    /// Wraps `inner`.
    pub fn new(inner: S, plan: SharedPlan) -> Self {
        FaultyIo {
            inner,
            plan,
            frame: Vec::new(),
            out: Vec::new(),
            sent: 0,
        }
    }
}

impl<S: AsyncRead + Unpin> AsyncRead for FaultyIo<S> {
    fn poll_read(
        self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &mut ReadBuf<'_>,
    ) -> Poll<std::io::Result<()>> {
        Pin::new(&mut self.get_mut().inner).poll_read(cx, buf)
    }
}

impl<S: AsyncWrite + Unpin> AsyncWrite for FaultyIo<S> {
    fn poll_write(
        self: Pin<&mut Self>,
        _cx: &mut Context<'_>,
        buf: &[u8],
    ) -> Poll<std::io::Result<usize>> {
        self.get_mut().frame.extend_from_slice(buf);
        Poll::Ready(Ok(buf.len()))
    }

    fn poll_flush(self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<std::io::Result<()>> {
        let this = self.get_mut();
        if this.sent == this.out.len() && !this.frame.is_empty() {
            this.out.clear();
            this.sent = 0;
            let frame = std::mem::take(&mut this.frame);
            match this.plan.lock() {
                Ok(mut plan) => plan.mangle(&frame, &mut this.out),
                Err(_) => this.out.extend_from_slice(&frame),
            }
        }
        while this.sent < this.out.len() {
            match Pin::new(&mut this.inner).poll_write(cx, &this.out[this.sent..]) {
                Poll::Ready(Ok(0)) => {
                    return Poll::Ready(Err(std::io::ErrorKind::WriteZero.into()));
                }
                Poll::Ready(Ok(n)) => this.sent += n,
                Poll::Ready(Err(e)) => return Poll::Ready(Err(e)),
                Poll::Pending => return Poll::Pending,
            }
        }
        Pin::new(&mut this.inner).poll_flush(cx)
    }

    fn poll_shutdown(self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<std::io::Result<()>> {
        Pin::new(&mut self.get_mut().inner).poll_shutdown(cx)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn specs_parse_with_and_without_rates() {
        let s: FaultSpec = "drop=0.25".parse().unwrap();
        assert_eq!((s.kind, s.rate), (FaultKind::Drop, 0.25));
        let s: FaultSpec = "no-arrival".parse().unwrap();
        assert_eq!((s.kind, s.rate), (FaultKind::NoArrival, 0.5));
        assert!("drop=2".parse::<FaultSpec>().unwrap_err().contains("0..=1"));
        assert!(
            "melt"
                .parse::<FaultSpec>()
                .unwrap_err()
                .contains("unknown fault")
        );
    }

    #[test]
    fn mangling_follows_the_dice() {
        let frame = [1u8, 2, 3, 0];
        let mut out = Vec::new();
        FaultPlan::new(&[], 1).mangle(&frame, &mut out);
        assert_eq!(out, frame);
        let mut p = FaultPlan::new(
            &[FaultSpec {
                kind: FaultKind::Drop,
                rate: 1.0,
            }],
            1,
        );
        out.clear();
        p.mangle(&frame, &mut out);
        assert!(out.is_empty());
        assert_eq!(p.injected()["drop"], 1);
        let mut p = FaultPlan::new(
            &[FaultSpec {
                kind: FaultKind::Duplicate,
                rate: 1.0,
            }],
            1,
        );
        out.clear();
        p.mangle(&frame, &mut out);
        assert_eq!(out, [1, 2, 3, 0, 1, 2, 3, 0]);
        let mut p = FaultPlan::new(
            &[FaultSpec {
                kind: FaultKind::Corrupt,
                rate: 1.0,
            }],
            3,
        );
        out.clear();
        p.mangle(&frame, &mut out);
        let flipped: u32 = out
            .iter()
            .zip(&frame)
            .map(|(a, b)| (a ^ b).count_ones())
            .sum();
        assert_eq!(flipped, 1);
    }

    #[tokio::test]
    async fn faulty_io_mangles_whole_frames_at_flush() {
        use tokio::io::{AsyncReadExt, AsyncWriteExt};
        let (a, mut b) = tokio::io::duplex(256);
        let plan = FaultPlan::new(
            &[FaultSpec {
                kind: FaultKind::Duplicate,
                rate: 1.0,
            }],
            1,
        )
        .shared();
        let mut io = FaultyIo::new(a, plan);
        io.write_all(&[7, 8]).await.unwrap();
        io.write_all(&[0]).await.unwrap();
        io.flush().await.unwrap();
        let mut got = [0u8; 6];
        b.read_exact(&mut got).await.unwrap();
        assert_eq!(got, [7, 8, 0, 7, 8, 0]);
    }
}
