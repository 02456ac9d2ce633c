//! Frames in flight: several instances of one graph, fed in order and read back in order.

use std::collections::VecDeque;
use std::sync::Arc;

use crossbeam_channel::Receiver;

use crate::exec::{Executor, Graph, Instance};
use crate::{GraphError, KernelError};

type Feed<I> = Box<dyn Fn(&Instance, I) -> Result<(), KernelError> + Send>;
type Collect<O> = Box<dyn Fn(&Instance) -> Result<O, KernelError> + Send>;

struct InFlight {
    frame: u64,
    instance: Arc<Instance>,
    done: Receiver<Result<(), GraphError>>,
}

/// What [`Pipeline::offer`] did with a frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Offer {
    /// It started at once.
    Started,
    /// Every instance is busy: it waits, and starts when one frees.
    Waiting,
    /// Every instance is busy and a frame was already waiting: that older frame was dropped.
    ReplacedWaiting,
}

/// Up to `depth` frames of one graph in flight. [`Pipeline::enqueue`] blocks while all instances
/// are busy (backpressure); [`Pipeline::dequeue`] returns outputs in input order. In real-time use,
/// [`Pipeline::offer`] never blocks: the newest frame waits and an older waiting one is dropped.
pub struct Pipeline<I, O> {
    graph: Arc<Graph>,
    executor: Executor,
    free: Vec<Arc<Instance>>,
    in_flight: VecDeque<InFlight>,
    ready: VecDeque<Result<O, GraphError>>,
    waiting: Option<I>,
    feed: Feed<I>,
    collect: Collect<O>,
    next_frame: u64,
    dropped: u64,
}

impl<I, O> Pipeline<I, O> {
    /// A pipeline of `depth` instances of `graph` run by `executor`. `feed` writes a frame's input
    /// into an instance, `collect` reads its output back.
    pub fn new(
        graph: Arc<Graph>,
        executor: Executor,
        depth: usize,
        feed: impl Fn(&Instance, I) -> Result<(), KernelError> + Send + 'static,
        collect: impl Fn(&Instance) -> Result<O, KernelError> + Send + 'static,
    ) -> Self {
        let free = (0..depth.max(1)).map(|_| Arc::new(graph.instance())).collect();
        Self {
            graph,
            executor,
            free,
            in_flight: VecDeque::new(),
            ready: VecDeque::new(),
            waiting: None,
            feed: Box::new(feed),
            collect: Box::new(collect),
            next_frame: 0,
            dropped: 0,
        }
    }

    /// The executor (and through it the profiler).
    pub fn executor(&self) -> &Executor {
        &self.executor
    }

    /// Frames dropped by [`Pipeline::offer`] so far.
    pub fn dropped(&self) -> u64 {
        self.dropped
    }

    /// Frames started and not yet returned by [`Pipeline::dequeue`].
    pub fn in_flight(&self) -> usize {
        self.in_flight.len() + self.ready.len()
    }

    fn start(&mut self, instance: Arc<Instance>, input: I) {
        let frame = self.next_frame;
        self.next_frame += 1;
        let done = match (self.feed)(&instance, input) {
            Ok(()) => self.executor.submit(&self.graph, &instance, frame),
            Err(source) => {
                // The failure takes the frame's place in line, so outputs stay in input order.
                let (tx, rx) = crossbeam_channel::bounded(1);
                let _ = tx.send(Err(GraphError::NodeFailed { node: "input".into(), source }));
                rx
            }
        };
        self.in_flight.push_back(InFlight { frame, instance, done });
    }

    /// Completes the oldest run: waits for it when `block`, else only if it is done.
    fn complete_oldest(&mut self, block: bool) -> bool {
        let Some(oldest) = self.in_flight.front() else { return false };
        let result = if block {
            oldest.done.recv().unwrap_or(Err(GraphError::Thread("the executor stopped".into())))
        } else {
            match oldest.done.try_recv() {
                Ok(r) => r,
                Err(_) => return false,
            }
        };
        let Some(done) = self.in_flight.pop_front() else { return false };
        let output = result.and_then(|()| {
            (self.collect)(&done.instance).map_err(|source| GraphError::NodeFailed {
                node: format!("output of frame {}", done.frame),
                source,
            })
        });
        self.ready.push_back(output);
        self.free.push(done.instance);
        if self.waiting.is_some()
            && let Some(instance) = self.free.pop()
            && let Some(input) = self.waiting.take()
        {
            self.start(instance, input);
        }
        true
    }

    /// Starts a frame, first waiting for the oldest one when every instance is busy.
    pub fn enqueue(&mut self, input: I) {
        while self.free.is_empty() {
            if !self.complete_oldest(true) {
                break;
            }
        }
        match self.free.pop() {
            Some(instance) => self.start(instance, input),
            None => self.waiting = Some(input),
        }
    }

    /// Offers a frame without blocking, as a camera delivers them.
    pub fn offer(&mut self, input: I) -> Offer {
        while self.complete_oldest(false) {}
        if let Some(instance) = self.free.pop() {
            self.start(instance, input);
            return Offer::Started;
        }
        if self.waiting.replace(input).is_some() {
            self.dropped += 1;
            Offer::ReplacedWaiting
        } else {
            Offer::Waiting
        }
    }

    /// The output of the oldest frame not yet returned, waiting for it; `None` when nothing is in
    /// flight.
    pub fn dequeue(&mut self) -> Option<Result<O, GraphError>> {
        if self.ready.is_empty() {
            self.complete_oldest(true);
        }
        self.ready.pop_front()
    }

    /// The outputs that are ready now, without waiting.
    pub fn try_dequeue(&mut self) -> Option<Result<O, GraphError>> {
        while self.complete_oldest(false) {}
        self.ready.pop_front()
    }

    /// Finishes every frame in flight (and a waiting one) and returns their outputs in order.
    pub fn finish(mut self) -> Vec<Result<O, GraphError>> {
        let mut out = Vec::new();
        while let Some(o) = self.dequeue() {
            out.push(o);
        }
        out
    }
}
