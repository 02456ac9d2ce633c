//! Per-node timing, exported as CSV and as a Chrome / Perfetto trace (one track per worker and one
//! for the GPU queue).

use std::fmt::Write as _;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Instant;

use parking_lot::Mutex;

use crate::builder::Target;

/// One node execution.
#[derive(Clone, Debug, PartialEq)]
pub struct Event {
    /// Node index in the graph (`usize::MAX` for a span from [`Profiler::record_span`]).
    pub node: usize,
    /// Node name.
    pub name: String,
    /// Where it ran.
    pub target: Target,
    /// Frame number of the run.
    pub frame: u64,
    /// The worker (or GPU queue) track.
    pub track: usize,
    /// Start, nanoseconds since the profiler was made.
    pub start_ns: u64,
    /// End, nanoseconds since the profiler was made.
    pub end_ns: u64,
    /// GPU batch the node ran in, for GPU nodes.
    pub batch: Option<u64>,
}

/// Collects [`Event`]s when enabled; recording costs one uncontended lock per node.
#[derive(Debug)]
pub struct Profiler {
    enabled: bool,
    /// Events of frames from this one on are only counted, in `dropped`.
    frame_limit: u64,
    dropped: AtomicU64,
    epoch: Instant,
    events: Mutex<Vec<Event>>,
    tracks: Mutex<Vec<(usize, String)>>,
}

impl Profiler {
    /// A profiler; a disabled one records nothing.
    pub fn new(enabled: bool) -> Self {
        Self::bounded(enabled, u64::MAX)
    }

    /// A profiler that keeps the events of frames `0..frames` and only counts later ones
    /// ([`Profiler::dropped_events`]): a long run's trace stays a bounded size.
    pub fn bounded(enabled: bool, frames: u64) -> Self {
        Self {
            enabled,
            frame_limit: frames,
            dropped: AtomicU64::new(0),
            epoch: Instant::now(),
            events: Mutex::new(Vec::new()),
            tracks: Mutex::new(Vec::new()),
        }
    }

    /// Events not kept because their frame is past the limit of [`Profiler::bounded`].
    pub fn dropped_events(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }

    /// Keeps `event` unless its frame is past the limit.
    fn push(&self, event: Event) {
        if event.frame < self.frame_limit {
            self.events.lock().push(event);
        } else {
            self.dropped.fetch_add(1, Ordering::Relaxed);
        }
    }

    /// Nanoseconds since the profiler was made, the clock of every event (0 when disabled).
    pub fn now_ns(&self) -> u64 {
        if self.enabled { self.epoch.elapsed().as_nanos() as u64 } else { 0 }
    }

    /// Records a span something else measured — a GPU pass from timestamp queries, or a stage
    /// outside the graph such as tracking — on the track named `track` (made on first use, after
    /// the executor's tracks), as work of `target`.
    pub fn record_span(
        &self,
        track: &str,
        name: &str,
        target: Target,
        frame: u64,
        start_ns: u64,
        end_ns: u64,
    ) {
        if !self.enabled {
            return;
        }
        let id = {
            let mut tracks = self.tracks.lock();
            match tracks.iter().find(|(_, n)| n == track) {
                Some(&(id, _)) => id,
                None => {
                    let id = tracks.iter().map(|&(id, _)| id + 1).max().unwrap_or(0).max(1000);
                    tracks.push((id, track.to_string()));
                    id
                }
            }
        };
        self.push(Event {
            node: usize::MAX,
            name: name.to_string(),
            target,
            frame,
            track: id,
            start_ns,
            end_ns: end_ns.max(start_ns),
            batch: None,
        });
    }

    /// The named tracks: (track, name).
    pub(crate) fn track_names(&self) -> Vec<(usize, String)> {
        self.tracks.lock().clone()
    }

    pub(crate) fn name_track(&self, track: usize, name: &str) {
        self.tracks.lock().push((track, name.to_string()));
    }

    #[allow(clippy::too_many_arguments)]
    pub(crate) fn record(
        &self,
        node: usize,
        name: &str,
        target: Target,
        frame: u64,
        track: usize,
        start_ns: u64,
        end_ns: u64,
        batch: Option<u64>,
    ) {
        if self.enabled {
            self.push(Event { node, name: name.to_string(), target, frame, track, start_ns, end_ns, batch });
        }
    }

    /// Everything recorded so far, in recording order.
    pub fn events(&self) -> Vec<Event> {
        self.events.lock().clone()
    }

    /// `frame,node,target,track,start_us,duration_us` per event.
    pub fn to_csv(&self) -> String {
        let mut out = String::from("frame,node,target,track,start_us,duration_us,batch\n");
        for e in self.events.lock().iter() {
            let _ = writeln!(
                out,
                "{},{},{:?},{},{:.3},{:.3},{}",
                e.frame,
                e.name,
                e.target,
                e.track,
                e.start_ns as f64 / 1e3,
                (e.end_ns - e.start_ns) as f64 / 1e3,
                e.batch.map_or(String::new(), |b| b.to_string())
            );
        }
        out
    }

    /// The Chrome trace-event JSON that chrome://tracing and ui.perfetto.dev open.
    pub fn to_chrome_trace(&self) -> String {
        let escape = |s: &str| s.replace('\\', "\\\\").replace('"', "\\\"");
        let mut out = String::from("{\"displayTimeUnit\":\"ms\",\"traceEvents\":[\n");
        let mut first = true;
        for (track, name) in self.tracks.lock().iter() {
            let sep = if first { "" } else { ",\n" };
            first = false;
            let _ = write!(
                out,
                "{sep}{{\"name\":\"thread_name\",\"ph\":\"M\",\"pid\":1,\"tid\":{track},\"args\":{{\"name\":\"{}\"}}}}",
                escape(name)
            );
        }
        for e in self.events.lock().iter() {
            let sep = if first { "" } else { ",\n" };
            first = false;
            let _ = write!(
                out,
                "{sep}{{\"name\":\"{}\",\"cat\":\"{:?}\",\"ph\":\"X\",\"pid\":1,\"tid\":{},\"ts\":{:.3},\"dur\":{:.3},\"args\":{{\"frame\":{}{}}}}}",
                escape(&e.name),
                e.target,
                e.track,
                e.start_ns as f64 / 1e3,
                (e.end_ns - e.start_ns) as f64 / 1e3,
                e.frame,
                e.batch.map_or(String::new(), |b| format!(",\"gpu_batch\":{b}"))
            );
        }
        out.push_str("\n]}\n");
        out
    }
}
