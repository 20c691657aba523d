//! Host links for the planner: a serial port, a pty, a TCP socket or stdio, behind one type
//! that reads on a background thread (so the node's timers run while the link is quiet) and
//! writes directly.

use std::io::{Read, Write};
use std::net::TcpStream;
use std::str::FromStr;
use std::sync::mpsc::{self, Receiver, RecvTimeoutError};
use std::thread;
use std::time::Duration;

/// Where the planner talks to the camera.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum LinkSpec {
    /// A real serial port, `serial:PATH@BAUD`.
    Serial {
        /// Device path, e.g. `/dev/ttyUSB0`.
        path: String,
        /// Line rate.
        baud: u32,
    },
    /// A pseudo-terminal, `pty:PATH` (opened like a serial port at 115200 baud).
    Pty {
        /// Device path, e.g. `/dev/pts/3`.
        path: String,
    },
    /// A TCP connection, `tcp:HOST:PORT`.
    Tcp {
        /// `HOST:PORT`.
        addr: String,
    },
    /// Standard input and output, `stdio`.
    Stdio,
}

impl FromStr for LinkSpec {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        let usage = "expected serial:PATH@BAUD, pty:PATH, tcp:HOST:PORT or stdio";
        if s == "stdio" {
            return Ok(LinkSpec::Stdio);
        }
        let (kind, rest) = s
            .split_once(':')
            .ok_or_else(|| format!("link `{s}`: {usage}"))?;
        match kind {
            "serial" => {
                let (path, baud) = rest.rsplit_once('@').ok_or_else(|| {
                    format!("link `{s}`: serial needs @BAUD, e.g. serial:/dev/ttyUSB0@115200")
                })?;
                let baud = baud.parse().ok().filter(|&b: &u32| b > 0).ok_or_else(|| {
                    format!("link `{s}`: baud must be a positive number, found `{baud}`")
                })?;
                Ok(LinkSpec::Serial {
                    path: path.to_string(),
                    baud,
                })
            }
            "pty" if !rest.is_empty() => Ok(LinkSpec::Pty {
                path: rest.to_string(),
            }),
            "tcp" if rest.contains(':') => Ok(LinkSpec::Tcp {
                addr: rest.to_string(),
            }),
            _ => Err(format!("link `{s}`: {usage}")),
        }
    }
}

/// What the reader thread reports.
pub enum Incoming {
    /// Bytes arrived.
    Bytes(Vec<u8>),
    /// The link reached end of file or failed; the message says why.
    Down(String),
}

/// What the reader thread of a link received.
pub struct Inbox(Receiver<Incoming>);

impl Inbox {
    /// Waits up to `timeout` for what the reader received.
    pub fn recv(&self, timeout: Duration) -> Option<Incoming> {
        match self.0.recv_timeout(timeout) {
            Ok(i) => Some(i),
            Err(RecvTimeoutError::Timeout) => None,
            Err(RecvTimeoutError::Disconnected) => Some(Incoming::Down("reader stopped".into())),
        }
    }
}

/// An open link: a writer and the inbox its reader thread fills.
pub struct Link {
    /// Writes go straight to the device.
    pub writer: Box<dyn Write + Send>,
    /// What arrived.
    pub inbox: Inbox,
}

fn spawn_reader(mut r: Box<dyn Read + Send>) -> Inbox {
    let (tx, rx) = mpsc::channel();
    thread::spawn(move || {
        let mut buf = [0u8; 512];
        loop {
            match r.read(&mut buf) {
                Ok(0) => {
                    let _ = tx.send(Incoming::Down("end of file".into()));
                    return;
                }
                Ok(n) => {
                    if tx.send(Incoming::Bytes(buf[..n].to_vec())).is_err() {
                        return;
                    }
                }
                Err(e)
                    if e.kind() == std::io::ErrorKind::TimedOut
                        || e.kind() == std::io::ErrorKind::Interrupted => {}
                Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {
                    thread::sleep(Duration::from_millis(5))
                }
                Err(e) => {
                    let _ = tx.send(Incoming::Down(e.to_string()));
                    return;
                }
            }
        }
    });
    Inbox(rx)
}

/// Why a link could not be opened: what was being done, and the operating system's (or the
/// serial library's) error as its source.
#[derive(Debug)]
pub struct LinkOpenError {
    /// What was being done, e.g. "cannot open /dev/ttyUSB0 at 115200 baud".
    pub what: String,
    /// The underlying error.
    pub source: Box<dyn std::error::Error + Send + Sync>,
}

impl LinkOpenError {
    fn new(what: String, source: impl std::error::Error + Send + Sync + 'static) -> Self {
        Self {
            what,
            source: Box::new(source),
        }
    }
}

impl std::fmt::Display for LinkOpenError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}: {}", self.what, self.source)
    }
}

impl std::error::Error for LinkOpenError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        Some(self.source.as_ref())
    }
}

impl Link {
    /// Opens the link; the error says which device and why.
    pub fn open(spec: &LinkSpec) -> Result<Self, LinkOpenError> {
        let serial = |path: &str, baud: u32| -> Result<Link, LinkOpenError> {
            let port = serialport::new(path, baud)
                .timeout(Duration::from_millis(50))
                .open_native()
                .map_err(|e| LinkOpenError::new(format!("cannot open {path} at {baud} baud"), e))?;
            let reader = port
                .try_clone_native()
                .map_err(|e| LinkOpenError::new(format!("cannot clone {path}"), e))?;
            Ok(Link {
                writer: Box::new(port),
                inbox: spawn_reader(Box::new(reader)),
            })
        };
        match spec {
            LinkSpec::Serial { path, baud } => serial(path, *baud),
            LinkSpec::Pty { path } => serial(path, 115_200),
            LinkSpec::Tcp { addr } => {
                let s = TcpStream::connect(addr)
                    .map_err(|e| LinkOpenError::new(format!("cannot connect to {addr}"), e))?;
                let _ = s.set_nodelay(true);
                let r = s.try_clone().map_err(|e| {
                    LinkOpenError::new(format!("cannot clone the socket to {addr}"), e)
                })?;
                Ok(Link {
                    writer: Box::new(s),
                    inbox: spawn_reader(Box::new(r)),
                })
            }
            LinkSpec::Stdio => Ok(Link {
                writer: Box::new(std::io::stdout()),
                inbox: spawn_reader(Box::new(std::io::stdin())),
            }),
        }
    }

    /// A link over any reader and writer (e.g. pipes in an in-process evaluation).
    pub fn from_parts(reader: Box<dyn Read + Send>, writer: Box<dyn Write + Send>) -> Self {
        Link {
            writer,
            inbox: spawn_reader(reader),
        }
    }

    /// Waits up to `timeout` for what the reader received.
    pub fn rx_recv(&self, timeout: Duration) -> Option<Incoming> {
        self.inbox.recv(timeout)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn link_specs_parse_and_bad_ones_explain_the_forms() {
        assert_eq!(
            "serial:/dev/ttyUSB0@115200".parse(),
            Ok(LinkSpec::Serial {
                path: "/dev/ttyUSB0".into(),
                baud: 115_200
            })
        );
        assert_eq!(
            "pty:/dev/pts/4".parse(),
            Ok(LinkSpec::Pty {
                path: "/dev/pts/4".into()
            })
        );
        assert_eq!(
            "tcp:127.0.0.1:7000".parse(),
            Ok(LinkSpec::Tcp {
                addr: "127.0.0.1:7000".into()
            })
        );
        assert_eq!("stdio".parse(), Ok(LinkSpec::Stdio));
        for bad in [
            "serial:/dev/ttyUSB0",
            "serial:/dev/x@fast",
            "tcp:nohost",
            "udp:1",
            "pty:",
        ] {
            let e = bad.parse::<LinkSpec>().unwrap_err();
            assert!(e.contains(bad), "{e}");
        }
    }
}
