//! Event-based waiting with deadlines (docs/design.md: "Waiting is by iceoryx2 events, never by
//! spinning"; NOTES traps 5 and 6).

use crate::TransportError;
use crate::services::{Endpoint, Svc, Wake};
use iceoryx2::port::listener::{Listener, ListenerWaitError};
use iceoryx2::port::notifier::Notifier;
use std::time::{Duration, Instant};

/// Longest single block on the listener, so that liveness checks (a child that died, a
/// termination signal) run at least this often.
const SLICE: Duration = Duration::from_millis(50);

/// The listener a process blocks on; create it before the ports that let peers detect the
/// process (NOTES trap 6).
pub struct Waiter {
    listener: Listener<Svc>,
}

impl std::fmt::Debug for Waiter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Waiter")
    }
}

impl Waiter {
    pub fn new(endpoint: &Endpoint, who: Wake) -> Result<Self, TransportError> {
        let listener = endpoint
            .wake_service(who)?
            .listener_builder()
            .create()
            .map_err(|e| TransportError::ipc("create listener", e))?;
        Ok(Self { listener })
    }

    /// Calls `poll` until it yields a value. Between polls, blocks on the listener (at most
    /// [`SLICE`] at a time, so that `check` — peer liveness, signals — runs regularly).
    /// Spurious wake-ups are harmless: the deadline is re-checked every round.
    pub fn until<T>(
        &self,
        what: &str,
        timeout: Duration,
        mut poll: impl FnMut() -> Result<Option<T>, TransportError>,
        mut check: impl FnMut() -> Result<(), TransportError>,
    ) -> Result<T, TransportError> {
        let start = Instant::now();
        loop {
            if let Some(v) = poll()? {
                return Ok(v);
            }
            check()?;
            let waited = start.elapsed();
            if waited >= timeout {
                return Err(TransportError::Timeout { what: what.to_string(), waited });
            }
            let block = SLICE.min(timeout - waited);
            self.listener.timed_wait(|_| {}, block).map_err(|e| match e {
                // SIGINT or SIGTERM arrived during the wait: the caller's clean stop
                ListenerWaitError::InterruptSignal => TransportError::Interrupted,
                e => TransportError::ipc("listener wait", e),
            })?;
        }
    }
}

/// Wakes one process.
pub struct Waker {
    notifier: Notifier<Svc>,
}

impl std::fmt::Debug for Waker {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Waker")
    }
}

impl Waker {
    pub fn new(endpoint: &Endpoint, who: Wake) -> Result<Self, TransportError> {
        let notifier = endpoint
            .wake_service(who)?
            .notifier_builder()
            .create()
            .map_err(|e| TransportError::ipc("create notifier", e))?;
        Ok(Self { notifier })
    }

    pub fn wake(&self) -> Result<(), TransportError> {
        self.notifier.notify().map(|_| ()).map_err(|e| TransportError::ipc("notify", e))
    }
}
