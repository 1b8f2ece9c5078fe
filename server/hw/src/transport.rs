//! Line transports: a request goes out as one line ending in CR LF (the SmarPod's line end, as
//! the EPICS driver `klauer/smarpod` sets it); replies come back as lines ending in CR LF, LF or
//! CR alone (a controller's line end before the client has set it is not on record). Implemented
//! over TCP and over a serial port (`serialport`, without libudev), both on the same
//! [`LineReader`], which copes with partial lines, any of those line ends (a CR LF split between
//! two reads is one line end), and bytes that are not UTF-8 (replaced, so the parser sees
//! garbage rather than an I/O error).

use std::io::{ErrorKind, Read, Write};
use std::net::{TcpStream, ToSocketAddrs};
use std::time::{Duration, Instant};

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TransportError {
    #[error("no reply within {0:?}")]
    Timeout(Duration),
    #[error("connection closed: {0}")]
    Disconnected(String),
    #[error("reply line longer than {0} bytes")]
    LineTooLong(usize),
}

/// One request line out, reply lines back, each bounded in time.
pub trait LineTransport: Send {
    fn send_line(&mut self, line: &str) -> Result<(), TransportError>;
    /// The next complete line (without its line ending), waiting at most `timeout`.
    fn read_line(&mut self, timeout: Duration) -> Result<String, TransportError>;
    /// Drops whatever is buffered (after a timeout, so a late reply is not taken for the next).
    fn discard_input(&mut self);
}

/// Splits a byte stream into lines at CR LF, LF or CR.
#[derive(Default, Debug)]
pub struct LineReader {
    buf: Vec<u8>,
    /// The last line ended in a CR at the end of the buffer: a LF that comes next is its pair.
    after_cr: bool,
}

pub const MAX_LINE: usize = 4096;

impl LineReader {
    /// A complete line from what is buffered, if there is one.
    pub fn take_line(&mut self) -> Option<String> {
        if self.after_cr && !self.buf.is_empty() {
            self.after_cr = false;
            if self.buf[0] == b'\n' {
                self.buf.remove(0);
            }
        }
        let end = self.buf.iter().position(|&b| b == b'\n' || b == b'\r')?;
        let mut line: Vec<u8> = self.buf.drain(..=end).collect();
        if line.pop() == Some(b'\r') {
            match self.buf.first() {
                Some(b'\n') => {
                    self.buf.remove(0);
                }
                Some(_) => {}
                None => self.after_cr = true,
            }
        }
        Some(String::from_utf8_lossy(&line).into_owned())
    }

    pub fn push(&mut self, bytes: &[u8]) {
        self.buf.extend_from_slice(bytes);
    }

    pub fn clear(&mut self) {
        self.buf.clear();
        self.after_cr = false;
    }

    /// Reads from `src` (whose own read timeout is short) until a line is complete.
    pub fn read_line<R: Read>(&mut self, src: &mut R, timeout: Duration) -> Result<String, TransportError> {
        let start = Instant::now();
        let mut chunk = [0u8; 512];
        loop {
            if let Some(l) = self.take_line() {
                return Ok(l);
            }
            if self.buf.len() > MAX_LINE {
                self.buf.clear();
                return Err(TransportError::LineTooLong(MAX_LINE));
            }
            if start.elapsed() >= timeout {
                return Err(TransportError::Timeout(timeout));
            }
            match src.read(&mut chunk) {
                Ok(0) => return Err(TransportError::Disconnected("end of stream".into())),
                Ok(n) => self.push(&chunk[..n]),
                Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut | ErrorKind::Interrupted) => {}
                Err(e) => return Err(TransportError::Disconnected(e.to_string())),
            }
        }
    }
}

/// A line transport over TCP (the SmarPod's controller listens on port 2000). When the
/// connection breaks, the request fails (the run in flight fails with it) and the next request
/// connects again: a controller that was power-cycled or unplugged is back without a restart.
pub struct TcpTransport {
    addr: std::net::SocketAddr,
    timeout: Duration,
    stream: Option<TcpStream>,
    reader: LineReader,
}

impl TcpTransport {
    pub fn connect(addr: &str, timeout: Duration) -> Result<Self, TransportError> {
        let sa = addr
            .to_socket_addrs()
            .map_err(|e| TransportError::Disconnected(format!("{addr}: {e}")))?
            .next()
            .ok_or_else(|| TransportError::Disconnected(format!("{addr}: no address")))?;
        let mut t = TcpTransport { addr: sa, timeout, stream: None, reader: LineReader::default() };
        t.stream()?;
        Ok(t)
    }

    /// The open connection, connecting first when there is none.
    fn stream(&mut self) -> Result<&mut TcpStream, TransportError> {
        if self.stream.is_none() {
            let stream = TcpStream::connect_timeout(&self.addr, self.timeout)
                .map_err(|e| TransportError::Disconnected(format!("{}: {e}", self.addr)))?;
            stream.set_nodelay(true).ok();
            stream.set_read_timeout(Some(Duration::from_millis(20))).ok();
            stream.set_write_timeout(Some(self.timeout)).ok();
            self.reader.clear();
            self.stream = Some(stream);
        }
        Ok(self.stream.as_mut().expect("connected above"))
    }

    /// Forgets a broken connection, so that the next request reconnects.
    fn broken<T>(&mut self, r: Result<T, TransportError>) -> Result<T, TransportError> {
        if let Err(TransportError::Disconnected(_)) = &r {
            self.stream = None;
        }
        r
    }
}

impl LineTransport for TcpTransport {
    fn send_line(&mut self, line: &str) -> Result<(), TransportError> {
        let mut b = line.as_bytes().to_vec();
        b.extend_from_slice(b"\r\n");
        let r = self.stream().and_then(|s| s.write_all(&b).map_err(|e| TransportError::Disconnected(e.to_string())));
        self.broken(r)
    }
    fn read_line(&mut self, timeout: Duration) -> Result<String, TransportError> {
        let r = match self.stream.as_mut() {
            Some(s) => self.reader.read_line(s, timeout),
            None => Err(TransportError::Disconnected("not connected".into())),
        };
        self.broken(r)
    }
    fn discard_input(&mut self) {
        self.reader.clear();
        let mut chunk = [0u8; 512];
        if let Some(s) = self.stream.as_mut() {
            while let Ok(n) = s.read(&mut chunk) {
                if n == 0 {
                    break;
                }
            }
        }
    }
}

/// A line transport over a serial port (or a pseudo-terminal).
pub struct SerialTransport {
    port: Box<dyn serialport::SerialPort>,
    reader: LineReader,
}

impl SerialTransport {
    pub fn open(path: &str, baud: u32) -> Result<Self, TransportError> {
        let port = serialport::new(path, baud)
            .timeout(Duration::from_millis(20))
            .open()
            .map_err(|e| TransportError::Disconnected(format!("{path}: {e}")))?;
        Ok(SerialTransport { port, reader: LineReader::default() })
    }
    /// Wraps an already open port (a pseudo-terminal in tests).
    pub fn from_port(mut port: Box<dyn serialport::SerialPort>) -> Self {
        let _ = port.set_timeout(Duration::from_millis(20));
        SerialTransport { port, reader: LineReader::default() }
    }
}

impl LineTransport for SerialTransport {
    fn send_line(&mut self, line: &str) -> Result<(), TransportError> {
        let mut b = line.as_bytes().to_vec();
        b.extend_from_slice(b"\r\n");
        self.port.write_all(&b).map_err(|e| TransportError::Disconnected(e.to_string()))?;
        self.port.flush().map_err(|e| TransportError::Disconnected(e.to_string()))
    }
    fn read_line(&mut self, timeout: Duration) -> Result<String, TransportError> {
        self.reader.read_line(&mut self.port, timeout)
    }
    fn discard_input(&mut self) {
        self.reader.clear();
        let _ = self.port.clear(serialport::ClearBuffer::Input);
    }
}
