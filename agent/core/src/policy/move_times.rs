//! Move times the arm reports: per viewpoint, a running estimate of how long
//! adding that view takes, with the board profile's `t_av` as its prior, and
//! the time both rules price it at ([`MoveTimes::priced`], which goes where
//! the board's times went: [`super::PaperRule::move_times`], read by the
//! paper's eq. 1 and by the learned policy's savings alike).
//!
//! The estimate of viewpoint `j` (board time `b`) after its `k`-th move:
//!
//! 1. the move's time `x` is clipped to `[m / r, m * r]` around the current
//!    estimate `m` ([`MoveTimeSettings::outlier_ratio`] `r`), so one stalled
//!    or mis-timed move moves the estimate by a bounded step;
//! 2. `m += (x - m) / (n0 + min(k, W))`, with `n0` pseudo-moves at `b`
//!    ([`MoveTimeSettings::prior_weight`]) and a memory of `W` moves
//!    ([`MoveTimeSettings::window`]). For `k <= W` (and no clipping) this is
//!    exactly the shrinkage mean `(n0 * b + x_1 + ... + x_k) / (n0 + k)`;
//!    from then on an exponentially weighted mean with weight `1 / (n0 + W)`,
//!    so an arm that changes speed is followed at a constant rate;
//! 3. `m` is held within `[min_ratio * b, max_ratio * b]` and within
//!    `0..=`[`MAX_MOVE_TIME_S`].
//!
//! What is priced is `b` itself while `|m - b| <= dead_band * b`, else `m`
//! ([`MoveTimeSettings::dead_band`]): a measured move includes the link's
//! latency and the controller's reply, so an arm whose moves take the board's
//! times is priced at exactly the board's times and decides as before; only a
//! clear difference changes a price. Everything is `no_std` and
//! allocation-free; the agent keeps one [`MoveTimes`] per session
//! (`docs/runtime.md`, "Move times the arm reports").

use crate::viewpoint::CANDIDATES;
use serde::{Deserialize, Serialize};

/// The longest move time a board profile may give, s (the estimate never
/// exceeds it either).
pub const MAX_MOVE_TIME_S: f64 = 600.0;

/// How the estimate follows the moves (the board profile's `[moves]`
/// section; the ranges are `pepper_formats::ranges`'s `MOVES_*`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MoveTimeSettings {
    /// Price the estimates (`true`) or always the board's times (`false`;
    /// the estimates are still kept and logged).
    pub estimate: bool,
    /// `n0`: how many moves at the board's time the prior is worth, 0..=1000
    /// (0: the first move replaces the board's time, up to the clipping).
    pub prior_weight: f64,
    /// `W`: the moves the estimate remembers, 1..=100000; after `W` moves of
    /// a viewpoint each new one has weight `1 / (n0 + W)`.
    pub window: u32,
    /// `r`: a move counts as at most `r` times, and at least `1 / r` times,
    /// the current estimate, 1..=100 (1: moves never change the estimate).
    pub outlier_ratio: f64,
    /// The board's time is priced while the estimate lies within this
    /// fraction of it, 0..=1.
    pub dead_band: f64,
    /// The estimate is at least this fraction of the board's time, 0..=1.
    pub min_ratio: f64,
    /// The estimate is at most this multiple of the board's time, 1..=100.
    pub max_ratio: f64,
}

impl Default for MoveTimeSettings {
    /// On; a prior worth 4 moves, a memory of 20, moves clipped to
    /// `[0.5 m, 2 m]`, a dead band of 25 %, bounds `[0.25 b, 4 b]`.
    fn default() -> Self {
        MoveTimeSettings {
            estimate: true,
            prior_weight: 4.0,
            window: 20,
            outlier_ratio: 2.0,
            dead_band: 0.25,
            min_ratio: 0.25,
            max_ratio: 4.0,
        }
    }
}

/// The running estimates of viewpoints 1..=5 (index `id - 1`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MoveTimes {
    settings: MoveTimeSettings,
    board: [f64; CANDIDATES],
    estimate: [f64; CANDIDATES],
    moves: [u32; CANDIDATES],
}

impl MoveTimes {
    /// Estimates that start at the board's times `board` (s, viewpoints
    /// 1..=5), following `settings`.
    pub fn new(board: [f64; CANDIDATES], settings: MoveTimeSettings) -> Self {
        MoveTimes {
            settings,
            board,
            estimate: board,
            moves: [0; CANDIDATES],
        }
    }

    /// The settings.
    pub fn settings(&self) -> &MoveTimeSettings {
        &self.settings
    }

    /// The board's times, s.
    pub fn board(&self) -> [f64; CANDIDATES] {
        self.board
    }

    /// The current estimates, s.
    pub fn estimate(&self) -> [f64; CANDIDATES] {
        self.estimate
    }

    /// How many moves each estimate rests on.
    pub fn moves(&self) -> [u32; CANDIDATES] {
        self.moves
    }

    /// The time of one move to `viewpoint` (1..=5), `seconds` on the arm's
    /// clock. Returns the new estimate, or `None` when the move says
    /// nothing: a viewpoint that is not a candidate, or a time that is
    /// negative or not finite.
    pub fn observe(&mut self, viewpoint: u8, seconds: f64) -> Option<f64> {
        let i = usize::from(viewpoint).checked_sub(1)?;
        if i >= CANDIDATES || !(seconds.is_finite() && seconds >= 0.0) {
            return None;
        }
        let s = &self.settings;
        let m = self.estimate[i];
        let r = s.outlier_ratio.max(1.0);
        let x = seconds.clamp(m / r, m * r);
        self.moves[i] = self.moves[i].saturating_add(1);
        let k = f64::from(self.moves[i].min(s.window.max(1)));
        let m = m + (x - m) / (s.prior_weight.max(0.0) + k);
        let b = self.board[i];
        let lo = (s.min_ratio * b).max(0.0);
        let hi = (s.max_ratio * b).min(MAX_MOVE_TIME_S).max(lo);
        self.estimate[i] = m.clamp(lo, hi);
        Some(self.estimate[i])
    }

    /// The times to price, s: per viewpoint the board's while the estimate
    /// lies within the dead band of it (or estimating is off), else the
    /// estimate.
    pub fn priced(&self) -> [f64; CANDIDATES] {
        let s = &self.settings;
        core::array::from_fn(|i| {
            let (b, m) = (self.board[i], self.estimate[i]);
            if !s.estimate || (m - b).abs() <= s.dead_band * b {
                b
            } else {
                m
            }
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const BOARD: [f64; CANDIDATES] = [8.0, 10.0, 8.0, 10.0, 200.0];

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() < 1e-12
    }

    #[test]
    fn the_estimate_is_the_shrinkage_mean_and_the_dead_band_keeps_the_board() {
        let mut t = MoveTimes::new(BOARD, MoveTimeSettings::default());
        assert_eq!(t.priced(), BOARD);
        // A 2x slower arm at viewpoint 1 (board 8 s, n0 = 4): (4*8 + 16) / 5 =
        // 9.6, inside the 25 % band (8 +- 2): still priced at 8 s.
        assert!(close(t.observe(1, 16.0).unwrap(), 9.6));
        assert_eq!(t.priced()[0], 8.0);
        // (4*8 + 16 + 16) / 6 = 10.667: out of the band, priced at the estimate.
        assert!(close(t.observe(1, 16.0).unwrap(), 64.0 / 6.0));
        assert!(close(t.priced()[0], 64.0 / 6.0));
        // (32 + 48) / 7 = 11.429; the other viewpoints are untouched.
        assert!(close(t.observe(1, 16.0).unwrap(), 80.0 / 7.0));
        assert_eq!(t.moves(), [3, 0, 0, 0, 0]);
        assert_eq!(&t.priced()[1..], &BOARD[1..]);
        assert_eq!(t.estimate()[1..], BOARD[1..]);
    }

    #[test]
    fn moves_that_match_the_board_plus_latency_price_the_board() {
        // Latency of 0.3..0.6 s on every move: the estimate drifts up by
        // less than the band, and the priced times stay the board's.
        let mut t = MoveTimes::new(BOARD, MoveTimeSettings::default());
        for k in 0..200 {
            let latency = 0.3 + 0.3 * f64::from(k % 4) / 3.0;
            for j in 1..=5u8 {
                t.observe(j, BOARD[usize::from(j) - 1] + latency).unwrap();
            }
        }
        assert_eq!(t.priced(), BOARD);
        // The EWMA of the latency: between 0.3 and 0.6 s above the board.
        for (m, b) in t.estimate().iter().zip(BOARD) {
            assert!(*m > b + 0.3 && *m < b + 0.6, "{m} vs {b}");
        }
        assert_eq!(t.moves(), [200; 5]);
    }

    #[test]
    fn one_outlier_is_clipped_and_does_not_change_the_price() {
        let mut t = MoveTimes::new(BOARD, MoveTimeSettings::default());
        // A 10x stall counts as 2x the estimate: (4*8 + 16) / 5 = 9.6.
        assert!(close(t.observe(3, 80.0).unwrap(), 9.6));
        assert_eq!(t.priced(), BOARD);
        // A move at the board's time pulls it back: 9.6 + (8 - 9.6) / 6.
        assert!(close(t.observe(3, 8.0).unwrap(), 9.6 - 1.6 / 6.0));
        // A move that reports no time (0 s) counts as half the estimate.
        let mut t = MoveTimes::new(BOARD, MoveTimeSettings::default());
        assert!(close(t.observe(2, 0.0).unwrap(), 10.0 - 5.0 / 5.0));
        assert_eq!(t.priced(), BOARD);
    }

    #[test]
    fn after_the_window_the_weight_stays_constant() {
        let s = MoveTimeSettings {
            prior_weight: 1.0,
            window: 2,
            ..MoveTimeSettings::default()
        };
        let mut t = MoveTimes::new(BOARD, s);
        // Viewpoint 2 (board 10 s), moves of 20 s: 10 + 10/2 = 15, then
        // 15 + 5/3 = 16.667, then (window reached) 16.667 + 3.333/3 = 17.778.
        assert!(close(t.observe(2, 20.0).unwrap(), 15.0));
        assert!(close(t.observe(2, 20.0).unwrap(), 50.0 / 3.0));
        assert!(close(t.observe(2, 20.0).unwrap(), 50.0 / 3.0 + 10.0 / 9.0));
    }

    #[test]
    fn the_estimate_stays_within_its_bounds() {
        let s = MoveTimeSettings {
            prior_weight: 0.0,
            window: 1,
            ..MoveTimeSettings::default()
        };
        // No prior, a memory of one move: a move replaces the estimate,
        // clipped to [m/2, 2m].
        let mut t = MoveTimes::new(BOARD, s);
        assert!(close(t.observe(1, 1000.0).unwrap(), 16.0));
        assert!(close(t.observe(1, 1000.0).unwrap(), 32.0));
        // 64 is clipped by max_ratio: 4 * 8 = 32 s.
        assert!(close(t.observe(1, 1000.0).unwrap(), 32.0));
        assert!(close(t.priced()[0], 32.0));
        for want in [16.0, 8.0, 4.0, 2.0, 2.0] {
            assert!(close(t.observe(1, 0.01).unwrap(), want));
        }
        // Viewpoint 5 (board 200 s): 4 * 200 is above the 600 s any move
        // time may be.
        for _ in 0..4 {
            t.observe(5, 1e6).unwrap();
        }
        assert_eq!(t.estimate()[4], MAX_MOVE_TIME_S);
        // A viewpoint the board gives no time stays free.
        let mut t = MoveTimes::new([0.0, 1.0, 1.0, 1.0, 1.0], s);
        assert_eq!(t.observe(1, 5.0), Some(0.0));
        assert_eq!(t.priced()[0], 0.0);
    }

    #[test]
    fn moves_that_say_nothing_are_ignored() {
        let mut t = MoveTimes::new(BOARD, MoveTimeSettings::default());
        for (j, s) in [
            (0, 5.0),
            (6, 5.0),
            (1, -1.0),
            (1, f64::NAN),
            (1, f64::INFINITY),
        ] {
            assert_eq!(t.observe(j, s), None, "{j} {s}");
        }
        assert_eq!(t.moves(), [0; 5]);
        assert_eq!(t.estimate(), BOARD);
    }

    #[test]
    fn estimating_off_prices_the_board_but_keeps_the_estimate() {
        let s = MoveTimeSettings {
            estimate: false,
            ..MoveTimeSettings::default()
        };
        let mut t = MoveTimes::new(BOARD, s);
        for _ in 0..10 {
            t.observe(4, 40.0);
        }
        assert!(t.estimate()[3] > 15.0);
        assert_eq!(t.priced(), BOARD);
    }
}
