//! What the launcher hands to a new instance of a process: a restart, or a
//! hot swap's successor. One typed value, so the launcher knows no
//! process's private variables and a process reads what it was handed
//! through [`crate::ProcessContext::handover`].
//!
//! The value (TOML) travels in an anonymous in-memory file (`memfd`) the
//! child inherits; [`HANDOVER_FD_ENV`] names its descriptor. Not in an
//! environment variable: one variable holds at most 128 KiB on Linux, and a
//! swapped-in model (up to 1 MiB) or a long queue would make every restart
//! fail with E2BIG. The child reads at most [`MAX_HANDOVER_BYTES`].
//!
//! Which parts a process takes is declared in its config section
//! (`handover = ["motion"]`, `["model"]`).

use std::io::{Read, Seek, SeekFrom, Write};
use std::os::fd::{FromRawFd, OwnedFd, RawFd};
use std::sync::OnceLock;

use serde::{Deserialize, Serialize};

/// The environment variable that names the descriptor (a decimal number)
/// from which a new instance reads its [`Handover`] (TOML).
pub const HANDOVER_FD_ENV: &str = "SNAPCELL_HANDOVER_FD";

/// The most a hand-over may hold (a model of at most 1 MiB, a bounded queue).
pub const MAX_HANDOVER_BYTES: u64 = 4 << 20;

/// Everything a new instance is handed.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Handover {
    /// Model generation of this instance (0 at start, +1 per hot swap).
    #[serde(default)]
    pub generation: u32,
    /// The model swapped in (`handover = ["model"]`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub model: Option<ModelHandover>,
    /// Where the task sequence stood (`handover = ["motion"]`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub motion: Option<MotionHandover>,
}

/// A swapped-in model: its file and the text the launcher checked (so a
/// restart runs the same model even if the file changed or went away).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelHandover {
    /// Absolute path of the model file.
    pub path: String,
    /// Its text as checked.
    pub text: String,
}

/// The progress of the task sequence when the generator died.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MotionHandover {
    /// Index of the running primitive (config tasks first, then the queued).
    pub primitive: u32,
    /// Absolute paths of the DMP files queued at run time, in order.
    #[serde(default)]
    pub queued: Vec<String>,
}

impl Handover {
    /// Whether there is nothing to hand on.
    pub fn is_empty(&self) -> bool {
        *self == Handover::default()
    }

    /// Its text (TOML).
    pub fn to_text(&self) -> String {
        toml::to_string(self).expect("a Handover always serialises")
    }

    /// Parses its text.
    pub fn from_text(text: &str) -> Result<Self, String> {
        toml::from_str(text).map_err(|e| format!("hand-over (${HANDOVER_FD_ENV}): {}", e.message()))
    }

    /// Its text in a new anonymous in-memory file (close-on-exec: the
    /// launcher clears the flag in the child it is meant for).
    pub fn to_memfd(&self) -> std::io::Result<OwnedFd> {
        // SAFETY: a NUL-terminated name and valid flags.
        let fd = unsafe { libc::memfd_create(c"snapcell-handover".as_ptr(), libc::MFD_CLOEXEC) };
        if fd < 0 {
            return Err(std::io::Error::last_os_error());
        }
        // SAFETY: a fresh descriptor nobody else owns.
        let fd = unsafe { OwnedFd::from_raw_fd(fd) };
        let mut f = std::fs::File::from(fd);
        f.write_all(self.to_text().as_bytes())?;
        f.seek(SeekFrom::Start(0))?;
        Ok(f.into())
    }

    /// The hand-over of this process: read (once) from the descriptor
    /// [`HANDOVER_FD_ENV`] names, or empty without it.
    pub fn from_process_env() -> Result<Self, String> {
        static READ: OnceLock<Result<Handover, String>> = OnceLock::new();
        READ.get_or_init(|| match std::env::var(HANDOVER_FD_ENV) {
            Ok(n) => {
                let fd = n
                    .trim()
                    .parse::<RawFd>()
                    .map_err(|_| format!("${HANDOVER_FD_ENV} = '{n}' is not a file descriptor"))?;
                Self::from_text(&read_handover_fd(fd)?)
            }
            Err(_) => Ok(Self::default()),
        })
        .clone()
    }
}

/// Reads the hand-over from descriptor `fd`, which must be an open regular
/// file (the launcher's memfd, or a file given by hand: `3<h.toml`), and
/// closes it.
fn read_handover_fd(fd: RawFd) -> Result<String, String> {
    let what = format!("${HANDOVER_FD_ENV} = {fd}");
    // SAFETY: fstat of any number is safe; it only reports.
    let mut st: libc::stat = unsafe { core::mem::zeroed() };
    if fd < 0 || unsafe { libc::fstat(fd, &mut st) } != 0 {
        return Err(format!("{what}: {}", std::io::Error::last_os_error()));
    }
    if st.st_mode & libc::S_IFMT != libc::S_IFREG {
        return Err(format!("{what}: not a regular file"));
    }
    // SAFETY: an open descriptor handed to this process to read once.
    let mut f = unsafe { std::fs::File::from_raw_fd(fd) };
    let _ = f.seek(SeekFrom::Start(0));
    let mut text = String::new();
    (&mut f)
        .take(MAX_HANDOVER_BYTES + 1)
        .read_to_string(&mut text)
        .map_err(|e| format!("{what}: {e}"))?;
    if text.len() as u64 > MAX_HANDOVER_BYTES {
        return Err(format!("{what}: more than {MAX_HANDOVER_BYTES} bytes"));
    }
    Ok(text)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trips_and_names_the_variable_on_bad_text() {
        let h = Handover {
            generation: 3,
            model: Some(ModelHandover {
                path: "/m.toml".into(),
                text: "a = 1\n\"quoted\"".into(),
            }),
            motion: Some(MotionHandover {
                primitive: 2,
                queued: vec!["/a.json".into()],
            }),
        };
        assert_eq!(Handover::from_text(&h.to_text()).unwrap(), h);
        assert!(Handover::default().is_empty());
        assert_eq!(
            Handover::from_text(&Handover::default().to_text()).unwrap(),
            Handover::default()
        );
        let e = Handover::from_text("generation = 'x'").unwrap_err();
        assert!(e.starts_with("hand-over ($SNAPCELL_HANDOVER_FD)"), "{e}");
        let e = Handover::from_text("bogus = 1").unwrap_err();
        assert!(e.contains("bogus"), "{e}");
    }

    #[test]
    fn a_large_handover_travels_in_a_memfd_read_once() {
        // 600 KiB of model text: far more than one environment variable holds.
        let h = Handover {
            generation: 1,
            model: Some(ModelHandover {
                path: "/m.toml".into(),
                text: "w = 0.5\n".repeat(75_000),
            }),
            motion: None,
        };
        // The reader owns (and closes) the descriptor.
        let raw = std::os::fd::IntoRawFd::into_raw_fd(h.to_memfd().unwrap());
        let text = read_handover_fd(raw).unwrap();
        assert_eq!(Handover::from_text(&text).unwrap(), h);
    }

    #[test]
    fn a_descriptor_that_is_no_file_is_refused() {
        let mut fds = [0; 2];
        // SAFETY: a valid array for pipe(2).
        assert_eq!(unsafe { libc::pipe(fds.as_mut_ptr()) }, 0);
        let e = read_handover_fd(fds[0]).unwrap_err();
        assert!(e.ends_with("not a regular file"), "{e}");
        // SAFETY: closing the pipe this test made.
        unsafe {
            libc::close(fds[0]);
            libc::close(fds[1]);
        }
    }
}
