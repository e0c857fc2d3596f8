//! Pieces every participant's loop needs: noticing that the coordinator is gone, and waiting
//! for the scene of the handshake (blocking on a wake-up event, never spinning).

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use iceoryx2::port::listener::Listener;
use iceoryx2::port::subscriber::Subscriber;

use crate::messages::{Header, HeaderError, MessageKind};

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
/// caller re-checks its state after waiting.
pub fn wait_for_wake<S: iceoryx2::service::Service>(
    listener: &iceoryx2::port::listener::Listener<S>,
    timeout: std::time::Duration,
) -> Result<(), iceoryx2::port::listener::ListenerWaitError> {
    match listener.timed_wait(|_| {}, timeout) {
        Ok(_) | Err(iceoryx2::port::listener::ListenerWaitError::InterruptSignal) => Ok(()),
        Err(e) => Err(e),
    }
}
