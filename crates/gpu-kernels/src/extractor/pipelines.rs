//! The five compute pipelines, compiled from the WGSL sources of [`crate::shaders`], the bind
//! groups that wire the buffers to each kernel's bindings (in the order the kernel declares
//! them), and the shape of the dispatch grids.

use crate::context::GpuContext;
use crate::shaders;

use super::buffers::{Buffers, UNIFORM_SLOT};

/// One pipeline per kernel, each with the bind group layout wgpu derives from its WGSL.
pub(super) struct Pipelines {
    pub(super) resize: wgpu::ComputePipeline,
    pub(super) fast: wgpu::ComputePipeline,
    pub(super) cells: wgpu::ComputePipeline,
    pub(super) blur: wgpu::ComputePipeline,
    pub(super) descriptor: wgpu::ComputePipeline,
}

impl Pipelines {
    pub(super) fn new(ctx: &GpuContext) -> Self {
        Self {
            resize: pipeline(ctx, "orb_resize", shaders::RESIZE),
            fast: pipeline(ctx, "orb_fast", shaders::FAST),
            cells: pipeline(ctx, "orb_cells", shaders::CELLS),
            blur: pipeline(ctx, "orb_blur", shaders::BLUR),
            descriptor: pipeline(ctx, "orb_descriptor", shaders::DESCRIPTOR),
        }
    }

    /// The cells kernel's bindings, `candidates` being the growable buffer it fills.
    pub(super) fn cells_group(
        &self,
        ctx: &GpuContext,
        buffers: &Buffers,
        candidates: &wgpu::Buffer,
    ) -> wgpu::BindGroup {
        group(
            ctx,
            &self.cells,
            &[
                buffers.pyramid.as_entire_binding(),
                buffers.scores.as_entire_binding(),
                buffers.levels.as_entire_binding(),
                buffers.cells.as_entire_binding(),
                wgpu::BindingResource::Buffer(wgpu::BufferBinding {
                    buffer: &buffers.cells_params,
                    offset: 0,
                    size: wgpu::BufferSize::new(80),
                }),
                buffers.counter.as_entire_binding(),
                buffers.cell_out.as_entire_binding(),
                candidates.as_entire_binding(),
            ],
        )
    }

    /// The descriptor kernel's bindings, `keypoints` and `descriptors` being the growable
    /// buffers it reads and fills.
    pub(super) fn descriptor_group(
        &self,
        ctx: &GpuContext,
        buffers: &Buffers,
        keypoints: &wgpu::Buffer,
        descriptors: &wgpu::Buffer,
    ) -> wgpu::BindGroup {
        group(
            ctx,
            &self.descriptor,
            &[
                buffers.blurred.as_entire_binding(),
                buffers.levels.as_entire_binding(),
                keypoints.as_entire_binding(),
                buffers.pattern.as_entire_binding(),
                buffers.descriptor_params.as_entire_binding(),
                descriptors.as_entire_binding(),
            ],
        )
    }
}

/// The bind groups of the kernels whose buffers never change.
pub(super) struct FixedGroups {
    /// One per resized level (levels 1..), each with its uniform slot.
    pub(super) resize: Vec<wgpu::BindGroup>,
    pub(super) fast: wgpu::BindGroup,
    pub(super) blur: wgpu::BindGroup,
}

impl FixedGroups {
    pub(super) fn new(ctx: &GpuContext, pipelines: &Pipelines, buffers: &Buffers, n_levels: usize) -> Self {
        let resize = (1..n_levels)
            .map(|level| {
                group(
                    ctx,
                    &pipelines.resize,
                    &[
                        buffers.pyramid.as_entire_binding(),
                        buffers.levels.as_entire_binding(),
                        buffers.taps.as_entire_binding(),
                        uniform_slot(&buffers.resize_params, level as u64, 32),
                    ],
                )
            })
            .collect();
        let fast = group(
            ctx,
            &pipelines.fast,
            &[
                buffers.pyramid.as_entire_binding(),
                buffers.scores.as_entire_binding(),
                buffers.levels.as_entire_binding(),
                buffers.fast_params.as_entire_binding(),
            ],
        );
        let blur = group(
            ctx,
            &pipelines.blur,
            &[
                buffers.pyramid.as_entire_binding(),
                buffers.blurred.as_entire_binding(),
                buffers.levels.as_entire_binding(),
                buffers.blur_params.as_entire_binding(),
            ],
        );
        Self { resize, fast, blur }
    }
}

/// `groups` workgroups as a grid of at most 65535 in x (the kernels unfold `y · groups.x + x`).
pub(super) fn folded(groups: u32) -> (u32, u32) {
    (groups.min(65535), groups.div_ceil(65535))
}

fn pipeline(ctx: &GpuContext, name: &str, source: &str) -> wgpu::ComputePipeline {
    let module = ctx.device.create_shader_module(wgpu::ShaderModuleDescriptor {
        label: Some(name),
        source: wgpu::ShaderSource::Wgsl(source.into()),
    });
    ctx.device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
        label: Some(name),
        layout: None,
        module: &module,
        entry_point: Some("main"),
        compilation_options: Default::default(),
        cache: None,
    })
}

/// A bind group of `pipeline`'s group 0 with `resources` at bindings 0, 1, ….
fn group(
    ctx: &GpuContext,
    pipeline: &wgpu::ComputePipeline,
    resources: &[wgpu::BindingResource<'_>],
) -> wgpu::BindGroup {
    let entries: Vec<wgpu::BindGroupEntry<'_>> = resources
        .iter()
        .enumerate()
        .map(|(i, r)| wgpu::BindGroupEntry { binding: i as u32, resource: r.clone() })
        .collect();
    ctx.device.create_bind_group(&wgpu::BindGroupDescriptor {
        label: None,
        layout: &pipeline.get_bind_group_layout(0),
        entries: &entries,
    })
}

fn uniform_slot(buffer: &wgpu::Buffer, slot: u64, size: u64) -> wgpu::BindingResource<'_> {
    wgpu::BindingResource::Buffer(wgpu::BufferBinding {
        buffer,
        offset: slot * UNIFORM_SLOT,
        size: wgpu::BufferSize::new(size),
    })
}
