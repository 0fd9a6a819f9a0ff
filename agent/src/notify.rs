//! The systemd service protocol (`sd_notify(3)`), in the few lines it takes:
//! datagrams such as `READY=1` to the socket named by `$NOTIFY_SOCKET` (a
//! path, or `@name` in the abstract namespace). Without `$NOTIFY_SOCKET`
//! (not started by systemd with `Type=notify`) nothing is sent.
//!
//! `pepper-agent run` sends `READY=1` once the board, the model, the camera
//! and the decision log are loaded (before waiting for the link, which may
//! come up later), `WATCHDOG=1` every half `$WATCHDOG_USEC` from a task on the
//! async executor (so a stuck executor stops the pings and systemd restarts
//! the service), and `STOPPING=1` on SIGTERM.

use std::io;
use std::os::unix::net::UnixDatagram;
use std::path::PathBuf;
use std::time::Duration;

/// Shortest watchdog ping interval honoured (a `$WATCHDOG_USEC` below twice
/// this is raised to it).
pub const MIN_PING: Duration = Duration::from_millis(10);

/// Where notifications go.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum NotifySocket {
    /// A socket file.
    Path(PathBuf),
    /// A name in the Linux abstract socket namespace (`@name`).
    Abstract(Vec<u8>),
}

/// A connection to the service manager.
#[derive(Debug)]
pub struct Notifier {
    socket: UnixDatagram,
    target: NotifySocket,
}

impl NotifySocket {
    /// Parses a `$NOTIFY_SOCKET` value; `None` if it is empty.
    pub fn parse(value: &str) -> Option<Self> {
        if let Some(name) = value.strip_prefix('@') {
            Some(NotifySocket::Abstract(name.as_bytes().to_vec()))
        } else if value.is_empty() {
            None
        } else {
            Some(NotifySocket::Path(PathBuf::from(value)))
        }
    }
}

impl Notifier {
    /// A notifier for `$NOTIFY_SOCKET`, `None` if it is unset or empty.
    pub fn from_env() -> io::Result<Option<Self>> {
        match std::env::var("NOTIFY_SOCKET")
            .ok()
            .as_deref()
            .and_then(NotifySocket::parse)
        {
            Some(t) => Ok(Some(Self::new(t)?)),
            None => Ok(None),
        }
    }

    /// A notifier sending to `target`.
    pub fn new(target: NotifySocket) -> io::Result<Self> {
        Ok(Notifier {
            socket: UnixDatagram::unbound()?,
            target,
        })
    }

    /// Sends one notification, e.g. `READY=1`.
    pub fn send(&self, state: &str) -> io::Result<()> {
        let n = match &self.target {
            NotifySocket::Path(p) => self.socket.send_to(state.as_bytes(), p)?,
            NotifySocket::Abstract(name) => {
                #[cfg(target_os = "linux")]
                {
                    use std::os::linux::net::SocketAddrExt;
                    let addr = std::os::unix::net::SocketAddr::from_abstract_name(name)?;
                    self.socket.send_to_addr(state.as_bytes(), &addr)?
                }
                #[cfg(not(target_os = "linux"))]
                {
                    let _ = name;
                    return Err(io::Error::new(
                        io::ErrorKind::Unsupported,
                        "abstract NOTIFY_SOCKET outside Linux",
                    ));
                }
            }
        };
        if n != state.len() {
            return Err(io::Error::new(
                io::ErrorKind::WriteZero,
                "short write to NOTIFY_SOCKET",
            ));
        }
        Ok(())
    }
}

/// The watchdog ping interval for `$WATCHDOG_USEC` and `$WATCHDOG_PID`:
/// half the timeout, if the watchdog is meant for this process.
pub fn watchdog_interval(usec: Option<&str>, pid: Option<&str>, own_pid: u32) -> Option<Duration> {
    let usec: u64 = usec?.trim().parse().ok().filter(|&u| u > 0)?;
    if let Some(pid) = pid
        && pid.trim().parse::<u32>().ok() != Some(own_pid)
    {
        return None;
    }
    Some((Duration::from_micros(usec) / 2).max(MIN_PING))
}

/// Tells systemd (if it started us) that the agent is ready, pings its
/// watchdog from a task on the current tokio runtime, and sends
/// `STOPPING=1` when `shutdown` turns true. A failing socket is logged, never
/// fatal.
pub fn ready(shutdown: &tokio::sync::watch::Receiver<bool>) {
    let notifier = match Notifier::from_env() {
        Ok(Some(n)) => std::sync::Arc::new(n),
        Ok(None) => return,
        Err(e) => {
            tracing::warn!("NOTIFY_SOCKET: {e}");
            return;
        }
    };
    if let Err(e) = notifier.send("READY=1") {
        tracing::warn!("NOTIFY_SOCKET: READY=1: {e}");
    }
    let interval = watchdog_interval(
        std::env::var("WATCHDOG_USEC").ok().as_deref(),
        std::env::var("WATCHDOG_PID").ok().as_deref(),
        std::process::id(),
    );
    if let Some(every) = interval {
        let n = notifier.clone();
        tokio::spawn(async move {
            let mut tick = tokio::time::interval(every);
            loop {
                tick.tick().await;
                if let Err(e) = n.send("WATCHDOG=1") {
                    tracing::warn!("NOTIFY_SOCKET: WATCHDOG=1: {e}");
                }
            }
        });
    }
    let mut shutdown = shutdown.clone();
    tokio::spawn(async move {
        while !*shutdown.borrow_and_update() {
            if shutdown.changed().await.is_err() {
                return;
            }
        }
        if let Err(e) = notifier.send("STOPPING=1") {
            tracing::warn!("NOTIFY_SOCKET: STOPPING=1: {e}");
        }
    });
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn socket_values_parse() {
        assert_eq!(NotifySocket::parse(""), None);
        assert_eq!(
            NotifySocket::parse("/run/systemd/notify"),
            Some(NotifySocket::Path("/run/systemd/notify".into()))
        );
        assert_eq!(
            NotifySocket::parse("@sd-notify"),
            Some(NotifySocket::Abstract(b"sd-notify".to_vec()))
        );
    }

    #[test]
    fn watchdog_interval_is_half_the_timeout_for_this_pid() {
        let half = Some(Duration::from_secs(5));
        assert_eq!(watchdog_interval(Some("10000000"), None, 7), half);
        assert_eq!(watchdog_interval(Some("10000000"), Some("7"), 7), half);
        assert_eq!(watchdog_interval(Some("10000000"), Some("8"), 7), None);
        assert_eq!(watchdog_interval(None, None, 7), None);
        assert_eq!(watchdog_interval(Some("0"), None, 7), None);
        assert_eq!(watchdog_interval(Some("x"), None, 7), None);
        assert_eq!(watchdog_interval(Some("2"), None, 7), Some(MIN_PING));
    }

    #[test]
    fn notifications_arrive_on_a_path_and_an_abstract_socket() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("notify");
        let rx = UnixDatagram::bind(&path).unwrap();
        let n = Notifier::new(NotifySocket::Path(path)).unwrap();
        n.send("READY=1").unwrap();
        let mut buf = [0u8; 64];
        let k = rx.recv(&mut buf).unwrap();
        assert_eq!(&buf[..k], b"READY=1");

        use std::os::linux::net::SocketAddrExt;
        let name = format!("pepper-agent-test-{}", std::process::id());
        let addr = std::os::unix::net::SocketAddr::from_abstract_name(name.as_bytes()).unwrap();
        let rx = UnixDatagram::bind_addr(&addr).unwrap();
        let n = Notifier::new(NotifySocket::parse(&format!("@{name}")).unwrap()).unwrap();
        n.send("WATCHDOG=1").unwrap();
        let k = rx.recv(&mut buf).unwrap();
        assert_eq!(&buf[..k], b"WATCHDOG=1");
    }
}
