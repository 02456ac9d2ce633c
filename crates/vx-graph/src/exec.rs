//! Verified graphs, their instances (the data objects of one frame) and the executor that runs
//! ready nodes on a worker pool and batches consecutive GPU nodes on the GPU queue.

use std::any::Any;
use std::collections::{BinaryHeap, VecDeque};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};

use crossbeam_channel::{Receiver, Sender};
use parking_lot::{
    Condvar, MappedRwLockReadGuard, MappedRwLockWriteGuard, Mutex, RwLock, RwLockReadGuard, RwLockWriteGuard,
};

use crate::builder::{DataDecl, DataId, GraphBuilder, Port, Target};
use crate::profile::Profiler;
use crate::{Direction, GraphError, KernelError};

pub(crate) type KernelFn = Arc<dyn Fn(&Ctx<'_>) -> Result<(), KernelError> + Send + Sync>;

pub(crate) struct Node {
    pub(crate) name: String,
    pub(crate) target: Target,
    kernel: KernelFn,
    inputs: Vec<usize>,
    outputs: Vec<usize>,
    successors: Vec<usize>,
    dependencies: usize,
}

/// A verified, immutable graph. Run it through an [`Executor`] on an [`Instance`].
pub struct Graph {
    data: Vec<DataDecl>,
    pub(crate) nodes: Vec<Node>,
}

impl std::fmt::Debug for Graph {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Graph").field("data", &self.data.len()).field("nodes", &self.nodes.len()).finish()
    }
}

fn resolve(port: &Port, node: &str, data: &[DataDecl]) -> Result<usize, GraphError> {
    let index =
        port.data.clone().map_err(|name| GraphError::UnknownData { node: node.to_string(), data: name })?;
    let decl = &data[index];
    if decl.type_id != port.type_id {
        return Err(GraphError::TypeMismatch {
            node: node.to_string(),
            data: decl.name.clone(),
            expected: port.type_name.to_string(),
            found: decl.type_name.to_string(),
        });
    }
    if let (Some(want), Some(have)) = (&port.shape, &decl.shape)
        && want != have
    {
        return Err(GraphError::ShapeMismatch {
            node: node.to_string(),
            data: decl.name.clone(),
            expected: want.clone(),
            found: have.clone(),
        });
    }
    Ok(index)
}

impl Graph {
    pub(crate) fn verify(builder: GraphBuilder, preferred: Target) -> Result<Graph, GraphError> {
        let GraphBuilder { data, nodes: decls } = builder;
        let mut producer: Vec<Option<usize>> = vec![None; data.len()];
        let mut nodes = Vec::with_capacity(decls.len());
        for (n, decl) in decls.into_iter().enumerate() {
            if nodes.iter().any(|m: &Node| m.name == decl.name) {
                return Err(GraphError::DuplicateNode(decl.name));
            }
            let inputs =
                decl.inputs.iter().map(|p| resolve(p, &decl.name, &data)).collect::<Result<Vec<_>, _>>()?;
            let outputs =
                decl.outputs.iter().map(|p| resolve(p, &decl.name, &data)).collect::<Result<Vec<_>, _>>()?;
            for &o in &outputs {
                if data[o].external {
                    return Err(GraphError::WritesInput {
                        node: decl.name.clone(),
                        data: data[o].name.clone(),
                    });
                }
                if let Some(other) = producer[o] {
                    let first: &Node = &nodes[other];
                    return Err(GraphError::MultipleProducers {
                        data: data[o].name.clone(),
                        nodes: [first.name.clone(), decl.name.clone()],
                    });
                }
                producer[o] = Some(n);
            }
            let chosen = decl
                .implementations
                .iter()
                .find(|(t, _)| *t == preferred)
                .or_else(|| decl.implementations.iter().find(|(t, _)| *t == Target::Cpu))
                .or_else(|| decl.implementations.first())
                .cloned();
            let Some((target, kernel)) = chosen else {
                return Err(GraphError::NoImplementation(decl.name));
            };
            nodes.push(Node {
                name: decl.name,
                target,
                kernel,
                inputs,
                outputs,
                successors: Vec::new(),
                dependencies: 0,
            });
        }
        // Every input is a graph input or produced by exactly one node.
        for n in 0..nodes.len() {
            let mut deps = Vec::new();
            for &i in &nodes[n].inputs {
                match producer[i] {
                    Some(p) => {
                        if !deps.contains(&p) {
                            deps.push(p);
                        }
                    }
                    None if data[i].external => {}
                    None => {
                        return Err(GraphError::MissingProducer {
                            node: nodes[n].name.clone(),
                            data: data[i].name.clone(),
                        });
                    }
                }
            }
            nodes[n].dependencies = deps.len();
            for p in deps {
                nodes[p].successors.push(n);
            }
        }
        // Kahn's algorithm: whatever is left is on a cycle.
        let mut indegree: Vec<usize> = nodes.iter().map(|n| n.dependencies).collect();
        let mut queue: VecDeque<usize> = (0..nodes.len()).filter(|&n| indegree[n] == 0).collect();
        let mut seen = 0;
        while let Some(n) = queue.pop_front() {
            seen += 1;
            for &s in &nodes[n].successors {
                indegree[s] -= 1;
                if indegree[s] == 0 {
                    queue.push_back(s);
                }
            }
        }
        if seen != nodes.len() {
            let cycle =
                (0..nodes.len()).filter(|&n| indegree[n] > 0).map(|n| nodes[n].name.clone()).collect();
            return Err(GraphError::Cycle(cycle));
        }
        Ok(Graph { data, nodes })
    }

    /// Number of nodes.
    pub fn node_count(&self) -> usize {
        self.nodes.len()
    }

    /// Node names with the target each runs on, in declaration order.
    pub fn nodes(&self) -> impl Iterator<Item = (&str, Target)> {
        self.nodes.iter().map(|n| (n.name.as_str(), n.target))
    }

    /// Allocates the data objects of one frame.
    pub fn instance(&self) -> Instance {
        Instance { slots: self.data.iter().map(|d| RwLock::new((d.init)())).collect() }
    }
}

/// The data objects of one frame in flight, allocated once and reused.
pub struct Instance {
    slots: Vec<RwLock<Box<dyn Any + Send + Sync>>>,
}

impl Instance {
    fn slot<T: Any>(&self, index: usize) -> Option<&RwLock<Box<dyn Any + Send + Sync>>> {
        self.slots.get(index).filter(|s| s.read().is::<T>())
    }

    /// Reads a data object (e.g. a graph output after a run).
    pub fn read<T: Any>(&self, id: DataId<T>) -> Option<MappedRwLockReadGuard<'_, T>> {
        let slot = self.slot::<T>(id.index)?;
        RwLockReadGuard::try_map(slot.read(), |b| b.downcast_ref::<T>()).ok()
    }

    /// Writes a data object (e.g. a graph input before a run).
    pub fn write<T: Any>(&self, id: DataId<T>) -> Option<MappedRwLockWriteGuard<'_, T>> {
        let slot = self.slot::<T>(id.index)?;
        RwLockWriteGuard::try_map(slot.write(), |b| b.downcast_mut::<T>()).ok()
    }
}

/// What a kernel sees: its node's inputs and outputs in one instance.
pub struct Ctx<'a> {
    instance: &'a Instance,
    node: &'a Node,
    graph: &'a Graph,
    frame: u64,
}

impl Ctx<'_> {
    /// The frame number this run was submitted as.
    pub fn frame(&self) -> u64 {
        self.frame
    }

    fn check(&self, index: usize, ports: &[usize], direction: Direction) -> Result<(), KernelError> {
        if ports.contains(&index) {
            Ok(())
        } else {
            Err(KernelError::Undeclared {
                node: self.node.name.clone(),
                data: self.graph.data[index].name.clone(),
                direction,
            })
        }
    }

    fn wrong_type<T>(&self, index: usize) -> KernelError {
        KernelError::WrongType {
            data: self.graph.data[index].name.clone(),
            expected: std::any::type_name::<T>(),
        }
    }

    /// A declared input.
    pub fn read<T: Any>(&self, id: DataId<T>) -> Result<MappedRwLockReadGuard<'_, T>, KernelError> {
        self.check(id.index, &self.node.inputs, Direction::Input)?;
        self.instance.read(id).ok_or_else(|| self.wrong_type::<T>(id.index))
    }

    /// A declared output.
    pub fn write<T: Any>(&self, id: DataId<T>) -> Result<MappedRwLockWriteGuard<'_, T>, KernelError> {
        self.check(id.index, &self.node.outputs, Direction::Output)?;
        self.instance.write(id).ok_or_else(|| self.wrong_type::<T>(id.index))
    }
}

struct Run {
    active: Arc<AtomicUsize>,
    graph: Arc<Graph>,
    instance: Arc<Instance>,
    frame: u64,
    /// Submission order on its executor: the oldest run's nodes go first.
    order: u64,
    pending_dependencies: Vec<AtomicUsize>,
    remaining: AtomicUsize,
    failed: AtomicBool,
    done: Sender<Result<(), GraphError>>,
}

struct Task {
    run: Arc<Run>,
    node: usize,
}

impl Task {
    /// Smaller runs first: the oldest submission, then the node declared first.
    fn rank(&self) -> (u64, usize) {
        (self.run.order, self.node)
    }
}

impl PartialEq for Task {
    fn eq(&self, other: &Self) -> bool {
        self.rank() == other.rank()
    }
}

impl Eq for Task {}

impl PartialOrd for Task {
    fn partial_cmp(&self, other: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(other))
    }
}

impl Ord for Task {
    /// Reversed, so that [`BinaryHeap`] pops the smallest rank.
    fn cmp(&self, other: &Self) -> std::cmp::Ordering {
        other.rank().cmp(&self.rank())
    }
}

/// The CPU nodes ready to run, shared by the workers, best first.
///
/// A worker that finishes a node pushes the successors it made ready and takes the best task in
/// one lock, so a chain of nodes over the same data (`fast → cells → quadtree` of one level)
/// usually stays on one core with its data in that core's cache, and goes on without a wake-up;
/// an idle worker is woken only when a task is left over for it. Among the ready nodes the
/// oldest run's go first (a later frame in flight fills the gaps of an earlier one instead of
/// competing with it for the caches), and within a run the node declared first.
#[derive(Default)]
struct ReadyQueue {
    state: Mutex<ReadyState>,
    wake: Condvar,
}

#[derive(Default)]
struct ReadyState {
    tasks: BinaryHeap<Task>,
    /// Workers waiting on `wake`.
    idle: usize,
    closed: bool,
}

impl ReadyQueue {
    /// Queues `ready` (drained) for the workers, waking as many idle ones.
    fn push(&self, ready: &mut Vec<Task>) {
        if ready.is_empty() {
            return;
        }
        let mut state = self.state.lock();
        for _ in 0..ready.len().min(state.idle) {
            self.wake.notify_one();
        }
        state.tasks.extend(ready.drain(..));
    }

    /// Queues `ready` (drained) and takes the best task, waiting while there is none and waking an
    /// idle worker for any task left over; `None` once the queue is closed and empty.
    fn push_and_take(&self, ready: &mut Vec<Task>) -> Option<Task> {
        let mut state = self.state.lock();
        state.tasks.extend(ready.drain(..));
        loop {
            if let Some(best) = state.tasks.pop() {
                if !state.tasks.is_empty() && state.idle > 0 {
                    self.wake.notify_one();
                }
                return Some(best);
            }
            if state.closed {
                return None;
            }
            state.idle += 1;
            self.wake.wait(&mut state);
            state.idle -= 1;
        }
    }

    fn close(&self) {
        self.state.lock().closed = true;
        self.wake.notify_all();
    }
}

/// Runs graph instances: a pool of CPU worker threads and, when asked for, one GPU queue thread.
///
/// Ready CPU nodes run in order of submission (the oldest run first), then of declaration, and a
/// worker usually goes on with a node its last one made ready, that data still in its cache:
/// declare a graph's heavy chains first to start them first.
pub struct Executor {
    cpu: Arc<ReadyQueue>,
    gpu: Option<Sender<Task>>,
    /// Stops the GPU queue thread.
    stop_gpu: Option<Sender<()>>,
    threads: Vec<std::thread::JoinHandle<()>>,
    profiler: Arc<Profiler>,
    /// Runs submitted and not finished: dropping the executor waits for them.
    active: Arc<AtomicUsize>,
    submitted: AtomicU64,
}

/// Where a node made ready goes: CPU nodes to `ready` (the caller queues them), GPU nodes to the
/// GPU thread's current batch when there is one, else to the GPU queue.
fn dispatch(
    task: Task,
    ready: &mut Vec<Task>,
    gpu: &Option<Sender<Task>>,
    local_gpu: Option<&mut Vec<Task>>,
) {
    let target = task.run.graph.nodes[task.node].target;
    match (target, gpu, local_gpu) {
        (Target::Gpu, _, Some(batch)) => batch.push(task),
        (Target::Gpu, Some(gpu), None) => {
            let _ = gpu.send(task);
        }
        _ => ready.push(task),
    }
}

/// Runs one node and hands its successors on (CPU ones into `ready`); reports through the run.
fn execute(
    task: Task,
    track: usize,
    profiler: &Profiler,
    ready: &mut Vec<Task>,
    gpu: &Option<Sender<Task>>,
    mut local_gpu: Option<&mut Vec<Task>>,
    batch: Option<u64>,
) {
    let run = &task.run;
    let node = &run.graph.nodes[task.node];
    if !run.failed.load(Ordering::Acquire) {
        let start = profiler.now_ns();
        let ctx = Ctx { instance: &run.instance, node, graph: &run.graph, frame: run.frame };
        // A panicking kernel fails its run instead of killing the worker (and hanging the frame).
        let result = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| (node.kernel)(&ctx)))
            .unwrap_or_else(|panic| {
                let what = panic
                    .downcast_ref::<&str>()
                    .map(|s| s.to_string())
                    .or_else(|| panic.downcast_ref::<String>().cloned());
                Err(KernelError::Panicked(what.unwrap_or_else(|| "(no message)".into())))
            });
        profiler.record(
            task.node,
            &node.name,
            node.target,
            run.frame,
            track,
            start,
            profiler.now_ns(),
            batch,
        );
        if let Err(source) = result
            && !run.failed.swap(true, Ordering::AcqRel)
        {
            let _ = run.done.try_send(Err(GraphError::NodeFailed { node: node.name.clone(), source }));
        }
    }
    for &s in &node.successors {
        if run.pending_dependencies[s].fetch_sub(1, Ordering::AcqRel) == 1 {
            dispatch(Task { run: Arc::clone(run), node: s }, ready, gpu, local_gpu.as_deref_mut());
        }
    }
    if run.remaining.fetch_sub(1, Ordering::AcqRel) == 1 {
        if !run.failed.load(Ordering::Acquire) {
            let _ = run.done.try_send(Ok(()));
        }
        run.active.fetch_sub(1, Ordering::AcqRel);
    }
}

impl Executor {
    /// An executor with `workers` CPU threads (at least one) and, with `gpu_queue`, a thread that
    /// runs GPU nodes in batches.
    pub fn new(workers: usize, gpu_queue: bool, profiler: Arc<Profiler>) -> Result<Self, GraphError> {
        let cpu = Arc::new(ReadyQueue::default());
        let (gpu_tx, gpu_rx) = if gpu_queue {
            let (tx, rx) = crossbeam_channel::unbounded::<Task>();
            (Some(tx), Some(rx))
        } else {
            (None, None)
        };
        let mut threads = Vec::new();
        let spawn_error = |e: std::io::Error| GraphError::Thread(e.to_string());
        for track in 0..workers.max(1) {
            let (queue, gpu, profiler) = (Arc::clone(&cpu), gpu_tx.clone(), Arc::clone(&profiler));
            profiler.name_track(track, &format!("cpu worker {track}"));
            threads.push(
                std::thread::Builder::new()
                    .name(format!("vx-cpu-{track}"))
                    .spawn(move || {
                        let mut ready = Vec::new();
                        while let Some(task) = queue.push_and_take(&mut ready) {
                            execute(task, track, &profiler, &mut ready, &gpu, None, None);
                        }
                    })
                    .map_err(spawn_error)?,
            );
        }
        let mut stop_gpu = None;
        if let Some(rx) = gpu_rx {
            let track = workers.max(1);
            profiler.name_track(track, "gpu queue");
            let (queue, gpu, profiler) = (Arc::clone(&cpu), gpu_tx.clone(), Arc::clone(&profiler));
            // The GPU thread holds a sender of its own queue (to hand on GPU successors), so that
            // queue never disconnects: the thread also listens on a stop channel.
            let (stop_tx, stop_rx) = crossbeam_channel::bounded::<()>(1);
            stop_gpu = Some(stop_tx);
            threads.push(
                std::thread::Builder::new()
                    .name("vx-gpu".into())
                    .spawn(move || {
                        let mut batch_id = 0u64;
                        let mut ready = Vec::new();
                        loop {
                            let first = crossbeam_channel::select! {
                                recv(rx) -> task => match task { Ok(t) => t, Err(_) => return },
                                recv(stop_rx) -> _ => return,
                            };
                            // GPU nodes that become ready while a batch runs join it.
                            let mut batch = vec![first];
                            while let Some(task) = batch.pop() {
                                execute(
                                    task,
                                    track,
                                    &profiler,
                                    &mut ready,
                                    &gpu,
                                    Some(&mut batch),
                                    Some(batch_id),
                                );
                                queue.push(&mut ready);
                            }
                            batch_id += 1;
                        }
                    })
                    .map_err(spawn_error)?,
            );
        }
        Ok(Self {
            cpu,
            gpu: gpu_tx,
            stop_gpu,
            threads,
            profiler,
            active: Arc::new(AtomicUsize::new(0)),
            submitted: AtomicU64::new(0),
        })
    }

    /// The profiler this executor records into.
    pub fn profiler(&self) -> &Arc<Profiler> {
        &self.profiler
    }

    /// Starts running `graph` on `instance` as frame `frame`; the receiver yields the result once.
    pub fn submit(
        &self,
        graph: &Arc<Graph>,
        instance: &Arc<Instance>,
        frame: u64,
    ) -> Receiver<Result<(), GraphError>> {
        let (done, result) = crossbeam_channel::bounded(1);
        if graph.nodes.is_empty() {
            let _ = done.send(Ok(()));
            return result;
        }
        self.active.fetch_add(1, Ordering::AcqRel);
        let run = Arc::new(Run {
            active: Arc::clone(&self.active),
            graph: Arc::clone(graph),
            instance: Arc::clone(instance),
            frame,
            order: self.submitted.fetch_add(1, Ordering::Relaxed),
            pending_dependencies: graph.nodes.iter().map(|n| AtomicUsize::new(n.dependencies)).collect(),
            remaining: AtomicUsize::new(graph.nodes.len()),
            failed: AtomicBool::new(false),
            done,
        });
        let mut ready = Vec::new();
        for (n, node) in graph.nodes.iter().enumerate() {
            if node.dependencies == 0 {
                dispatch(Task { run: Arc::clone(&run), node: n }, &mut ready, &self.gpu, None);
            }
        }
        self.cpu.push(&mut ready);
        result
    }

    /// Runs `graph` on `instance` and waits for it.
    pub fn run(&self, graph: &Arc<Graph>, instance: &Arc<Instance>, frame: u64) -> Result<(), GraphError> {
        self.submit(graph, instance, frame)
            .recv()
            .map_err(|_| GraphError::Thread("the executor stopped".into()))?
    }
}

impl Drop for Executor {
    fn drop(&mut self) {
        // Let every submitted run finish (nothing in flight is lost), then stop the threads.
        while self.active.load(Ordering::Acquire) > 0 {
            std::thread::sleep(std::time::Duration::from_micros(200));
        }
        self.cpu.close();
        if let Some(stop) = &self.stop_gpu {
            let _ = stop.send(());
        }
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
    }
}
