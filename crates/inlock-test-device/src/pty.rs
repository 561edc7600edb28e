//! Real pseudo-terminal pairs: the test writes the device's bytes to the master side, the
//! program under test opens the slave by name like a serial port.

use std::io::{ErrorKind, Write};
use std::os::fd::{AsRawFd, RawFd};
use std::path::PathBuf;
use std::time::{Duration, Instant};

use serialport::{SerialPort, TTYPort};

/// How long [`write_all`] waits for a reader that stopped reading before it fails the test.
const WRITE_DEADLINE: Duration = Duration::from_secs(30);
/// Pause between retries while the pty's buffer is full: short, so that a test that times its
/// writes (a device clock) is not held back by more than this.
const RETRY_PAUSE: Duration = Duration::from_micros(200);

fn set_flags(fd: RawFd, nonblocking: bool) {
    // SAFETY: plain fcntl calls on a file descriptor the caller owns.
    unsafe {
        assert!(libc::fcntl(fd, libc::F_SETFD, libc::FD_CLOEXEC) == 0);
        if nonblocking {
            let fl = libc::fcntl(fd, libc::F_GETFL);
            assert!(libc::fcntl(fd, libc::F_SETFL, fl | libc::O_NONBLOCK) == 0);
        }
    }
}

/// A pseudo-terminal pair: `(master, slave, slave's path)`.
///
/// Neither handle is inherited by spawned programs (a child holding the master would keep the
/// link alive past an "unplug", when the test drops it); the master never blocks in a write
/// ([`write_all`] waits instead), and reads from it time out after 2 s. The slave handle takes
/// no lock, so the program under test can open the slave by name exclusively.
pub fn pair() -> (TTYPort, TTYPort, PathBuf) {
    let (mut master, slave) = TTYPort::pair().expect("openpty");
    set_flags(master.as_raw_fd(), true);
    set_flags(slave.as_raw_fd(), false);
    master
        .set_timeout(Duration::from_secs(2))
        .expect("master timeout");
    let name = PathBuf::from(slave.name().expect("slave has a name"));
    (master, slave, name)
}

/// Writes all of `bytes` to `master`, retrying while the pty's buffer is full; panics when the
/// reader has not taken them within [`WRITE_DEADLINE`].
pub fn write_all(master: &mut TTYPort, mut bytes: &[u8]) {
    let deadline = Instant::now() + WRITE_DEADLINE;
    while !bytes.is_empty() {
        match master.write(bytes) {
            Ok(n) => bytes = &bytes[n..],
            Err(e)
                if matches!(
                    e.kind(),
                    ErrorKind::WouldBlock | ErrorKind::TimedOut | ErrorKind::Interrupted
                ) =>
            {
                assert!(
                    Instant::now() < deadline,
                    "the program under test stopped reading the pty"
                );
                std::thread::sleep(RETRY_PAUSE);
            }
            Err(e) => panic!("writing the pty: {e}"),
        }
    }
}
