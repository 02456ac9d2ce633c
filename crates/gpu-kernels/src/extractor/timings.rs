//! Where the time of a call goes: the GPU time of each pass from timestamp queries
//! ([`GpuTimings`]) and the wall time of each step on the calling thread ([`CallTimings`]).

use crate::context::GpuContext;

use super::GpuOrbExtractor;

/// GPU time of each pass of the last extraction, milliseconds (timestamp queries).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct GpuTimings {
    /// Pyramid levels 1.. resized from level 0.
    pub resize_ms: f64,
    /// FAST scores of every level.
    pub fast_ms: f64,
    /// Per-cell corners with the threshold fallback, and their moments.
    pub cells_ms: f64,
    /// 7×7 Gaussian of every level.
    pub blur_ms: f64,
    /// Rotated BRIEF of the kept keypoints.
    pub descriptors_ms: f64,
    /// From the start of the resize to the end of the cells: the GPU's wall time for the
    /// detection before the corners can be read back, gaps between passes included.
    pub detection_span_ms: f64,
}

impl GpuTimings {
    /// Sum of the passes.
    pub fn total_ms(&self) -> f64 {
        self.resize_ms + self.fast_ms + self.cells_ms + self.blur_ms + self.descriptors_ms
    }

    /// The times of the resolved queries `ticks` (a begin and an end per pass, in pass order),
    /// `period_ms` milliseconds a tick.
    pub(super) fn from_ticks(ticks: &[u64], period_ms: f64) -> Self {
        let ms = |pass: usize| ticks[2 * pass + 1].saturating_sub(ticks[2 * pass]) as f64 * period_ms;
        Self {
            resize_ms: ms(0),
            fast_ms: ms(1),
            cells_ms: ms(2),
            blur_ms: ms(3),
            descriptors_ms: ms(4),
            detection_span_ms: ticks[5].saturating_sub(ticks[0]) as f64 * period_ms,
        }
    }
}

/// Wall time of the three steps of the last call on the calling thread, milliseconds.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct CallTimings {
    /// Upload, the detection submission, the wait for its readback and the reading of the
    /// corners.
    pub detect_ms: f64,
    /// Of `detect_ms`: writing the images into wgpu's staging memory.
    pub upload_ms: f64,
    /// Of `detect_ms`: blocked from the detection's submission until its readback was mapped.
    pub detect_wait_ms: f64,
    /// Of `detect_ms`: reading the corners out of the mapped readback.
    pub read_ms: f64,
    /// The CPU's part: quadtree, angles (the levels spread over the selection threads).
    pub select_ms: f64,
    /// The descriptor submission and the wait for its readback (and the pyramid's, if asked).
    pub describe_ms: f64,
    /// Of `describe_ms`: blocked from the descriptors' submission until their readback was
    /// mapped.
    pub describe_wait_ms: f64,
}

/// Timestamp queries: a begin and an end for each of the five passes.
pub(super) const QUERIES: u32 = 10;

/// The timestamp query set of the five passes and the buffer it resolves into.
pub(super) struct Queries {
    set: wgpu::QuerySet,
    resolve: wgpu::Buffer,
}

impl Queries {
    /// The queries, when the adapter has timestamps.
    pub(super) fn new(ctx: &GpuContext) -> Option<Self> {
        ctx.has_timestamps().then(|| {
            let set = ctx.device.create_query_set(&wgpu::QuerySetDescriptor {
                label: Some("orb passes"),
                ty: wgpu::QueryType::Timestamp,
                count: QUERIES,
            });
            let resolve = ctx.device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("timestamps"),
                size: u64::from(QUERIES) * 8,
                usage: wgpu::BufferUsages::QUERY_RESOLVE | wgpu::BufferUsages::COPY_SRC,
                mapped_at_creation: false,
            });
            Self { set, resolve }
        })
    }

    /// Records the resolution of every query and its copy to the start of `dst`.
    pub(super) fn resolve(&self, encoder: &mut wgpu::CommandEncoder, dst: &wgpu::Buffer) {
        encoder.resolve_query_set(&self.set, 0..QUERIES, &self.resolve, 0);
        encoder.copy_buffer_to_buffer(&self.resolve, 0, dst, 0, u64::from(QUERIES) * 8);
    }
}

impl GpuOrbExtractor {
    /// A compute pass whose GPU time lands in timestamp slot `pass` (when there are timestamps).
    pub(super) fn begin_pass<'e>(
        &self,
        encoder: &'e mut wgpu::CommandEncoder,
        label: &str,
        pass: u32,
    ) -> wgpu::ComputePass<'e> {
        let timestamp_writes = self.queries.as_ref().map(|queries| wgpu::ComputePassTimestampWrites {
            query_set: &queries.set,
            beginning_of_pass_write_index: Some(2 * pass),
            end_of_pass_write_index: Some(2 * pass + 1),
        });
        encoder.begin_compute_pass(&wgpu::ComputePassDescriptor { label: Some(label), timestamp_writes })
    }
}
