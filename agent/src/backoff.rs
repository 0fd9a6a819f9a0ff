//! Retrying with backoff: opening a link that is not there yet, and
//! reopening one that went away.

use std::time::Duration;

use tokio::sync::watch;
use tokio::time::sleep;

use crate::link::endpoint::Endpoint;
use crate::link::{LinkError, Reconnect};

/// Delays between attempts: doubling from `initial` up to `max`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Backoff {
    /// First delay.
    pub initial: Duration,
    /// Longest delay.
    pub max: Duration,
}

impl Default for Backoff {
    /// 50 ms doubling to 1 s.
    fn default() -> Self {
        Backoff {
            initial: Duration::from_millis(50),
            max: Duration::from_secs(1),
        }
    }
}

/// Calls `attempt` until it succeeds, waiting between tries with `backoff`
/// and reporting each failure (with its number, from 1) to `failed`. Returns
/// `None` if `shutdown` turns true first.
pub async fn retry<T>(
    backoff: Backoff,
    shutdown: &mut watch::Receiver<bool>,
    mut attempt: impl FnMut() -> Result<T, LinkError>,
    mut failed: impl FnMut(u32, &LinkError),
) -> Option<T> {
    let mut delay = backoff.initial;
    let mut tries = 0u32;
    loop {
        if *shutdown.borrow() {
            return None;
        }
        match attempt() {
            Ok(t) => return Some(t),
            Err(e) => {
                tries = tries.saturating_add(1);
                failed(tries, &e);
            }
        }
        tokio::select! {
            _ = sleep(delay) => {}
            _ = shutdown.changed() => {}
        }
        delay = (delay * 2).min(backoff.max);
    }
}

/// Calls `open` until it succeeds (the arm controller, the emulated arm's
/// pty or a CAN interface may come up after the agent), warning on the first
/// failure and then ever more rarely. `None` if `shutdown` turns true first.
pub async fn open_with_backoff<T>(
    backoff: Backoff,
    shutdown: &mut watch::Receiver<bool>,
    open: impl FnMut() -> Result<T, LinkError>,
) -> Option<T> {
    retry(backoff, shutdown, open, |tries, e| {
        if tries == 1 || tries.is_power_of_two() {
            tracing::warn!("{e} (retrying every {:?} at most)", backoff.max);
        }
    })
    .await
}

/// Reopens the endpoint's link with backoff after a link error, and tells
/// the endpoint (pending requests fail with `LinkReset`: never replayed).
/// Returns `false` if `shutdown` turned true first.
pub async fn reopen_endpoint<L: Reconnect>(
    endpoint: &mut Endpoint<L>,
    backoff: Backoff,
    shutdown: &mut watch::Receiver<bool>,
) -> bool {
    let reopened = retry(
        backoff,
        shutdown,
        || endpoint.link_mut().reconnect(),
        |_, e| tracing::debug!("reopen failed: {e}"),
    )
    .await;
    if reopened.is_none() {
        return false;
    }
    tracing::warn!(link = endpoint.link().name(), "link reopened");
    endpoint.reconnected();
    true
}

#[cfg(test)]
mod tests {
    use super::*;

    #[tokio::test(start_paused = true)]
    async fn retries_with_doubling_delays_until_success_or_shutdown() {
        let (tx, mut rx) = watch::channel(false);
        let backoff = Backoff {
            initial: Duration::from_millis(10),
            max: Duration::from_millis(40),
        };
        let t0 = tokio::time::Instant::now();
        let mut calls = 0;
        let mut failures = Vec::new();
        let got = retry(
            backoff,
            &mut rx,
            || {
                calls += 1;
                if calls < 5 {
                    Err(LinkError::Open {
                        link: "x".into(),
                        detail: "absent".into(),
                    })
                } else {
                    Ok(calls)
                }
            },
            |n, _| failures.push(n),
        )
        .await;
        assert_eq!(got, Some(5));
        assert_eq!(failures, [1, 2, 3, 4]);
        // 10 + 20 + 40 + 40 ms of waiting.
        assert_eq!(t0.elapsed(), Duration::from_millis(110));
        tx.send(true).unwrap();
        let never = retry(
            backoff,
            &mut rx,
            || -> Result<(), LinkError> { unreachable!("shut down before the first try") },
            |_, _| {},
        )
        .await;
        assert_eq!(never, None);
    }
}
