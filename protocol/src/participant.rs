//! Pieces every participant's loop needs: its control channel to the coordinator
//! ([`ControlLink`]), noticing that the coordinator is gone, and waiting for the scene of the
//! handshake (blocking on a wake-up event, never spinning).

mod control_link;

pub use control_link::{ControlError, ControlLink};

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use iceoryx2::port::listener::Listener;
use iceoryx2::port::subscriber::Subscriber;

use crate::messages::{Header, HeaderError, MessageKind};

/// How a participant is run: which run it joins, its threads, and how it notices that the
/// coordinator is gone (the command line of a participant process, or what an in-process
/// coordinator passes to a participant thread).
#[derive(Debug, Clone)]
pub struct ParticipantOptions {
    /// Run id to join (`--run-id`, 16 hex digits).
    pub run_id: u64,
    /// Compute threads (0 = all cores; `--threads`).
    pub threads: usize,
    /// Exit when this process (the coordinator) is gone (`--coordinator-pid`).
    pub coordinator_pid: Option<u32>,
    /// Give up if no scene arrives within this time.
    pub startup_timeout: Duration,
    /// Set by an in-process coordinator to stop the participant.
    pub cancel: Option<Arc<AtomicBool>>,
}

impl ParticipantOptions {
    /// How this participant notices that its coordinator is gone.
    pub fn liveness(&self) -> Liveness {
        Liveness {
            coordinator_pid: self.coordinator_pid,
            cancel: self.cancel.clone(),
        }
    }
}

/// How a participant notices that its coordinator is gone.
#[derive(Debug, Clone, Default)]
pub struct Liveness {
    /// The coordinator's process id (a participant started as a child process).
    pub coordinator_pid: Option<u32>,
    /// Set by an in-process coordinator to stop the participant (a participant thread).
    pub cancel: Option<Arc<AtomicBool>>,
}

impl Liveness {
    /// `Err` with the reason when the coordinator cancelled the participant or its process ended.
    pub fn check(&self) -> Result<(), String> {
        if let Some(c) = &self.cancel
            && c.load(Ordering::Relaxed)
        {
            return Err("cancelled by the coordinator".into());
        }
        if let Some(pid) = self.coordinator_pid
            && !std::path::Path::new(&format!("/proc/{pid}")).exists()
        {
            return Err(format!("the coordinator (pid {pid}) is gone"));
        }
        Ok(())
    }
}

/// Why no scene was received.
#[derive(Debug, thiserror::Error)]
pub enum SceneWaitError {
    /// An iceoryx2 call failed.
    #[error("scene service: {0}")]
    Iceoryx(String),
    /// The scene message failed its header check.
    #[error("bad scene message: {0}")]
    Header(#[from] HeaderError),
    /// The coordinator is gone, or sent nothing in time.
    #[error("{0}")]
    Coordinator(String),
}

/// Waits (blocking on `wake`, checking `liveness` every 200 ms) for the scene text of run
/// `run_id`; gives up after `timeout`.
pub fn receive_scene<S: iceoryx2::service::Service>(
    scene: &Subscriber<S, [u8], Header>,
    wake: &Listener<S>,
    run_id: u64,
    timeout: Duration,
    liveness: &Liveness,
) -> Result<String, SceneWaitError> {
    let started = Instant::now();
    loop {
        wait_for_wake(wake, Duration::from_millis(200))
            .map_err(|e| SceneWaitError::Iceoryx(format!("wait: {e:?}")))?;
        if let Some(sample) = scene
            .receive()
            .map_err(|e| SceneWaitError::Iceoryx(format!("receive: {e:?}")))?
        {
            sample.user_header().check(MessageKind::Scene, run_id)?;
            return Ok(String::from_utf8_lossy(sample.payload()).into_owned());
        }
        liveness.check().map_err(SceneWaitError::Coordinator)?;
        if started.elapsed() > timeout {
            return Err(SceneWaitError::Coordinator(format!(
                "no scene received within {:.0} s",
                timeout.as_secs_f64()
            )));
        }
    }
}

/// Blocks on `listener` until a wake-up or `timeout`; a signal that interrupts the wait (EINTR,
/// e.g. Ctrl-C handled by the coordinator) counts as a spurious wake-up, not an error — every
/// caller re-checks its state after waiting. A zero `timeout` only collects the wake-ups that
/// are there and returns (iceoryx2 0.10's `timed_wait` with a zero timeout never returns).
pub fn wait_for_wake<S: iceoryx2::service::Service>(
    listener: &iceoryx2::port::listener::Listener<S>,
    timeout: std::time::Duration,
) -> Result<(), iceoryx2::port::listener::ListenerWaitError> {
    let waited = if timeout.is_zero() {
        listener.try_wait(|_| {})
    } else {
        listener.timed_wait(|_| {}, timeout)
    };
    match waited {
        Ok(_) | Err(iceoryx2::port::listener::ListenerWaitError::InterruptSignal) => Ok(()),
        Err(e) => Err(e),
    }
}

/// The checkpoint file a participant of `role` saves to and restores from, and the hash of the
/// scene text it must match (docs/PROTOCOL.md, "Checkpoint and restore").
#[derive(Debug, Clone, PartialEq)]
pub struct CheckpointTarget {
    /// `<run.output>/checkpoint/<role>.ckpt`.
    pub path: std::path::PathBuf,
    /// [`crate::checkpoint::scene_hash`] of the scene text received in the handshake.
    pub scene_hash: u64,
}

impl CheckpointTarget {
    /// The target of a `Checkpoint` or `Restore` command for a participant of `role` running
    /// `scene` (parsed from `scene_text`); `Err` with the reason when the scene names no
    /// `run.output` directory.
    pub fn of(
        scene: &crate::scene::Scene,
        scene_text: &str,
        role: &str,
    ) -> Result<CheckpointTarget, String> {
        let output = scene.run.output.as_deref().ok_or_else(|| {
            "checkpoint or restore asked, but the scene names no run.output directory".to_owned()
        })?;
        Ok(CheckpointTarget {
            path: crate::messages::checkpoint_path(output, role),
            scene_hash: crate::checkpoint::scene_hash(scene_text),
        })
    }

    /// Before a save: checks that the participant (`who`, e.g. "the fluid") is at the step the
    /// command names, and creates the checkpoint directory.
    pub fn prepare_save(&self, asked: u64, at: u64, who: &str) -> Result<(), String> {
        if asked != at {
            return Err(format!(
                "checkpoint asked at step {asked}, but {who} is at step {at}"
            ));
        }
        if let Some(dir) = self.path.parent() {
            std::fs::create_dir_all(dir).map_err(|e| format!("creating {}: {e}", dir.display()))?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::parse_scene;

    #[test]
    fn the_checkpoint_target_lies_under_run_output_and_a_save_checks_the_step() {
        let dir = std::env::temp_dir().join(format!("clogsim-target-{}", std::process::id()));
        let text = format!(
            "[geometry]\nlength = 8\nwidth = 4\nheight = 4\n[fluid]\ntau = 1.0\nbody_force = [0.0, 0.0, 1e-6]\n\
             [run]\nsteps = 1\noutput = {:?}\n",
            dir.display().to_string()
        );
        let scene = parse_scene(&text, "test", "test", &[]).expect("a valid scene");
        let t = CheckpointTarget::of(&scene, &text, "fluid").expect("run.output is set");
        assert_eq!(t.path, dir.join("checkpoint").join("fluid.ckpt"));
        assert_eq!(t.scene_hash, crate::checkpoint::scene_hash(&text));
        let e = t.prepare_save(10, 9, "the fluid").unwrap_err();
        assert_eq!(e, "checkpoint asked at step 10, but the fluid is at step 9");
        assert!(
            !dir.exists(),
            "a refused save must not create the directory"
        );
        t.prepare_save(10, 10, "the fluid").expect("same step");
        assert!(dir.join("checkpoint").is_dir());
        std::fs::remove_dir_all(&dir).expect("cleanup");

        let bare = "[geometry]\nlength = 8\nwidth = 4\nheight = 4\n[fluid]\ntau = 1.0\nbody_force = [0.0, 0.0, 1e-6]\n\
                    [run]\nsteps = 1\n";
        let scene = parse_scene(bare, "test", "test", &[]).expect("a valid scene");
        let e = CheckpointTarget::of(&scene, bare, "fluid").unwrap_err();
        assert!(e.contains("no run.output"), "{e}");
    }
}
