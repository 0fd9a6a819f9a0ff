//! A terminal opened with POSIX `termios`, for where `termios2` is missing.
//!
//! `tokio-serial` (the `serialport` crate) sets the baud rate on Linux with
//! the `TCGETS2`/`TCSETS2` ioctls. Some environments a terminal can still be
//! opened in do not have them: qemu-user (our ARM builds run under it in CI)
//! answers them with `ENOTTY`, so the open fails with "Not a typewriter"
//! although the device is a terminal. [`open`] then opens it the POSIX way:
//! raw mode, 8N1, no flow control, a standard baud rate through
//! `cfsetspeed`, an exclusive `flock` (as `serialport` takes), non-blocking
//! I/O driven by tokio's reactor.
//!
//! The reactor side reuses tokio's unix pipe halves (a safe wrapper over a
//! non-blocking descriptor registered with epoll: `read`/`write` and
//! readiness, nothing pipe-specific), one per direction over duplicates of
//! the terminal's descriptor, so no `unsafe` is needed here.

use std::fs::{File, OpenOptions};
use std::os::unix::fs::OpenOptionsExt;
use std::pin::Pin;
use std::task::{Context, Poll};

use nix::fcntl::{Flock, FlockArg, OFlag};
use nix::sys::termios::{self, BaudRate, ControlFlags, SetArg, SpecialCharacterIndices};
use tokio::io::{AsyncRead, AsyncWrite, ReadBuf};
use tokio::net::unix::pipe;

/// A terminal in raw mode, read and written without blocking.
#[derive(Debug)]
pub struct TermiosPort {
    rx: pipe::Receiver,
    tx: pipe::Sender,
    /// The exclusive lock on the terminal's open file (shared by the two
    /// duplicates above), released when the port is dropped.
    _lock: Flock<File>,
}

/// The `termios` constant for a standard baud rate; `None` for any other
/// (those need `termios2`).
fn baud_rate(baud: u32) -> Option<BaudRate> {
    Some(match baud {
        1200 => BaudRate::B1200,
        2400 => BaudRate::B2400,
        4800 => BaudRate::B4800,
        9600 => BaudRate::B9600,
        19200 => BaudRate::B19200,
        38400 => BaudRate::B38400,
        57600 => BaudRate::B57600,
        115_200 => BaudRate::B115200,
        230_400 => BaudRate::B230400,
        460_800 => BaudRate::B460800,
        500_000 => BaudRate::B500000,
        576_000 => BaudRate::B576000,
        921_600 => BaudRate::B921600,
        1_000_000 => BaudRate::B1000000,
        1_500_000 => BaudRate::B1500000,
        2_000_000 => BaudRate::B2000000,
        3_000_000 => BaudRate::B3000000,
        4_000_000 => BaudRate::B4000000,
        _ => return None,
    })
}

/// Opens `path` as a raw 8N1 terminal at `baud` with POSIX `termios`
/// (must be called inside a tokio runtime). The error says which step
/// failed: not a terminal, a baud rate `termios` cannot set, locked by
/// another program, or the system's own error.
pub fn open(path: &str, baud: u32) -> Result<TermiosPort, String> {
    let speed = baud_rate(baud)
        .ok_or_else(|| format!("{baud} Bd is not a standard rate that POSIX termios can set"))?;
    let file = OpenOptions::new()
        .read(true)
        .write(true)
        .custom_flags((OFlag::O_NOCTTY | OFlag::O_NONBLOCK | OFlag::O_CLOEXEC).bits())
        .open(path)
        .map_err(|e| e.to_string())?;
    let mut t = termios::tcgetattr(&file).map_err(|e| format!("not a terminal ({e})"))?;
    termios::cfmakeraw(&mut t);
    t.control_flags |= ControlFlags::CLOCAL | ControlFlags::CREAD;
    t.control_flags &= !(ControlFlags::CSTOPB | ControlFlags::CRTSCTS);
    t.control_chars[SpecialCharacterIndices::VMIN as usize] = 1;
    t.control_chars[SpecialCharacterIndices::VTIME as usize] = 0;
    termios::cfsetspeed(&mut t, speed).map_err(|e| format!("cannot set {baud} Bd ({e})"))?;
    let dup = |f: &File| {
        f.try_clone()
            .map_err(|e| format!("cannot duplicate it: {e}"))
    };
    let lock = Flock::lock(dup(&file)?, FlockArg::LockExclusiveNonblock)
        .map_err(|(_, e)| format!("locked by another program ({e})"))?;
    termios::tcsetattr(&file, SetArg::TCSANOW, &t).map_err(|e| format!("tcsetattr: {e}"))?;
    let poll_err = |e: std::io::Error| format!("cannot poll it: {e}");
    let tx = pipe::Sender::from_file_unchecked(dup(&file)?).map_err(poll_err)?;
    let rx = pipe::Receiver::from_file_unchecked(file).map_err(poll_err)?;
    Ok(TermiosPort {
        rx,
        tx,
        _lock: lock,
    })
}

impl AsyncRead for TermiosPort {
    fn poll_read(
        self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &mut ReadBuf<'_>,
    ) -> Poll<std::io::Result<()>> {
        Pin::new(&mut self.get_mut().rx).poll_read(cx, buf)
    }
}

impl AsyncWrite for TermiosPort {
    fn poll_write(
        self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &[u8],
    ) -> Poll<std::io::Result<usize>> {
        Pin::new(&mut self.get_mut().tx).poll_write(cx, buf)
    }

    fn poll_flush(self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<std::io::Result<()>> {
        Pin::new(&mut self.get_mut().tx).poll_flush(cx)
    }

    fn poll_shutdown(self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<std::io::Result<()>> {
        Pin::new(&mut self.get_mut().tx).poll_shutdown(cx)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    use tokio_serial::{SerialPort, SerialStream};

    #[test]
    fn standard_rates_map_and_others_are_refused() {
        assert_eq!(baud_rate(115_200), Some(BaudRate::B115200));
        assert_eq!(baud_rate(9600), Some(BaudRate::B9600));
        assert_eq!(baud_rate(100_000), None);
        assert_eq!(baud_rate(0), None);
    }

    #[tokio::test]
    async fn a_non_terminal_and_an_odd_rate_are_named() {
        let dir = tempfile::tempdir().unwrap();
        let f = dir.path().join("plain");
        std::fs::write(&f, b"x").unwrap();
        let e = open(f.to_str().unwrap(), 115_200).unwrap_err();
        assert!(e.starts_with("not a terminal"), "{e}");
        let e = open(f.to_str().unwrap(), 100_000).unwrap_err();
        assert!(e.contains("100000 Bd"), "{e}");
        let e = open("/nonexistent/tty", 115_200).unwrap_err();
        assert!(e.contains("No such file"), "{e}");
    }

    #[tokio::test]
    async fn bytes_cross_a_pty_both_ways_and_the_port_is_exclusive() {
        let (mut far, near) = SerialStream::pair().expect("pty pair");
        let path = near.name().expect("pty name");
        // The pair's own end holds no lock; ours does.
        let mut port = open(&path, 115_200).unwrap();
        let e = open(&path, 115_200).unwrap_err();
        assert!(e.starts_with("locked"), "{e}");
        port.write_all(b"\x01\x02pepper\x00").await.unwrap();
        let mut got = [0u8; 9];
        AsyncReadExt::read_exact(&mut far, &mut got).await.unwrap();
        assert_eq!(&got, b"\x01\x02pepper\x00");
        AsyncWriteExt::write_all(&mut far, b"arm\x00")
            .await
            .unwrap();
        let mut back = [0u8; 4];
        port.read_exact(&mut back).await.unwrap();
        assert_eq!(&back, b"arm\x00");
    }
}
