//! Locking shared by the threads of the running system (capture, link, GUI, tracker).

use std::sync::{Mutex, MutexGuard};

/// Locks `m`, taking the data over from a holder that panicked: the data is as that holder
/// left it, and serving it (a frame, a selection, a safety state) beats stopping the system.
pub(crate) fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}
