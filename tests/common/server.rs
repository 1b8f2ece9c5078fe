//! The binary: `photoservo serve` as its own process on a socket the test binds (for signals,
//! kill -9, descriptor limits, real sockets), and its memory.

use super::root;
use std::net::SocketAddr;
use std::path::Path;
use std::process::{Child, Command, Stdio};

/// Resident memory of process `pid`, kB (0 if it cannot be read).
pub fn rss_kb(pid: u32) -> u64 {
    let s = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap_or_default();
    s.lines().find(|l| l.starts_with("VmRSS:")).and_then(|l| l.split_whitespace().nth(1)?.parse().ok()).unwrap_or(0)
}

/// The binary, serving `config` on a free port.
pub struct Server {
    pub child: Child,
    pub addr: SocketAddr,
}

impl Server {
    pub fn start(config: &Path, data: &Path, env: &[(&str, &str)]) -> Server {
        Self::spawn(config, data, env, None, None)
    }
    /// As [`Server::start`], under `ulimit -n descriptors` (soft and hard: the server cannot
    /// raise it).
    pub fn start_with_descriptors(config: &Path, data: &Path, descriptors: u32) -> Server {
        Self::spawn(config, data, &[], None, Some(descriptors))
    }
    /// As [`Server::start`], with the server's stdout (after the address line) and stderr
    /// written to `log`.
    pub fn start_logged(config: &Path, data: &Path, log: &Path) -> Server {
        Self::spawn(config, data, &[], Some(log), None)
    }
    /// The test binds the port (0: a free one) and hands the socket to the server as its
    /// descriptor 3 (`--listen-fd 3`): the address is known before the server starts, and
    /// nothing is read from its output. Returns once the server answers its health check.
    fn spawn(config: &Path, data: &Path, env: &[(&str, &str)], log: Option<&Path>, fds: Option<u32>) -> Server {
        use std::os::fd::AsRawFd;
        use std::os::unix::process::CommandExt;
        let listener = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
        let addr = listener.local_addr().unwrap();
        let mut cmd = match fds {
            None => Command::new(env!("CARGO_BIN_EXE_photoservo")),
            Some(n) => {
                let mut c = Command::new("sh");
                c.arg("-c").arg(format!("ulimit -n {n} && exec \"$0\" \"$@\"")).arg(env!("CARGO_BIN_EXE_photoservo"));
                c
            }
        };
        cmd.arg("serve")
            .arg("--config")
            .arg(config)
            .arg("--listen-fd")
            .arg("3")
            .arg("--data-dir")
            .arg(data)
            .current_dir(root());
        match log {
            Some(l) => {
                let f = std::fs::File::create(l).unwrap();
                cmd.stdout(Stdio::from(f.try_clone().unwrap())).stderr(Stdio::from(f))
            }
            None => cmd.stdout(Stdio::null()).stderr(Stdio::inherit()),
        };
        for (k, v) in env {
            cmd.env(k, v);
        }
        let fd = listener.as_raw_fd();
        // SAFETY: dup2 and fcntl are async-signal-safe; in the child only, they put the
        // listener at descriptor 3 without close-on-exec (the parent's copy keeps it, so that no other
        // child started meanwhile inherits the socket).
        unsafe {
            cmd.pre_exec(move || {
                // dup2 onto itself would leave close-on-exec set: clear it instead.
                let ok = if fd == 3 { libc::fcntl(3, libc::F_SETFD, 0) == 0 } else { libc::dup2(fd, 3) == 3 };
                if ok { Ok(()) } else { Err(std::io::Error::last_os_error()) }
            });
        }
        let mut child = cmd.spawn().expect("start photoservo serve");
        drop(listener);
        wait_ready(addr, &mut child);
        Server { child, addr }
    }
    pub fn kill9(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
    pub fn sigterm(&mut self) -> std::process::ExitStatus {
        unsafe_kill(self.child.id(), "TERM");
        self.child.wait().unwrap()
    }
}

/// Waits (at most 60 s) until the server at `addr` answers `GET /api/health`; panics if it
/// exits first.
fn wait_ready(addr: SocketAddr, child: &mut Child) {
    use std::io::{Read, Write};
    let t0 = std::time::Instant::now();
    loop {
        if let Ok(Some(status)) = child.try_wait() {
            panic!("photoservo serve exited before it was ready: {status}");
        }
        assert!(t0.elapsed() < std::time::Duration::from_secs(60), "photoservo serve not ready within 60 s");
        let probe = (|| -> std::io::Result<bool> {
            let mut s = std::net::TcpStream::connect(addr)?;
            s.set_read_timeout(Some(std::time::Duration::from_secs(5)))?;
            s.write_all(format!("GET /api/health HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\n\r\n").as_bytes())?;
            let mut head = [0u8; 12];
            s.read_exact(&mut head)?;
            Ok(head.starts_with(b"HTTP/1.1 200"))
        })();
        if probe.unwrap_or(false) {
            return;
        }
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn unsafe_kill(pid: u32, sig: &str) {
    let _ = Command::new("kill").arg(format!("-{sig}")).arg(pid.to_string()).status();
}
