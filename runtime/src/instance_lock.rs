//! One launcher per instance: an exclusive `flock` on
//! `<cell dir>/<instance>.lock`.
//!
//! `snapcell up` takes the lock before it touches any shared memory or
//! removes stale files, and holds it for its whole life; the kernel drops
//! it when the launcher's descriptor closes, however the launcher ends
//! (SIGKILL included), so a lock is never stale. The check and the claim
//! are one system call (`flock(LOCK_EX | LOCK_NB)`): of two launchers
//! started at the same moment exactly one gets it. The holder writes its
//! pid into the file after locking so that the loser can name it. The
//! descriptor is close-on-exec: the launcher's children never hold the
//! lock. The file itself stays (removing it would let a third launcher lock
//! a new file while a second still holds the old one).

use std::fs::{File, OpenOptions};
use std::io::Read;
use std::os::fd::AsRawFd;
use std::os::unix::fs::{FileExt, OpenOptionsExt};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// How long a loser waits for the holder's pid to appear in the file (the
/// holder writes it right after locking).
const PID_WAIT: Duration = Duration::from_millis(500);

/// Why the lock was not taken.
#[derive(Debug, thiserror::Error)]
pub enum LockError {
    /// Another launcher holds the lock.
    #[error(
        "instance '{instance}' is already running: its launcher (pid {}) holds {path}; stop it (`snapcell ctl --instance {instance} stop`) or use another --instance",
        holder.map_or_else(|| "unknown".to_string(), |p| p.to_string())
    )]
    Held {
        /// The instance.
        instance: String,
        /// The lock file.
        path: String,
        /// The holder's pid, when it could be read.
        holder: Option<u32>,
    },
    /// The lock file could not be opened, locked or written.
    #[error("instance lock {path}: {source}")]
    Io {
        /// The lock file.
        path: String,
        /// The OS error.
        source: std::io::Error,
    },
}

/// The held lock of an instance; released when dropped (or when the
/// process ends).
#[derive(Debug)]
pub struct InstanceLock {
    file: File,
    path: PathBuf,
}

impl InstanceLock {
    /// The lock file of `instance` in the cell directory `dir`.
    pub fn path_of(dir: &Path, instance: &str) -> PathBuf {
        dir.join(format!("{instance}.lock"))
    }

    /// Takes the lock of `instance` in the cell directory `dir` (which the
    /// caller has checked, see [`crate::cell_dir::ensure`]) without waiting,
    /// and writes this process's pid into it.
    pub fn acquire(dir: &Path, instance: &str) -> Result<Self, LockError> {
        let path = Self::path_of(dir, instance);
        let shown = path.display().to_string();
        let io = |source| LockError::Io {
            path: shown.clone(),
            source,
        };
        let file = OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .mode(0o600)
            .custom_flags(libc::O_CLOEXEC | libc::O_NOFOLLOW)
            .open(&path)
            .map_err(io)?;
        // SAFETY: flock on a descriptor we own.
        if unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) } != 0 {
            let e = std::io::Error::last_os_error();
            if e.raw_os_error() == Some(libc::EWOULDBLOCK) {
                return Err(LockError::Held {
                    instance: instance.into(),
                    path: shown,
                    holder: read_holder(&file),
                });
            }
            return Err(io(e));
        }
        let pid = format!("{}\n", std::process::id());
        file.set_len(0).map_err(io)?;
        file.write_all_at(pid.as_bytes(), 0).map_err(io)?;
        Ok(Self { file, path })
    }

    /// The lock file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The pid written in the lock file of `instance` in `dir`, if any
    /// (a launcher's pid; it may have ended since).
    pub fn holder(dir: &Path, instance: &str) -> Option<u32> {
        let mut text = String::new();
        File::open(Self::path_of(dir, instance))
            .ok()?
            .read_to_string(&mut text)
            .ok()?;
        text.trim().parse().ok()
    }
}

impl AsRawFd for InstanceLock {
    fn as_raw_fd(&self) -> std::os::fd::RawFd {
        self.file.as_raw_fd()
    }
}

/// The holder's pid from the lock file, waiting a little for the holder to
/// write it (it truncates, then writes, right after it locked). Until it
/// has, the file may still name the previous holder, which has ended (the
/// lock is free only once it has): a pid that names no live process is
/// not the holder's, and the wait goes on; after [`PID_WAIT`] the last
/// pid read is the answer.
fn read_holder(file: &File) -> Option<u32> {
    let t = Instant::now();
    let mut last = None;
    loop {
        let mut buf = [0u8; 32];
        if let Ok(n) = file.read_at(&mut buf, 0)
            && let Some(pid) = std::str::from_utf8(&buf[..n])
                .ok()
                .filter(|s| s.ends_with('\n'))
                .and_then(|s| s.trim().parse::<u32>().ok())
        {
            if alive(pid) {
                return Some(pid);
            }
            last = Some(pid);
        }
        if t.elapsed() >= PID_WAIT {
            return last;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// Whether `pid` names a live process (one we may not signal counts).
fn alive(pid: u32) -> bool {
    let Ok(pid) = libc::pid_t::try_from(pid) else {
        return false;
    };
    if pid <= 0 {
        return false;
    }
    // SAFETY: signal 0 only checks that the process exists.
    let r = unsafe { libc::kill(pid, 0) };
    r == 0 || std::io::Error::last_os_error().raw_os_error() == Some(libc::EPERM)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(tag: &str) -> PathBuf {
        let p = std::env::temp_dir().join(format!("snapcell-lock-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&p);
        std::fs::create_dir(&p).unwrap();
        p
    }

    #[test]
    fn a_stale_pid_of_the_previous_holder_is_not_taken_for_the_new_one() {
        let d = scratch("previous-holder");
        let path = d.join("cell.lock");
        // The previous holder has ended; its pid is still in the file when
        // the new holder has locked but not yet written its own.
        let mut gone = std::process::Command::new("true").spawn().unwrap();
        let dead = gone.id();
        gone.wait().unwrap();
        std::fs::write(&path, format!("{dead}\n")).unwrap();
        let writer = {
            let path = path.clone();
            std::thread::spawn(move || {
                std::thread::sleep(Duration::from_millis(60));
                std::fs::write(&path, format!("{}\n", std::process::id())).unwrap();
            })
        };
        let file = File::open(&path).unwrap();
        assert_eq!(read_holder(&file), Some(std::process::id()));
        writer.join().unwrap();
        // Nobody ever writes: after the wait, the pid that was there.
        std::fs::write(&path, format!("{dead}\n")).unwrap();
        assert_eq!(read_holder(&file), Some(dead));
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn one_holder_at_a_time() {
        let d = scratch("one");
        let held = InstanceLock::acquire(&d, "cell").unwrap();
        assert_eq!(InstanceLock::holder(&d, "cell"), Some(std::process::id()));
        // A second open file description of the same file cannot lock it
        // (flock locks belong to the open file, not the process).
        match InstanceLock::acquire(&d, "cell") {
            Err(e @ LockError::Held { .. }) => {
                let LockError::Held { holder, .. } = &e else {
                    unreachable!()
                };
                assert_eq!(*holder, Some(std::process::id()));
                let text = e.to_string();
                assert!(text.contains("'cell'"), "{text}");
                assert!(
                    text.contains(&format!("pid {}", std::process::id())),
                    "{text}"
                );
            }
            other => panic!("{other:?}"),
        }
        // Another instance is not affected.
        let other = InstanceLock::acquire(&d, "cell-2").unwrap();
        drop(held);
        // Released with the descriptor.
        let again = InstanceLock::acquire(&d, "cell").unwrap();
        drop((again, other));
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn close_on_exec_and_private() {
        use std::os::unix::fs::PermissionsExt;
        let d = scratch("cloexec");
        let lock = InstanceLock::acquire(&d, "cell").unwrap();
        // SAFETY: fcntl on a descriptor we own.
        let flags = unsafe { libc::fcntl(lock.as_raw_fd(), libc::F_GETFD) };
        assert!(flags & libc::FD_CLOEXEC != 0, "flags {flags:#x}");
        let mode = std::fs::metadata(lock.path()).unwrap().permissions().mode();
        assert_eq!(mode & 0o777, 0o600);
        drop(lock);
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn refuses_a_symlink_in_its_place() {
        let d = scratch("link");
        std::os::unix::fs::symlink("/dev/null", d.join("cell.lock")).unwrap();
        assert!(matches!(
            InstanceLock::acquire(&d, "cell"),
            Err(LockError::Io { .. })
        ));
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn a_stale_pid_is_overwritten() {
        let d = scratch("stale");
        std::fs::write(d.join("cell.lock"), "999999999999\n").unwrap();
        let lock = InstanceLock::acquire(&d, "cell").unwrap();
        assert_eq!(InstanceLock::holder(&d, "cell"), Some(std::process::id()));
        drop(lock);
        std::fs::remove_dir_all(&d).unwrap();
    }
}
