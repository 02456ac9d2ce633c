//! The wgpu device the kernels run on.

use std::future::Future;
use std::pin::pin;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::task::{Context, Poll, Waker};

/// Why the GPU cannot be used, or stopped working.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum GpuError {
    /// No Vulkan adapter exists (no driver, or no device).
    #[error("no Vulkan GPU adapter found (install a Vulkan driver, e.g. mesa-vulkan-drivers for lavapipe)")]
    NoAdapter,
    /// The adapter refused to open a device.
    #[error("the GPU adapter {adapter} refused a device: {reason}")]
    Device {
        /// Adapter name.
        adapter: String,
        /// What wgpu said.
        reason: String,
    },
    /// The device was lost or a readback failed mid-run.
    #[error("the GPU device was lost: {0}")]
    Lost(String),
    /// The input does not fit what the extractor was built for.
    #[error("{0}")]
    Input(String),
}

/// Drives a wgpu future to completion. On native backends they are ready at once or after the
/// device is polled, so a no-op waker and a yielding loop are enough.
pub(crate) fn block_on<F: Future>(future: F) -> F::Output {
    let mut future = pin!(future);
    let mut cx = Context::from_waker(Waker::noop());
    loop {
        if let Poll::Ready(value) = future.as_mut().poll(&mut cx) {
            return value;
        }
        std::thread::yield_now();
    }
}

/// A wgpu device and queue on the first Vulkan adapter, preferring a discrete GPU.
#[derive(Clone, Debug)]
pub struct GpuContext {
    pub(crate) device: wgpu::Device,
    pub(crate) queue: wgpu::Queue,
    info: wgpu::AdapterInfo,
    timestamps: bool,
    lost: Arc<AtomicBool>,
    /// The first error wgpu reported outside a call that returns one (validation, out of memory).
    failure: Arc<std::sync::Mutex<Option<String>>>,
}

impl GpuContext {
    /// Opens the device. [`GpuError::NoAdapter`] when the machine has no Vulkan adapter: callers
    /// then use the CPU path.
    pub fn new() -> Result<Self, GpuError> {
        let instance = wgpu::Instance::new(wgpu::InstanceDescriptor {
            backends: wgpu::Backends::VULKAN,
            ..wgpu::InstanceDescriptor::new_without_display_handle()
        });
        let adapter = block_on(instance.request_adapter(&wgpu::RequestAdapterOptions {
            power_preference: wgpu::PowerPreference::HighPerformance,
            force_fallback_adapter: false,
            compatible_surface: None,
            apply_limit_buckets: false,
        }))
        .map_err(|_| GpuError::NoAdapter)?;
        let info = adapter.get_info();
        let timestamps = adapter.features().contains(wgpu::Features::TIMESTAMP_QUERY);
        let required_features =
            if timestamps { wgpu::Features::TIMESTAMP_QUERY } else { wgpu::Features::empty() };
        let limits = adapter.limits();
        let (device, queue) = block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("orb"),
            required_features,
            required_limits: wgpu::Limits {
                max_storage_buffer_binding_size: limits.max_storage_buffer_binding_size,
                max_buffer_size: limits.max_buffer_size,
                ..wgpu::Limits::default()
            },
            ..Default::default()
        }))
        .map_err(|e| GpuError::Device { adapter: info.name.clone(), reason: e.to_string() })?;
        let lost = Arc::new(AtomicBool::new(false));
        let flag = Arc::clone(&lost);
        device.set_device_lost_callback(move |_, _| flag.store(true, Ordering::Relaxed));
        // wgpu's default handler panics; record the error instead so that the call that caused
        // it returns it and the caller can fall back to the CPU.
        let failure = Arc::new(std::sync::Mutex::new(None));
        let sink = Arc::clone(&failure);
        device.on_uncaptured_error(Arc::new(move |e: wgpu::Error| {
            if let Ok(mut slot) = sink.lock() {
                slot.get_or_insert_with(|| e.to_string());
            }
        }));
        Ok(Self { device, queue, info, timestamps, lost, failure })
    }

    /// The adapter's name and driver, e.g. `NVIDIA H100 80GB HBM3 (NVIDIA 550.54)`.
    pub fn name(&self) -> String {
        let driver = [self.info.driver.as_str(), self.info.driver_info.as_str()]
            .into_iter()
            .filter(|s| !s.is_empty())
            .collect::<Vec<_>>()
            .join(" ");
        if driver.is_empty() { self.info.name.clone() } else { format!("{} ({driver})", self.info.name) }
    }

    /// Whether the adapter is a software rasterizer (lavapipe): correct, never fast.
    pub fn is_software(&self) -> bool {
        self.info.device_type == wgpu::DeviceType::Cpu
    }

    /// Whether per-pass GPU times are measured (the adapter has timestamp queries).
    pub fn has_timestamps(&self) -> bool {
        self.timestamps
    }

    /// Whether the device was lost.
    pub fn is_lost(&self) -> bool {
        self.lost.load(Ordering::Relaxed)
    }

    /// The device's state as a result: lost, or an error wgpu reported since it was opened.
    pub(crate) fn check(&self) -> Result<(), GpuError> {
        if self.is_lost() {
            return Err(GpuError::Lost("the device was lost".into()));
        }
        match self.failure.lock().map(|slot| slot.clone()) {
            Ok(None) => Ok(()),
            Ok(Some(e)) => Err(GpuError::Lost(e)),
            Err(_) => Err(GpuError::Lost("a thread panicked while recording a GPU error".into())),
        }
    }

    /// Nanoseconds per timestamp tick.
    pub(crate) fn timestamp_period(&self) -> f64 {
        f64::from(self.queue.get_timestamp_period())
    }

    /// Waits for `submission` (`None`: everything submitted) and maps the first `size` bytes of
    /// `buffer` for reading.
    pub(crate) fn map_read(
        &self,
        buffer: &wgpu::Buffer,
        size: u64,
        submission: Option<wgpu::SubmissionIndex>,
    ) -> Result<(), GpuError> {
        let (tx, rx) = std::sync::mpsc::channel();
        buffer.map_async(wgpu::MapMode::Read, ..size, move |r| {
            let _ = tx.send(r);
        });
        self.device
            .poll(wgpu::PollType::Wait { submission_index: submission, timeout: None })
            .map_err(|e| GpuError::Lost(e.to_string()))?;
        self.check()?;
        match rx.recv() {
            Ok(Ok(())) => Ok(()),
            Ok(Err(e)) => Err(GpuError::Lost(e.to_string())),
            Err(_) => Err(GpuError::Lost("the readback never completed".to_string())),
        }
    }
}
