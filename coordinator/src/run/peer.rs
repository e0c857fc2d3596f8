//! A participant under supervision: a child process or (in-process mode) a thread.

use std::os::unix::process::ExitStatusExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// A supervised participant.
pub enum Peer {
    /// A child process.
    Process {
        /// Participant name for messages ("fluid-proc").
        name: String,
        /// The child.
        child: Child,
    },
    /// A process the user started by hand (`clogsim run --attach`): watched through the pid
    /// it announces in its `hello`, asked to stop but never killed.
    Attached {
        /// Participant name for messages.
        name: String,
        /// Its pid, once its `hello` told it.
        pid: Option<u32>,
    },
    /// A thread of this process (in-process mode).
    Thread {
        /// Participant name for messages.
        name: String,
        /// The thread; `None` once joined.
        handle: Option<JoinHandle<Result<(), String>>>,
        /// Asks the thread to stop.
        cancel: Arc<AtomicBool>,
    },
}

/// Describes how a process ended.
pub fn describe_exit(status: std::process::ExitStatus) -> String {
    if let Some(sig) = status.signal() {
        let name = match sig {
            libc::SIGKILL => "SIGKILL",
            libc::SIGTERM => "SIGTERM",
            libc::SIGINT => "SIGINT",
            libc::SIGSEGV => "SIGSEGV",
            libc::SIGABRT => "SIGABRT",
            libc::SIGBUS => "SIGBUS",
            _ => "signal",
        };
        format!("killed by signal {sig} ({name})")
    } else {
        match status.code() {
            Some(c) => format!("exited with status {c}"),
            None => "exited".to_owned(),
        }
    }
}

impl Peer {
    /// Starts `exe` with `args` as a supervised child (stdin closed, output inherited).
    ///
    /// Descriptors other than stdin/stdout/stderr are not inherited: the HDF5 library opens files
    /// without close-on-exec, and a child holding `results.h5` open would keep HDF5's file lock.
    pub fn spawn(name: &str, exe: &Path, args: &[String]) -> std::io::Result<Peer> {
        let mut command = command_without_inherited_descriptors(exe);
        command.args(args).stdin(Stdio::null());
        // Its own process group: a Ctrl-C in the terminal reaches only the coordinator, which
        // then checkpoints and stops the participants in order (they exit by themselves if the
        // coordinator dies: they watch its pid).
        std::os::unix::process::CommandExt::process_group(&mut command, 0);
        let child = command.spawn()?;
        Ok(Peer::Process {
            name: name.to_owned(),
            child,
        })
    }

    /// Runs `body` as a supervised thread; `body` receives the cancel flag.
    pub fn thread(
        name: &str,
        body: impl FnOnce(Arc<AtomicBool>) -> Result<(), String> + Send + 'static,
    ) -> Peer {
        let cancel = Arc::new(AtomicBool::new(false));
        let flag = cancel.clone();
        let handle = std::thread::Builder::new()
            .name(name.to_owned())
            .spawn(move || body(flag))
            .map_err(|e| e.to_string());
        match handle {
            Ok(h) => Peer::Thread {
                name: name.to_owned(),
                handle: Some(h),
                cancel,
            },
            Err(e) => {
                // Could not start a thread: represent it as an already-finished peer.
                let h = std::thread::spawn(move || Err(format!("could not start thread: {e}")));
                Peer::Thread {
                    name: name.to_owned(),
                    handle: Some(h),
                    cancel,
                }
            }
        }
    }

    /// A participant started by hand, not yet heard of.
    pub fn attached(name: &str) -> Peer {
        Peer::Attached {
            name: name.to_owned(),
            pid: None,
        }
    }

    /// Participant name.
    pub fn name(&self) -> &str {
        match self {
            Peer::Process { name, .. }
            | Peer::Thread { name, .. }
            | Peer::Attached { name, .. } => name,
        }
    }

    /// Process id (the coordinator's own for a thread, 0 for an attached participant that has
    /// not said hello).
    pub fn pid(&self) -> u32 {
        match self {
            Peer::Process { child, .. } => child.id(),
            Peer::Attached { pid, .. } => pid.unwrap_or(0),
            Peer::Thread { .. } => std::process::id(),
        }
    }

    /// Learns the pid of an attached participant (from its `hello`); no effect on others.
    pub fn set_attached_pid(&mut self, announced: u32) {
        if let Peer::Attached { pid, .. } = self {
            *pid = Some(announced);
        }
    }

    /// Whether the user started it (`--attach`).
    pub fn is_attached(&self) -> bool {
        matches!(self, Peer::Attached { .. })
    }

    /// `Some(description)` if the participant has ended.
    pub fn ended(&mut self) -> Option<String> {
        match self {
            Peer::Process { child, .. } => match child.try_wait() {
                Ok(Some(status)) => Some(describe_exit(status)),
                Ok(None) => None,
                Err(e) => Some(format!("cannot be waited for: {e}")),
            },
            Peer::Attached { pid, .. } => pid.filter(|&p| !process_alive(p)).map(|_| {
                "ended (a participant started by hand: its own terminal shows why)".to_owned()
            }),
            Peer::Thread { handle, .. } => {
                let finished = handle.as_ref().is_none_or(|h| h.is_finished());
                if !finished {
                    return None;
                }
                match handle.take().map(|h| h.join()) {
                    Some(Ok(Ok(()))) => Some("finished".into()),
                    Some(Ok(Err(e))) => Some(format!("failed: {e}")),
                    Some(Err(_)) => Some("panicked".into()),
                    None => Some("finished".into()),
                }
            }
        }
    }

    /// Waits up to `grace` for the participant to end by itself, then kills it (a thread is
    /// asked to stop). Returns how it ended.
    pub fn finish(&mut self, grace: Duration) -> String {
        let t = Instant::now();
        loop {
            if let Some(how) = self.ended() {
                return how;
            }
            if t.elapsed() > grace {
                break;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        self.kill();
        self.ended().unwrap_or_else(|| match self {
            Peer::Attached { .. } => "still running (started by hand, not killed)".into(),
            _ => "did not end".into(),
        })
    }

    /// Kills the process (SIGKILL, then reaps it) or cancels the thread.
    pub fn kill(&mut self) {
        match self {
            Peer::Process { child, .. } => {
                let _ = child.kill();
                let _ = child.wait();
            }
            Peer::Thread { cancel, handle, .. } => {
                cancel.store(true, Ordering::Relaxed);
                if let Some(h) = handle.take() {
                    let _ = h.join();
                }
            }
            // Not ours to kill: it was asked to stop, and exits when this process goes.
            Peer::Attached { .. } => {}
        }
    }
}

/// Whether process `pid` exists (signal 0 probes without sending anything).
pub fn process_alive(pid: u32) -> bool {
    let Ok(pid) = libc::pid_t::try_from(pid) else {
        return false;
    };
    // SAFETY: kill with signal 0 only checks that the process exists.
    let r = unsafe { libc::kill(pid, 0) };
    r == 0 || std::io::Error::last_os_error().raw_os_error() == Some(libc::EPERM)
}

/// A `Command` for `exe` whose child inherits only stdin, stdout and stderr. Use it for every
/// child started while HDF5 files may be open: the HDF5 library opens files without
/// close-on-exec, and a child holding such a descriptor keeps HDF5's lock on the file.
pub fn command_without_inherited_descriptors(exe: impl AsRef<std::ffi::OsStr>) -> Command {
    let mut command = Command::new(exe);
    // SAFETY: the closure runs between fork and exec and only makes async-signal-safe system
    // calls (`close_range`, `getrlimit`, `fcntl`).
    unsafe {
        std::os::unix::process::CommandExt::pre_exec(&mut command, || {
            mark_descriptors_close_on_exec();
            Ok(())
        });
    }
    command
}

/// Sets FD_CLOEXEC on every descriptor from 3 up: one `close_range(…, CLOSE_RANGE_CLOEXEC)`
/// call (Linux ≥ 5.11), else a loop up to the soft descriptor limit (capped).
fn mark_descriptors_close_on_exec() {
    const CLOSE_RANGE_CLOEXEC: libc::c_uint = 1 << 2;
    // SAFETY: plain system calls on integer descriptors and a valid pointer.
    unsafe {
        if libc::syscall(
            libc::SYS_close_range,
            3 as libc::c_uint,
            libc::c_uint::MAX,
            CLOSE_RANGE_CLOEXEC,
        ) == 0
        {
            return;
        }
        let mut limit = libc::rlimit {
            rlim_cur: 1024,
            rlim_max: 1024,
        };
        if libc::getrlimit(libc::RLIMIT_NOFILE, &mut limit) != 0 {
            limit.rlim_cur = 1024;
        }
        let top = limit.rlim_cur.min(65_536) as i32;
        for fd in 3..top {
            let flags = libc::fcntl(fd, libc::F_GETFD);
            if flags >= 0 && flags & libc::FD_CLOEXEC == 0 {
                libc::fcntl(fd, libc::F_SETFD, flags | libc::FD_CLOEXEC);
            }
        }
    }
}

impl Drop for Peer {
    /// No orphans: a participant still running when its supervisor goes is killed.
    fn drop(&mut self) {
        if self.ended().is_none() {
            self.kill();
        }
    }
}

/// Finds a participant executable `name`: `$env_var` if set, else next to the running
/// executable (or one level up, for test binaries in `target/*/deps`).
pub fn find_executable(name: &str, env_var: &str) -> Result<PathBuf, String> {
    if let Some(p) = std::env::var_os(env_var) {
        let p = PathBuf::from(p);
        return if p.is_file() {
            Ok(p)
        } else {
            Err(format!("{env_var}={} is not a file", p.display()))
        };
    }
    let exe = std::env::current_exe()
        .map_err(|e| format!("cannot locate the running executable: {e}"))?;
    let mut looked = Vec::new();
    let mut dir = exe.parent();
    for _ in 0..2 {
        let Some(d) = dir else { break };
        let candidate = d.join(name);
        if candidate.is_file() {
            return Ok(candidate);
        }
        looked.push(d.display().to_string());
        dir = d.parent();
    }
    Err(format!(
        "cannot find the `{name}` executable (looked in {}); build it with `cargo build --release --workspace`, or set {env_var}",
        looked.join(", ")
    ))
}

/// Finds the program of a scene's `[participants]` entry: a path containing `/` relative to
/// the current directory, a bare name on `PATH`.
pub fn find_program(program: &str, field: &str) -> Result<PathBuf, String> {
    if program.contains('/') {
        let p = PathBuf::from(program);
        return if p.is_file() {
            Ok(p)
        } else {
            Err(format!(
                "{field}: `{program}` is not a file (a path with `/` is taken relative to the directory clogsim runs in: {})",
                std::env::current_dir().map_or_else(|_| "?".into(), |d| d.display().to_string())
            ))
        };
    }
    let path = std::env::var_os("PATH").unwrap_or_default();
    std::env::split_paths(&path)
        .map(|d| d.join(program))
        .find(|c| c.is_file())
        .ok_or_else(|| {
            format!("{field}: `{program}` not found on PATH (give a path, e.g. ./{program})")
        })
}
