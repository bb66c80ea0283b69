//! The cell's own directory: where every iceoryx2 file that is not in
//! `/dev/shm` lives (node and service descriptions, event sockets, node
//! monitors), and the instance locks ([`crate::instance_lock`]).
//!
//! iceoryx2's default root, `/tmp/iceoryx2`, is shared by every user of the
//! machine and reused without a look at its owner or mode; anyone who can
//! write to it can plant or remove a cell's files. The cell uses
//! `/tmp/snapcell-<euid>` instead (or the directory `SNAPCELL_RUN_DIR`
//! names, for tests and for machines where `/tmp` is not the place), and
//! trusts it only when it is a real directory (not a symlink), owned by the
//! effective user and not writable by group or others. Absent, it is
//! created with mode 0700.
//!
//! `/dev/shm` cannot be private, so before a launcher starts an instance,
//! [`check_shm`] refuses when a file with the instance's prefix there
//! belongs to another user.
//!
//! Every process of a cell (the launcher, its children, `snapcell
//! status/ctl/console`, the bench) finds the directory the same way; the
//! launcher also hands its own choice on to its children in
//! [`RUN_DIR_ENV`].

use std::fs;
use std::os::unix::fs::{DirBuilderExt, MetadataExt, PermissionsExt};
use std::path::{Path, PathBuf};

/// The environment variable that overrides the cell directory (an absolute
/// path; keep it short: iceoryx2's event sockets live below it and a Unix
/// socket path has at most 107 bytes).
pub const RUN_DIR_ENV: &str = "SNAPCELL_RUN_DIR";

/// The folder of `/dev/shm`-style shared memory on Linux.
pub const SHM_DIR: &str = "/dev/shm";

/// The longest path of a Unix socket (`sun_path` holds 108 bytes with the
/// terminating NUL).
pub const SOCKET_PATH_MAX: usize = 107;

/// What an iceoryx2 event socket's name adds to the instance prefix (which
/// ends in `_`): a unique id of up to 39 digits (a u128), `.event`.
const EVENT_NAME_EXTRA: usize = 39 + 6;

/// Why the cell directory (or a shared-memory file) cannot be trusted.
#[derive(Debug, thiserror::Error)]
pub enum CellDirError {
    /// `SNAPCELL_RUN_DIR` is not an absolute path.
    #[error(
        "{RUN_DIR_ENV}='{0}' is not an absolute path; set it to an absolute directory or unset it (default /tmp/snapcell-<euid>)"
    )]
    NotAbsolute(String),
    /// Something other than a directory (a symlink, a file) is in its place.
    #[error(
        "cell directory {path} is a {kind}, not a directory (owner uid {uid}, mode {mode:04o}); refusing to use it: remove it (`rm {path}`) or set {RUN_DIR_ENV} to a directory of your own"
    )]
    NotADirectory {
        /// The path.
        path: String,
        /// What is there ("symlink", "file", ...).
        kind: &'static str,
        /// Its owner.
        uid: u32,
        /// Its permission bits.
        mode: u32,
    },
    /// The directory belongs to another user.
    #[error(
        "cell directory {path} is owned by uid {uid}, not by this user (uid {euid}), mode {mode:04o}; refusing to use it: remove it (as its owner or root: `rm -r {path}`) or set {RUN_DIR_ENV} to a directory of your own"
    )]
    ForeignOwner {
        /// The path.
        path: String,
        /// Its owner.
        uid: u32,
        /// The effective uid of this process.
        euid: u32,
        /// Its permission bits.
        mode: u32,
    },
    /// Group or others may write into the directory.
    #[error(
        "cell directory {path} (owner uid {uid}) has mode {mode:04o}: writable by group or others; refusing to use it: `chmod 700 {path}` (or remove it)"
    )]
    Writable {
        /// The path.
        path: String,
        /// Its owner.
        uid: u32,
        /// Its permission bits.
        mode: u32,
    },
    /// A shared-memory file of the instance belongs to another user.
    #[error(
        "shared-memory file {path} of instance '{instance}' is owned by uid {uid}, not by this user (uid {euid}); another user may have planted it: refusing to start; remove it (as its owner or root: `rm {path}`) or use another --instance"
    )]
    ForeignShm {
        /// The file.
        path: String,
        /// The instance.
        instance: String,
        /// Its owner.
        uid: u32,
        /// The effective uid of this process.
        euid: u32,
    },
    /// The directory's path leaves no room for iceoryx2's event sockets.
    #[error(
        "cell directory {path} is too long for instance '{instance}': iceoryx2's event sockets below it would need up to {need} bytes, a Unix socket path has at most {SOCKET_PATH_MAX}; set {RUN_DIR_ENV} to a shorter path (or use a shorter instance name)"
    )]
    TooLong {
        /// The path.
        path: String,
        /// The instance.
        instance: String,
        /// The longest socket path the instance may need.
        need: usize,
    },
    /// The directory could not be created or looked at.
    #[error("cell directory {path}: {source}")]
    Io {
        /// The path.
        path: String,
        /// The OS error.
        source: std::io::Error,
    },
}

/// The effective uid of this process.
pub fn euid() -> u32 {
    // SAFETY: geteuid cannot fail.
    unsafe { libc::geteuid() }
}

/// The cell directory of this process, not checked: `SNAPCELL_RUN_DIR` if
/// set (and not empty), else `/tmp/snapcell-<euid>`.
pub fn path() -> PathBuf {
    match std::env::var_os(RUN_DIR_ENV) {
        Some(p) if !p.is_empty() => PathBuf::from(p),
        _ => PathBuf::from(format!("/tmp/snapcell-{}", euid())),
    }
}

/// The cell directory, created with mode 0700 if absent and checked:
/// refused unless it is a directory (not a symlink) owned by the effective
/// user and not writable by group or others.
pub fn ensure() -> Result<PathBuf, CellDirError> {
    let dir = path();
    ensure_at(&dir, euid())?;
    Ok(dir)
}

/// [`ensure`] for the directory `dir` and the owner `euid`.
pub fn ensure_at(dir: &Path, euid: u32) -> Result<(), CellDirError> {
    let shown = dir.display().to_string();
    if !dir.is_absolute() {
        return Err(CellDirError::NotAbsolute(shown));
    }
    let io = |source| CellDirError::Io {
        path: shown.clone(),
        source,
    };
    match fs::DirBuilder::new().mode(0o700).create(dir) {
        Ok(()) => {
            // The umask may have taken bits away; never more than 0700.
            fs::set_permissions(dir, fs::Permissions::from_mode(0o700)).map_err(io)?;
        }
        Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {}
        Err(e) => return Err(io(e)),
    }
    // Whatever is there now (created by us or not) is judged without
    // following a symlink.
    let meta = fs::symlink_metadata(dir).map_err(io)?;
    check_meta(&shown, &meta, euid)
}

/// Judges the metadata of a would-be cell directory.
fn check_meta(path: &str, meta: &fs::Metadata, euid: u32) -> Result<(), CellDirError> {
    let (uid, mode) = (meta.uid(), meta.mode() & 0o7777);
    let ft = meta.file_type();
    if !ft.is_dir() {
        let kind = if ft.is_symlink() {
            "symlink"
        } else if ft.is_file() {
            "regular file"
        } else {
            "special file"
        };
        return Err(CellDirError::NotADirectory {
            path: path.into(),
            kind,
            uid,
            mode,
        });
    }
    if uid != euid {
        return Err(CellDirError::ForeignOwner {
            path: path.into(),
            uid,
            euid,
            mode,
        });
    }
    if mode & 0o022 != 0 {
        return Err(CellDirError::Writable {
            path: path.into(),
            uid,
            mode,
        });
    }
    Ok(())
}

/// Refuses a cell directory whose path leaves no room for the event
/// sockets of `instance` (iceoryx2 would fail later with no word of why).
pub fn check_socket_room(dir: &Path, instance: &str) -> Result<(), CellDirError> {
    let prefix = shared_types::services::file_prefix(instance);
    let dir_len =
        dir.as_os_str().len() + usize::from(!dir.as_os_str().as_encoded_bytes().ends_with(b"/"));
    let need = dir_len + prefix.len() + EVENT_NAME_EXTRA;
    if need > SOCKET_PATH_MAX {
        return Err(CellDirError::TooLong {
            path: dir.display().to_string(),
            instance: instance.into(),
            need,
        });
    }
    Ok(())
}

/// Refuses when a file of `instance` in `/dev/shm` (its name starts with
/// the instance's file prefix) is owned by another user than this one.
pub fn check_shm(instance: &str) -> Result<(), CellDirError> {
    check_shm_in(Path::new(SHM_DIR), instance, euid())
}

/// [`check_shm`] in the folder `shm` for the owner `euid`.
pub fn check_shm_in(shm: &Path, instance: &str, euid: u32) -> Result<(), CellDirError> {
    let prefix = shared_types::services::file_prefix(instance);
    let entries = match fs::read_dir(shm) {
        Ok(e) => e,
        // No /dev/shm, nothing planted in it.
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(()),
        Err(source) => {
            return Err(CellDirError::Io {
                path: shm.display().to_string(),
                source,
            });
        }
    };
    let mut foreign: Vec<(String, u32)> = entries
        .filter_map(Result::ok)
        .filter(|e| {
            e.file_name()
                .as_encoded_bytes()
                .starts_with(prefix.as_bytes())
        })
        .filter_map(|e| {
            // A file that vanished meanwhile is no threat.
            let meta = fs::symlink_metadata(e.path()).ok()?;
            (meta.uid() != euid).then(|| (e.path().display().to_string(), meta.uid()))
        })
        .collect();
    foreign.sort();
    match foreign.into_iter().next() {
        Some((path, uid)) => Err(CellDirError::ForeignShm {
            path,
            instance: instance.into(),
            uid,
            euid,
        }),
        None => Ok(()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(tag: &str) -> PathBuf {
        let p = std::env::temp_dir().join(format!("snapcell-celldir-{tag}-{}", std::process::id()));
        let _ = fs::remove_dir_all(&p);
        let _ = fs::remove_file(&p);
        p
    }

    #[test]
    fn creates_a_private_directory() {
        let d = scratch("new");
        ensure_at(&d, euid()).unwrap();
        let m = fs::symlink_metadata(&d).unwrap();
        assert!(m.is_dir());
        assert_eq!(m.mode() & 0o7777, 0o700);
        assert_eq!(m.uid(), euid());
        // A second look accepts it as it is.
        ensure_at(&d, euid()).unwrap();
        fs::remove_dir(&d).unwrap();
    }

    #[test]
    fn refuses_a_writable_directory() {
        let d = scratch("w");
        fs::create_dir(&d).unwrap();
        for mode in [0o777, 0o720, 0o702, 0o1777] {
            fs::set_permissions(&d, fs::Permissions::from_mode(mode)).unwrap();
            let e = ensure_at(&d, euid()).unwrap_err();
            assert!(matches!(e, CellDirError::Writable { mode: m, .. } if m == mode));
            let text = e.to_string();
            assert!(text.contains(&d.display().to_string()), "{text}");
            assert!(text.contains(&format!("{mode:04o}")), "{text}");
        }
        // Readable by others is fine; writable is not.
        fs::set_permissions(&d, fs::Permissions::from_mode(0o755)).unwrap();
        ensure_at(&d, euid()).unwrap();
        fs::remove_dir(&d).unwrap();
    }

    #[test]
    fn refuses_another_owner() {
        let d = scratch("o");
        fs::create_dir(&d).unwrap();
        // The directory is ours; judged as if we were someone else.
        let other = euid() + 1;
        let e = ensure_at(&d, other).unwrap_err();
        match &e {
            CellDirError::ForeignOwner { uid, euid: me, .. } => {
                assert_eq!((*uid, *me), (euid(), other));
            }
            e => panic!("{e:?}"),
        }
        assert!(e.to_string().contains(&d.display().to_string()));
        fs::remove_dir(&d).unwrap();
    }

    #[test]
    fn refuses_a_symlink_and_a_file() {
        let target = scratch("target");
        fs::create_dir(&target).unwrap();
        fs::set_permissions(&target, fs::Permissions::from_mode(0o700)).unwrap();
        let link = scratch("link");
        std::os::unix::fs::symlink(&target, &link).unwrap();
        // A symlink to a perfectly good directory is still refused.
        let e = ensure_at(&link, euid()).unwrap_err();
        assert!(
            matches!(
                e,
                CellDirError::NotADirectory {
                    kind: "symlink",
                    ..
                }
            ),
            "{e:?}"
        );
        assert!(e.to_string().contains(&link.display().to_string()));
        fs::remove_file(&link).unwrap();
        fs::remove_dir(&target).unwrap();
        let file = scratch("file");
        fs::write(&file, "x").unwrap();
        assert!(matches!(
            ensure_at(&file, euid()),
            Err(CellDirError::NotADirectory {
                kind: "regular file",
                ..
            })
        ));
        fs::remove_file(&file).unwrap();
    }

    #[test]
    fn leaves_room_for_the_event_sockets() {
        // The default directory of uid 0 to 9999 holds the longest
        // instance name (32).
        let longest = "a".repeat(32);
        check_socket_room(Path::new("/tmp/snapcell-9999"), &longest).unwrap();
        check_socket_room(Path::new("/tmp/snapcell-0/"), &longest).unwrap();
        let long = PathBuf::from(format!("/tmp/{}", "x".repeat(40)));
        check_socket_room(&long, "cell").unwrap();
        let e = check_socket_room(&long, &longest).unwrap_err();
        assert!(matches!(e, CellDirError::TooLong { need, .. } if need > SOCKET_PATH_MAX));
        assert!(e.to_string().contains(&long.display().to_string()));
    }

    #[test]
    fn refuses_a_relative_path() {
        assert!(matches!(
            ensure_at(Path::new("run"), euid()),
            Err(CellDirError::NotAbsolute(_))
        ));
    }

    #[test]
    fn foreign_shared_memory_files() {
        let shm = scratch("shm");
        fs::create_dir(&shm).unwrap();
        let mine = shm.join("snapcell_cell-a_1234.data");
        fs::write(&mine, "").unwrap();
        fs::write(shm.join("snapcell_other_1.data"), "").unwrap();
        // Ours: fine.
        check_shm_in(&shm, "cell-a", euid()).unwrap();
        // Judged as another user: the instance's file is named, the other
        // instance's is not looked at.
        let e = check_shm_in(&shm, "cell-a", euid() + 1).unwrap_err();
        match &e {
            CellDirError::ForeignShm { path, uid, .. } => {
                assert_eq!(path, &mine.display().to_string());
                assert_eq!(*uid, euid());
            }
            e => panic!("{e:?}"),
        }
        check_shm_in(&shm, "cell-b", euid() + 1).unwrap();
        fs::remove_dir_all(&shm).unwrap();
    }
}
