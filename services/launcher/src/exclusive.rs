//! One live pipeline per name and resource prefix: a launcher holds an
//! exclusive `flock` on a file named after both for as long as it lives.
//! The kernel releases it when the process ends, however it ends, so a
//! dead launcher never blocks the next one; two launchers started at the
//! same moment cannot both take it. The file holds the holder's pid, for
//! the message of the one refused. It is never removed (removing it could
//! let two launchers lock two different files of the same name).

use std::fs::File;
use std::io::{Read, Seek, Write};
use std::os::fd::AsRawFd;
use std::path::PathBuf;

/// The lock of a running pipeline, held until dropped.
#[derive(Debug)]
pub struct PipelineLock {
    _file: File,
    path: PathBuf,
}

impl PipelineLock {
    /// Whether this is the lock of `name` under `prefix`.
    pub fn is_of(&self, name: &str, prefix: &str) -> bool {
        self.path == lock_path(name, prefix)
    }
}

#[derive(Debug, thiserror::Error)]
pub enum LockError {
    #[error(
        "pipeline `{name}` (resource prefix {prefix}) is already running, launched by {}; give this one another name with --pipeline NAME (or another --ipc-prefix)",
        match .pid { Some(p) => format!("pid {p}"), None => "a process that is starting".into() }
    )]
    Taken {
        name: String,
        prefix: String,
        pid: Option<u32>,
    },
    #[error("the pipeline lock {path}: {why}")]
    Io { path: PathBuf, why: std::io::Error },
}

/// Where the lock of pipeline `name` under resource prefix `prefix` lives.
pub fn lock_path(name: &str, prefix: &str) -> PathBuf {
    std::env::temp_dir()
        .join("skelstream")
        .join(format!("{prefix}{name}.lock"))
}

/// Takes the lock of `name` under `prefix`, or says who holds it.
pub fn lock(name: &str, prefix: &str) -> Result<PipelineLock, LockError> {
    let path = lock_path(name, prefix);
    let io = |why| LockError::Io {
        path: path.clone(),
        why,
    };
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(io)?;
    }
    let mut file = std::fs::OpenOptions::new()
        .read(true)
        .write(true)
        .create(true)
        .truncate(false)
        .open(&path)
        .map_err(io)?;
    // SAFETY: flock on a descriptor this File owns.
    if unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) } != 0 {
        let e = std::io::Error::last_os_error();
        if e.raw_os_error() != Some(libc::EWOULDBLOCK) {
            return Err(io(e));
        }
        // The holder writes its pid just after it takes the lock: a
        // launcher started at the same moment may read before that, so it
        // reads again for a little while (bounded).
        let mut pid = None;
        for _ in 0..50 {
            let mut text = String::new();
            let _ = file.rewind();
            let _ = file.read_to_string(&mut text);
            pid = text.trim().parse().ok();
            if pid.is_some() {
                break;
            }
            std::thread::sleep(std::time::Duration::from_millis(10));
        }
        return Err(LockError::Taken {
            name: name.into(),
            prefix: prefix.into(),
            pid,
        });
    }
    file.set_len(0).map_err(io)?;
    file.rewind().map_err(io)?;
    writeln!(file, "{}", std::process::id()).map_err(io)?;
    Ok(PipelineLock { _file: file, path })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A second lock of the same name and prefix is refused with the
    /// holder's pid; another prefix or name is free; dropping releases.
    /// (flock locks belong to the open file, so a second open in the same
    /// process conflicts as another process's would.) Seen failing with
    /// the flock skipped and with the pid not written.
    #[test]
    fn one_holder_per_name_and_prefix() {
        let name = format!("locktest{}", std::process::id());
        let held = lock(&name, "pfx_").unwrap();
        match lock(&name, "pfx_") {
            Err(LockError::Taken { pid, .. }) => assert_eq!(pid, Some(std::process::id())),
            other => panic!("{other:?}"),
        }
        let other_prefix = lock(&name, "other_").unwrap();
        let other_name = lock(&format!("{name}b"), "pfx_").unwrap();
        drop(held);
        let again = lock(&name, "pfx_").unwrap();
        drop((again, other_prefix, other_name));
    }
}
