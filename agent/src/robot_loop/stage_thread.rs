//! A synchronous stage on a thread of its own: inputs go in by a queue, whatever the stage
//! gives back comes out by another, and dropping it closes the queue and waits until the stage
//! has taken what was in it. SLAM, loop closure and reconstruction each wrap their stage's
//! `take` in one, and run the very same `take` inline in lockstep runs.

use super::stages::StageStopped;
use std::sync::mpsc::{self, Receiver, Sender, SyncSender, TryRecvError, TrySendError};
use std::thread::JoinHandle;

/// The input end of the queue: bounded (the sender may find it full) or not.
enum Queue<In> {
    Bounded(SyncSender<In>),
    Unbounded(Sender<In>),
}

/// A stage running on its own thread.
pub struct StageThread<In, Out> {
    to: Option<Queue<In>>,
    from: Receiver<Out>,
    thread: Option<JoinHandle<()>>,
    /// What the stage is, in the error once its thread has stopped (it panicked).
    stopped: StageStopped,
}

impl<In: Send + 'static, Out: Send + 'static> StageThread<In, Out> {
    /// Starts thread `name`, which hands each input to `take` and sends on what it gives back.
    /// `bound`: inputs that may wait before [`StageThread::try_send`] finds the queue full
    /// (`None`: no bound). `make` builds the stage on the thread itself.
    pub fn start<T, R>(
        name: &str,
        bound: Option<usize>,
        stopped: StageStopped,
        make: impl FnOnce() -> T + Send + 'static,
    ) -> Self
    where
        T: FnMut(In) -> R,
        R: IntoIterator<Item = Out>,
    {
        let (to, inputs) = match bound {
            Some(n) => {
                let (to, inputs) = mpsc::sync_channel(n);
                (Queue::Bounded(to), inputs)
            }
            None => {
                let (to, inputs) = mpsc::channel();
                (Queue::Unbounded(to), inputs)
            }
        };
        let (out, from) = mpsc::channel();
        let thread = std::thread::Builder::new()
            .name(name.into())
            .spawn(move || {
                let mut take = make();
                for input in inputs {
                    for result in take(input) {
                        if out.send(result).is_err() {
                            return;
                        }
                    }
                }
            })
            .expect("the system can start a thread");
        Self {
            to: Some(to),
            from,
            thread: Some(thread),
            stopped,
        }
    }

    /// Hands over an input, waiting for room in a bounded queue.
    pub fn send(&self, input: In) -> Result<(), StageStopped> {
        let sent = match self.to.as_ref().ok_or(self.stopped)? {
            Queue::Bounded(to) => to.send(input).is_ok(),
            Queue::Unbounded(to) => to.send(input).is_ok(),
        };
        sent.then_some(()).ok_or(self.stopped)
    }

    /// Hands over an input if there is room: `Ok(false)` if the bounded queue is full (the
    /// input is dropped).
    pub fn try_send(&self, input: In) -> Result<bool, StageStopped> {
        match self.to.as_ref().ok_or(self.stopped)? {
            Queue::Bounded(to) => match to.try_send(input) {
                Ok(()) => Ok(true),
                Err(TrySendError::Full(_)) => Ok(false),
                Err(TrySendError::Disconnected(_)) => Err(self.stopped),
            },
            Queue::Unbounded(to) => to.send(input).map(|()| true).map_err(|_| self.stopped),
        }
    }

    /// What the stage gave back since the last call, oldest first; an error once its thread
    /// has stopped and nothing it sent is left.
    pub fn results(&self) -> Result<Vec<Out>, StageStopped> {
        let mut out = Vec::new();
        loop {
            match self.from.try_recv() {
                Ok(item) => out.push(item),
                Err(TryRecvError::Empty) => return Ok(out),
                Err(TryRecvError::Disconnected) if out.is_empty() => return Err(self.stopped),
                Err(TryRecvError::Disconnected) => return Ok(out),
            }
        }
    }
}

impl<In, Out> StageThread<In, Out> {
    /// Closes the queue and waits until the thread has taken what was in it (what it gave back
    /// stays to be read); false if it panicked. Sending afterwards is an error.
    pub fn finish(&mut self) -> bool {
        self.to = None;
        self.thread
            .take()
            .is_none_or(|thread| thread.join().is_ok())
    }
}

impl<In, Out> Drop for StageThread<In, Out> {
    fn drop(&mut self) {
        self.finish();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const STOPPED: StageStopped = StageStopped("test stage");

    #[test]
    fn inputs_are_taken_in_order_and_dropping_waits_for_them() {
        let stage = StageThread::start("doubler", None, STOPPED, || |x: u32| Some(2 * x));
        for x in 0..100 {
            stage.send(x).unwrap();
        }
        let mut got = Vec::new();
        while got.len() < 100 {
            got.extend(stage.results().unwrap());
        }
        assert_eq!(got, (0..100).map(|x| 2 * x).collect::<Vec<_>>());
    }

    #[test]
    fn a_full_bounded_queue_is_reported_and_a_dead_stage_is_an_error() {
        let (release, wait) = mpsc::channel::<()>();
        let stage = StageThread::start("blocked", Some(1), STOPPED, move || {
            move |x: u32| {
                let _ = wait.recv();
                if x == 99 {
                    panic!("the stage fails");
                }
                Some(x)
            }
        });
        // One taken by the thread (waiting), one in the queue: the third finds it full.
        let mut accepted = 0;
        for x in 0..3 {
            if stage.try_send(x).unwrap() {
                accepted += 1;
            }
            std::thread::sleep(std::time::Duration::from_millis(50));
        }
        assert_eq!(accepted, 2);
        release.send(()).unwrap();
        release.send(()).unwrap();
        stage.send(99).unwrap();
        release.send(()).unwrap();
        let mut got = Vec::new();
        let verdict = loop {
            match stage.results() {
                Ok(r) => got.extend(r),
                Err(e) => break e,
            }
            std::thread::sleep(std::time::Duration::from_millis(10));
        };
        assert_eq!(got, vec![0, 1]);
        assert_eq!(verdict, STOPPED);
    }
}
