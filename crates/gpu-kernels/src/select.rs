//! The CPU step between the two submissions, spread over threads that live as long as the
//! extractor: the levels of a call are split into groups of about equal work (a level's work
//! grows with its area), the calling thread runs the first group and each other group goes to a
//! worker of its own. Spawning threads per call, or waking parked ones once the corners are
//! back, costs tens of microseconds each (more in a virtual machine), so the workers are kept
//! and [`SelectPool::wake`] rouses them when the detection is submitted: they then wait for
//! their job by yielding, for at most [`SPIN`], while the GPU works.

use std::panic::{AssertUnwindSafe, catch_unwind};
use std::sync::mpsc::{Receiver, Sender, TryRecvError, channel};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use orb_features::quadtree::Quadtree;

use crate::context::GpuError;
use crate::extractor::{LevelCandidates, LevelPlan, LevelSelection};

/// One group's levels, moved to a worker and back: `(level index, plan, corners, selection)`.
struct Job {
    levels: Vec<(usize, LevelPlan, LevelCandidates, LevelSelection)>,
    /// Boxed to keep the job small in the channels; reused with the job.
    tree: Box<Quadtree>,
}

impl Job {
    fn run(&mut self) {
        for (_, plan, found, out) in &mut self.levels {
            plan.select(found, &mut self.tree, out);
        }
    }
}

/// How long a woken worker waits for its job before parking again; longer than a detection.
pub(crate) const SPIN: Duration = Duration::from_millis(3);

enum Message {
    /// A job is coming soon: stay awake.
    Wake,
    Run(Job),
}

/// A worker's loop: run jobs, and after a wake wait for the next one without parking.
fn work(jobs: Receiver<Message>, done: Sender<(Job, bool)>) {
    let run = |mut job: Job| {
        let ok = catch_unwind(AssertUnwindSafe(|| job.run())).is_ok();
        done.send((job, ok)).is_ok()
    };
    while let Ok(message) = jobs.recv() {
        let job = match message {
            Message::Run(job) => job,
            Message::Wake => {
                let until = Instant::now() + SPIN;
                let job = loop {
                    match jobs.try_recv() {
                        Ok(Message::Run(job)) => break Some(job),
                        Ok(Message::Wake) | Err(TryRecvError::Empty) if Instant::now() < until => {
                            std::thread::yield_now()
                        }
                        Ok(Message::Wake) | Err(TryRecvError::Empty) => break None,
                        Err(TryRecvError::Disconnected) => return,
                    }
                };
                match job {
                    Some(job) => job,
                    None => continue,
                }
            }
        };
        if !run(job) {
            return;
        }
    }
}

struct Worker {
    jobs: Option<Sender<Message>>,
    handle: Option<JoinHandle<()>>,
}

/// Level groups and the workers that run all but the first.
pub(crate) struct SelectPool {
    /// Indices into a call's levels (`image · levels + level`) of each group.
    groups: Vec<Vec<usize>>,
    workers: Vec<Worker>,
    done: Receiver<(Job, bool)>,
    tree: Quadtree,
    spare: Vec<Job>,
}

/// Splits `weights` into at most `groups` groups of about equal sum: heaviest first, each to the
/// lightest group so far (longest-processing-time order). Empty groups are dropped.
fn balance(weights: &[u64], groups: usize) -> Vec<Vec<usize>> {
    let mut order: Vec<usize> = (0..weights.len()).collect();
    order.sort_by_key(|&i| std::cmp::Reverse(weights[i]));
    let mut out: Vec<(u64, Vec<usize>)> = vec![(0, Vec::new()); groups.max(1)];
    for i in order {
        let lightest = (0..out.len()).min_by_key(|&g| out[g].0).unwrap_or(0);
        out[lightest].0 += weights[i];
        out[lightest].1.push(i);
    }
    let mut groups: Vec<Vec<usize>> = out.into_iter().map(|(_, g)| g).filter(|g| !g.is_empty()).collect();
    for g in &mut groups {
        g.sort_unstable();
    }
    groups
}

impl SelectPool {
    /// A pool for levels of the given work `weights`, spread over `threads` threads in all
    /// (the caller's included).
    pub(crate) fn new(weights: &[u64], threads: usize) -> Self {
        let groups = balance(weights, threads);
        let (done_tx, done) = channel::<(Job, bool)>();
        let workers = (1..groups.len())
            .map(|g| {
                let (tx, rx) = channel::<Message>();
                let done_tx = done_tx.clone();
                let handle = std::thread::Builder::new()
                    .name(format!("orb-select-{g}"))
                    .spawn(move || work(rx, done_tx))
                    .ok();
                Worker { jobs: handle.is_some().then_some(tx), handle }
            })
            .collect();
        Self { groups, workers, done, tree: Quadtree::default(), spare: Vec::new() }
    }

    /// Tells the workers that a job follows soon (the detection was just submitted).
    pub(crate) fn wake(&self) {
        for worker in &self.workers {
            if let Some(tx) = &worker.jobs {
                let _ = tx.send(Message::Wake);
            }
        }
    }

    /// Selects every level: `plans[li % plans.len()]` on `found[li]` into `selections[li]`.
    pub(crate) fn run(
        &mut self,
        plans: &[LevelPlan],
        found: &mut [LevelCandidates],
        selections: &mut [LevelSelection],
    ) -> Result<(), GpuError> {
        let n_plans = plans.len().max(1);
        let mut sent = 0;
        for g in 1..self.groups.len() {
            let mut job = self.spare.pop().unwrap_or(Job { levels: Vec::new(), tree: Box::default() });
            job.levels.clear();
            for &li in &self.groups[g] {
                job.levels.push((
                    li,
                    plans[li % n_plans],
                    std::mem::take(&mut found[li]),
                    std::mem::take(&mut selections[li]),
                ));
            }
            let unsent = match &self.workers[g - 1].jobs {
                Some(tx) => match tx.send(Message::Run(job)) {
                    Ok(()) => {
                        sent += 1;
                        continue;
                    }
                    Err(std::sync::mpsc::SendError(message)) => message,
                },
                None => Message::Run(job),
            };
            // No worker (it could not be spawned, or it stopped): the caller runs the group.
            if let Message::Run(mut job) = unsent {
                job.run();
                self.put_back(job, found, selections);
            }
        }
        if let Some(group) = self.groups.first() {
            for &li in group {
                plans[li % n_plans].select(&found[li], &mut self.tree, &mut selections[li]);
            }
        }
        for _ in 0..sent {
            let (mut job, ok) = self
                .done
                .recv()
                .map_err(|_| GpuError::Lost("a keypoint selection thread stopped".to_string()))?;
            if !ok {
                // The worker panicked: run the group here, where the panic surfaces.
                job.run();
            }
            self.put_back(job, found, selections);
        }
        Ok(())
    }

    fn put_back(&mut self, mut job: Job, found: &mut [LevelCandidates], selections: &mut [LevelSelection]) {
        for (li, _, f, s) in job.levels.drain(..) {
            found[li] = f;
            selections[li] = s;
        }
        self.spare.push(job);
    }
}

impl Drop for SelectPool {
    fn drop(&mut self) {
        for worker in &mut self.workers {
            worker.jobs.take();
        }
        for worker in &mut self.workers {
            if let Some(handle) = worker.handle.take() {
                let _ = handle.join();
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn balance_spreads_the_work() {
        // A pyramid's areas: level 0 alone, the rest packed around it.
        let weights = [100, 69, 48, 33, 23, 16, 11, 8];
        let groups = balance(&weights, 3);
        assert_eq!(groups.len(), 3);
        let sums: Vec<u64> = groups.iter().map(|g| g.iter().map(|&i| weights[i]).sum()).collect();
        assert_eq!(sums.iter().sum::<u64>(), 308);
        assert!(sums.iter().all(|&s| s <= 105), "{sums:?}"); // the best split has 103
        let mut all: Vec<usize> = groups.concat();
        all.sort_unstable();
        assert_eq!(all, (0..8).collect::<Vec<_>>());
        assert_eq!(balance(&weights, 20).len(), 8);
        assert_eq!(balance(&weights, 0).len(), 1);
    }
}
