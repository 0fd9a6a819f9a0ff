//! The emulated arm's end of the serial line: either an existing serial
//! device (`--port /dev/ttyUSB0`, or one end of `socat`), or a pseudo-terminal
//! it creates itself and publishes at `--port PATH` as a symlink to the pty's
//! slave (`--create-pty`), like a USB-serial adapter appearing at a stable
//! path. Closing a created pty is a real hang-up for the agent (its reads
//! fail with EIO); reopening makes a fresh pty at the same path.

use std::path::{Path, PathBuf};

use tokio_serial::{SerialPort, SerialPortBuilderExt, SerialStream};

/// Where the arm's port comes from.
pub struct ArmPort {
    path: PathBuf,
    baud: u32,
    create_pty: bool,
    /// The pty's slave, held open so that its settings (raw mode) survive
    /// the agent closing and reopening it.
    held_slave: Option<SerialStream>,
}

impl ArmPort {
    /// A port at `path`; `create_pty` makes and publishes a pty there.
    pub fn new(path: impl Into<PathBuf>, baud: u32, create_pty: bool) -> Self {
        ArmPort {
            path: path.into(),
            baud,
            create_pty,
            held_slave: None,
        }
    }

    /// The published path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Opens the port: the device, or a new pty published at the path.
    pub fn open(&mut self) -> std::io::Result<SerialStream> {
        if !self.create_pty {
            let path = self.path.to_string_lossy().into_owned();
            return tokio_serial::new(path, self.baud)
                .open_native_async()
                .map_err(std::io::Error::other);
        }
        let (master, slave) = SerialStream::pair().map_err(std::io::Error::other)?;
        let slave_path = slave
            .name()
            .ok_or_else(|| std::io::Error::other("the pty has no slave path"))?;
        let tmp = self.path.with_extension("tmp-link");
        let _ = std::fs::remove_file(&tmp);
        std::os::unix::fs::symlink(&slave_path, &tmp)?;
        std::fs::rename(&tmp, &self.path)?;
        tracing::info!("pty {slave_path} published at {}", self.path.display());
        self.held_slave = Some(slave);
        Ok(master)
    }

    /// Closes the pty (the caller drops the master) and unpublishes it.
    pub fn close(&mut self) {
        if self.create_pty {
            let _ = std::fs::remove_file(&self.path);
            self.held_slave = None;
        }
    }
}

impl Drop for ArmPort {
    fn drop(&mut self) {
        self.close();
    }
}
