//! The queue between an async `ShmPublisher::send` and the thread that owns its ports.
//!
//! A bounded tokio channel costs a wake-up per message at high rates: the worker frees one
//! slot at a time, so a sender waiting for room is woken once per message, and the worker is
//! unparked for each message it was idle for (measured: about two context switches per
//! 64 KiB message). Here the worker takes everything queued in one go, so a sender waiting
//! for room is woken once per batch, and the worker is signalled only when it sleeps.

use std::collections::VecDeque;
use std::sync::{Arc, Condvar, Mutex, MutexGuard};

use tokio::sync::Notify;

struct State<T> {
    queue: VecDeque<T>,
    /// The worker sleeps on the condvar and must be signalled.
    worker_asleep: bool,
    /// The sender found the queue full and waits on `room`.
    sender_waiting: bool,
    sender_gone: bool,
    worker_gone: bool,
}

struct Shared<T> {
    state: Mutex<State<T>>,
    work: Condvar,
    room: Notify,
    capacity: usize,
}

impl<T> Shared<T> {
    fn lock(&self) -> MutexGuard<'_, State<T>> {
        // A panic while holding the lock cannot leave the queue inconsistent (every update
        // is a single push, swap or flag write), so a poisoned lock is still usable.
        self.state
            .lock()
            .unwrap_or_else(|poisoned| poisoned.into_inner())
    }
}

/// The async sending half.
pub struct Outbox<T> {
    shared: Arc<Shared<T>>,
}

/// The blocking receiving half, owned by the worker thread.
pub struct Inbox<T> {
    shared: Arc<Shared<T>>,
}

/// A queue holding at most `capacity` items between the two halves.
pub fn outbox<T>(capacity: usize) -> (Outbox<T>, Inbox<T>) {
    let shared = Arc::new(Shared {
        state: Mutex::new(State {
            queue: VecDeque::with_capacity(capacity),
            worker_asleep: false,
            sender_waiting: false,
            sender_gone: false,
            worker_gone: false,
        }),
        work: Condvar::new(),
        room: Notify::new(),
        capacity: capacity.max(1),
    });
    (
        Outbox {
            shared: shared.clone(),
        },
        Inbox { shared },
    )
}

impl<T> Outbox<T> {
    /// Queues `item`, waiting while the queue is full; gives it back once the worker is gone.
    pub async fn send(&self, item: T) -> Result<(), T> {
        let mut item = Some(item);
        loop {
            // Registered before the check, so a notification between the check and the
            // await is not lost.
            let room = self.shared.room.notified();
            tokio::pin!(room);
            room.as_mut().enable();
            {
                let mut state = self.shared.lock();
                if state.worker_gone {
                    return Err(item.take().expect("item is queued only once"));
                }
                if state.queue.len() < self.shared.capacity {
                    state
                        .queue
                        .push_back(item.take().expect("item is queued only once"));
                    let wake = std::mem::take(&mut state.worker_asleep);
                    drop(state);
                    if wake {
                        self.shared.work.notify_one();
                    }
                    return Ok(());
                }
                state.sender_waiting = true;
            }
            room.await;
        }
    }
}

impl<T> Drop for Outbox<T> {
    fn drop(&mut self) {
        self.shared.lock().sender_gone = true;
        self.shared.work.notify_one();
    }
}

impl<T> Inbox<T> {
    /// Moves everything queued into `batch` (which must be empty); false when nothing is
    /// queued.
    pub fn try_take_all(&self, batch: &mut VecDeque<T>) -> bool {
        let mut state = self.shared.lock();
        self.take_locked(&mut state, batch)
    }

    /// Like [`Inbox::try_take_all`], but sleeps until something is queued; false once the
    /// sender is gone and the queue is empty.
    pub fn take_all(&self, batch: &mut VecDeque<T>) -> bool {
        let mut state = self.shared.lock();
        loop {
            if self.take_locked(&mut state, batch) {
                return true;
            }
            if state.sender_gone {
                return false;
            }
            state.worker_asleep = true;
            state = self
                .shared
                .work
                .wait(state)
                .unwrap_or_else(|poisoned| poisoned.into_inner());
        }
    }

    fn take_locked(&self, state: &mut MutexGuard<'_, State<T>>, batch: &mut VecDeque<T>) -> bool {
        debug_assert!(batch.is_empty(), "the previous batch was not finished");
        if state.queue.is_empty() {
            return false;
        }
        // Swapping keeps both buffers' allocations: no allocation per batch.
        std::mem::swap(&mut state.queue, batch);
        state.worker_asleep = false;
        if std::mem::take(&mut state.sender_waiting) {
            self.shared.room.notify_one();
        }
        true
    }
}

impl<T> Drop for Inbox<T> {
    fn drop(&mut self) {
        let mut state = self.shared.lock();
        state.worker_gone = true;
        // Queued items are dropped with the queue; the sender learns of the failure on its
        // next send.
        state.queue.clear();
        drop(state);
        self.shared.room.notify_one();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Items arrive in order and complete, through waits on both sides.
    #[test]
    fn delivers_everything_in_order_with_backpressure() {
        let runtime = tokio::runtime::Builder::new_current_thread()
            .build()
            .unwrap();
        let (outbox, inbox) = outbox::<u64>(4);
        let worker = std::thread::spawn(move || {
            let mut received = Vec::new();
            let mut batch = VecDeque::new();
            while inbox.take_all(&mut batch) {
                received.extend(batch.drain(..));
                // A slow worker: the sender has to wait for room.
                std::thread::sleep(std::time::Duration::from_micros(200));
            }
            received
        });
        runtime.block_on(async {
            for item in 0..2000 {
                outbox.send(item).await.unwrap();
            }
        });
        drop(outbox);
        assert_eq!(worker.join().unwrap(), (0..2000).collect::<Vec<_>>());
    }

    /// A sender blocked on a full queue gets its item back when the worker goes away.
    #[test]
    fn a_gone_worker_fails_the_sender() {
        let runtime = tokio::runtime::Builder::new_current_thread()
            .build()
            .unwrap();
        let (outbox, inbox) = outbox::<u64>(1);
        let worker = std::thread::spawn(move || {
            std::thread::sleep(std::time::Duration::from_millis(50));
            drop(inbox);
        });
        let failed = runtime.block_on(async {
            outbox.send(1).await.unwrap();
            outbox.send(2).await
        });
        worker.join().unwrap();
        assert_eq!(failed, Err(2));
    }
}
