//! The link `run` and `record` open from the board profile: a serial port,
//! or (feature `can`) a SocketCAN interface, as one [`StationLink`] so the
//! session code is the same for both.

use std::path::Path;

use anyhow::Result;
use tokio::sync::watch;

use super::backoff::{Backoff, open_with_backoff};
use crate::link::{Link, LinkError, LinkStats, Reconnect, SerialLink};
use pepper_core::protocol::Message;
use pepper_formats::board::LinkProfile;

/// The agent's link to the arm controller.
pub enum StationLink {
    /// A serial port.
    Serial(SerialLink),
    /// A CAN interface.
    #[cfg(target_os = "linux")]
    Can(crate::link::can::SocketCanLink),
}

impl Link for StationLink {
    async fn send(&mut self, msg: &Message) -> Result<(), LinkError> {
        match self {
            StationLink::Serial(l) => l.send(msg).await,
            #[cfg(target_os = "linux")]
            StationLink::Can(l) => l.send(msg).await,
        }
    }

    async fn recv(&mut self) -> Result<Message, LinkError> {
        match self {
            StationLink::Serial(l) => l.recv().await,
            #[cfg(target_os = "linux")]
            StationLink::Can(l) => l.recv().await,
        }
    }

    fn stats(&self) -> LinkStats {
        match self {
            StationLink::Serial(l) => l.stats(),
            #[cfg(target_os = "linux")]
            StationLink::Can(l) => l.stats(),
        }
    }

    fn name(&self) -> &str {
        match self {
            StationLink::Serial(l) => l.name(),
            #[cfg(target_os = "linux")]
            StationLink::Can(l) => l.name(),
        }
    }
}

impl Reconnect for StationLink {
    fn reconnect(&mut self) -> Result<(), LinkError> {
        match self {
            StationLink::Serial(l) => l.reconnect(),
            #[cfg(target_os = "linux")]
            StationLink::Can(l) => l.reconnect(),
        }
    }
}

/// What to open: `port` (a serial device at the profile's baud rate, or
/// 115200 with a CAN profile) if given, else the profile's link.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum StationTarget {
    /// A serial port and baud rate.
    Serial {
        /// Device path.
        path: String,
        /// Baud rate.
        baud: u32,
    },
    /// A CAN interface and the protocol's ids on it.
    Can {
        /// Interface name.
        interface: String,
        /// Identifiers.
        ids: pepper_core::protocol::CanIds,
    },
}

impl StationTarget {
    /// The target for a profile's link and an optional `--port`.
    pub fn of(link: &LinkProfile, port: Option<&str>) -> Self {
        match (link, port) {
            (LinkProfile::Serial { baud, .. }, Some(p)) => StationTarget::Serial {
                path: p.to_string(),
                baud: *baud,
            },
            (LinkProfile::Serial { path, baud }, None) => StationTarget::Serial {
                path: path.clone(),
                baud: *baud,
            },
            (LinkProfile::Can { .. }, Some(p)) => StationTarget::Serial {
                path: p.to_string(),
                baud: 115_200,
            },
            (LinkProfile::Can { interface, .. }, None) => StationTarget::Can {
                interface: interface.clone(),
                // Validated when the profile was loaded.
                ids: link.can_ids().unwrap_or_default(),
            },
        }
    }

    /// A name for messages.
    pub fn describe(&self) -> String {
        match self {
            StationTarget::Serial { path, baud } => format!("{path} at {baud} Bd"),
            StationTarget::Can { interface, ids } => format!(
                "CAN {interface} (controller id {:#x}, agent id {:#x})",
                ids.controller, ids.agent
            ),
        }
    }
}

/// Opens the target, retrying with `backoff` until it exists (the controller,
/// the emulated arm's pty or the CAN interface may come up after the agent).
/// `None` if `shutdown` turned true first. A CAN target in a build without
/// the `can` feature is an error naming `board_path`.
pub async fn open_station(
    target: &StationTarget,
    board_path: &Path,
    backoff: Backoff,
    shutdown: &mut watch::Receiver<bool>,
) -> Result<Option<StationLink>> {
    match target {
        StationTarget::Serial { path, baud } => {
            Ok(
                open_with_backoff(backoff, shutdown, || SerialLink::open(path, *baud))
                    .await
                    .map(StationLink::Serial),
            )
        }
        #[cfg(target_os = "linux")]
        StationTarget::Can { interface, ids } => {
            let _ = board_path;
            Ok(open_with_backoff(backoff, shutdown, || {
                crate::link::can::SocketCanLink::open(interface, *ids)
            })
            .await
            .map(StationLink::Can))
        }
        #[cfg(not(target_os = "linux"))]
        StationTarget::Can { interface, .. } => anyhow::bail!(
            "{}: key `link.kind`: CAN ({interface}) needs Linux (SocketCAN), or use --port PATH",
            board_path.display()
        ),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use pepper_core::protocol::CanIds;

    fn serial() -> LinkProfile {
        LinkProfile::Serial {
            path: "/dev/ttyACM0".into(),
            baud: 57_600,
        }
    }

    fn can(base_id: Option<u16>) -> LinkProfile {
        LinkProfile::Can {
            interface: "can1".into(),
            base_id,
        }
    }

    #[test]
    fn targets_follow_the_profile_and_the_port_override() {
        let s = |path: &str, baud| StationTarget::Serial {
            path: path.into(),
            baud,
        };
        assert_eq!(
            StationTarget::of(&serial(), None),
            s("/dev/ttyACM0", 57_600)
        );
        assert_eq!(
            StationTarget::of(&serial(), Some("/tmp/pty")),
            s("/tmp/pty", 57_600)
        );
        assert_eq!(
            StationTarget::of(&can(None), Some("/tmp/pty")),
            s("/tmp/pty", 115_200)
        );
        let t = StationTarget::of(&can(None), None);
        assert_eq!(
            t,
            StationTarget::Can {
                interface: "can1".into(),
                ids: CanIds {
                    controller: 0x120,
                    agent: 0x121
                }
            }
        );
        assert_eq!(
            t.describe(),
            "CAN can1 (controller id 0x120, agent id 0x121)"
        );
        // An odd base is rounded down to the controller's even id.
        let t = StationTarget::of(&can(Some(0x305)), None);
        assert!(matches!(t, StationTarget::Can { ids, .. }
            if ids == CanIds { controller: 0x304, agent: 0x305 }));
    }

    #[cfg(not(target_os = "linux"))]
    #[tokio::test]
    async fn a_can_profile_needs_linux() {
        let (_tx, mut rx) = watch::channel(false);
        let t = StationTarget::of(&can(None), None);
        let e = open_station(&t, Path::new("boards/x.toml"), Backoff::default(), &mut rx)
            .await
            .err()
            .expect("no CAN without SocketCAN");
        let e = e.to_string();
        assert!(e.starts_with("boards/x.toml: key `link.kind`"), "{e}");
        assert!(e.contains("needs Linux"), "{e}");
    }

    #[cfg(target_os = "linux")]
    #[tokio::test]
    async fn a_missing_can_interface_is_named_and_retried_until_shutdown() {
        let e = crate::link::can::SocketCanLink::open("pepper-no0", CanIds::default())
            .err()
            .expect("no such interface here");
        assert!(e.to_string().contains("CAN interface pepper-no0"), "{e}");
        let (tx, mut rx) = watch::channel(false);
        let t = StationTarget::Can {
            interface: "pepper-no0".into(),
            ids: CanIds::default(),
        };
        let stop = tokio::spawn(async move {
            tokio::time::sleep(std::time::Duration::from_millis(200)).await;
            tx.send(true).unwrap();
        });
        let opened = open_station(&t, Path::new("b.toml"), Backoff::default(), &mut rx)
            .await
            .unwrap();
        assert!(
            opened.is_none(),
            "shut down while waiting for the interface"
        );
        stop.await.unwrap();
    }
}
