//! Writing synthetic sequences in the KITTI and TUM RGB-D layouts, and caching them.

use std::io::Cursor;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};

use dataset_io::{GrayImage, TrajectoryFormat, write_atomically, write_trajectory};
use geometry::Trajectory;
use image::ImageEncoder;
use image::codecs::png::{CompressionType, FilterType, PngEncoder};

use crate::rng::hash;
use crate::{Scene, SynthConfig, WorldOptions};

/// Bumped whenever the generator's output changes, so that caches are rebuilt.
const GENERATOR_VERSION: u32 = 7;
const COMPLETE_MARKER: &str = ".synth-complete";

/// Which folder layout to write. A world with traffic also gets the masks of what moves beside
/// the images: `mask_0/`, `mask_1/` (KITTI) or `mask/` (TUM), 8-bit PNGs, 255 where a moving
/// object is seen.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Layout {
    /// KITTI odometry `sequences/NN`: `image_0`, `image_1`, `calib.txt`, `times.txt`, `poses.txt`.
    KittiStereo,
    /// The same without `image_1`.
    KittiMono,
    /// TUM RGB-D: `rgb/`, `depth/` (16-bit millimetres), `rgb.txt`, `depth.txt`,
    /// `groundtruth.txt`.
    TumRgbd,
}

/// Why a sequence could not be written.
#[derive(Debug, thiserror::Error)]
pub enum SynthError {
    /// A file could not be written.
    #[error(transparent)]
    Io(#[from] dataset_io::Error),
    /// An image could not be encoded.
    #[error("{}: cannot encode: {message}", path.display())]
    Encode {
        /// The image file.
        path: PathBuf,
        /// What the encoder said.
        message: String,
    },
    /// The configuration cannot be rendered.
    #[error("invalid synthetic configuration: {0}")]
    Invalid(String),
}

/// Depth image units per metre: millimetres, as many RGB-D cameras write them, so that 16 bits
/// reach 65 m of a street scene (TUM's Kinect scale, 5000 per metre, stops at 13 m, where the
/// street has barely begun). `settings.yaml` says it as `DepthMapFactor`, which readers follow.
pub const DEPTH_PER_METRE: f32 = 1000.0;

fn png_bytes(
    path: &Path,
    width: u32,
    height: u32,
    data: &[u8],
    color: image::ExtendedColorType,
) -> Result<Vec<u8>, SynthError> {
    let mut out = Vec::new();
    PngEncoder::new_with_quality(Cursor::new(&mut out), CompressionType::Fast, FilterType::Sub)
        .write_image(data, width, height, color)
        .map_err(|e| SynthError::Encode { path: path.to_path_buf(), message: e.to_string() })?;
    Ok(out)
}

fn write_gray(path: &Path, image: &GrayImage) -> Result<(), SynthError> {
    let bytes = png_bytes(path, image.width(), image.height(), image.as_raw(), image::ExtendedColorType::L8)?;
    Ok(write_atomically(path, &bytes)?)
}

fn write_depth(path: &Path, width: u32, height: u32, depth_m: &[f32]) -> Result<(), SynthError> {
    let mut bytes = Vec::with_capacity(depth_m.len() * 2);
    for &z in depth_m {
        let v = z * DEPTH_PER_METRE;
        // Beyond 65.5 m a 16-bit depth cannot say it: 0 means "no depth", as on a real sensor.
        let value: u16 = if z > 0.0 && v < 65535.0 { v.round() as u16 } else { 0 };
        bytes.extend_from_slice(&value.to_ne_bytes());
    }
    // The encoder takes 16-bit samples in native byte order and writes them big-endian.
    let png = png_bytes(path, width, height, &bytes, image::ExtendedColorType::L16)?;
    Ok(write_atomically(path, &png)?)
}

fn settings_yaml(config: &SynthConfig, rgbd: bool) -> String {
    let k = &config.intrinsics;
    let mut text = format!(
        "%YAML:1.0\n# Written by `slam synth`: the camera of this synthetic sequence, ORB-SLAM2 style.\n\
Camera.fx: {}\nCamera.fy: {}\nCamera.cx: {}\nCamera.cy: {}\n\
Camera.k1: 0.0\nCamera.k2: 0.0\nCamera.p1: 0.0\nCamera.p2: 0.0\n\
Camera.width: {}\nCamera.height: {}\nCamera.fps: {}\nCamera.bf: {}\nCamera.RGB: 1\nThDepth: {}\n",
        k.fx,
        k.fy,
        k.cx,
        k.cy,
        k.width,
        k.height,
        config.rate_hz,
        config.baseline_m * k.fx,
        if rgbd { 40.0 } else { 35.0 },
    );
    if rgbd {
        text += &format!("DepthMapFactor: {DEPTH_PER_METRE}\n");
    }
    text += "ORBextractor.nFeatures: 2000\nORBextractor.scaleFactor: 1.2\nORBextractor.nLevels: 8\n\
ORBextractor.iniThFAST: 20\nORBextractor.minThFAST: 7\n";
    text
}

fn timestamps(config: &SynthConfig) -> Vec<f64> {
    (0..config.trajectory.len()).map(|i| i as f64 / config.rate_hz).collect()
}

/// Renders every frame of `scene` into `dir` in `layout` on `threads` threads, calling
/// `progress(done)` after each frame. Each file is written atomically; the folder is complete once
/// its `.synth-complete` marker exists.
pub fn write_sequence(
    scene: &Scene,
    dir: &Path,
    layout: Layout,
    threads: usize,
    progress: &(dyn Fn(usize) + Sync),
) -> Result<(), SynthError> {
    let config = scene.config();
    if config.trajectory.is_empty() {
        return Err(SynthError::Invalid("the trajectory has no poses".into()));
    }
    if config.rate_hz.is_nan()
        || config.rate_hz <= 0.0
        || config.intrinsics.width == 0
        || config.intrinsics.height == 0
    {
        return Err(SynthError::Invalid("rate and image size must be positive".into()));
    }
    let mkdir = |p: &Path| {
        std::fs::create_dir_all(p).map_err(|e| dataset_io::Error::Io { path: p.to_path_buf(), error: e })
    };
    let _ = std::fs::remove_file(dir.join(COMPLETE_MARKER));
    let times = timestamps(config);
    let ground_truth = Trajectory::from_stamped(times.clone(), config.trajectory.clone())
        .map_err(|e| SynthError::Invalid(e.to_string()))?;
    let masks = config.world.traffic.is_some();
    match layout {
        Layout::KittiStereo | Layout::KittiMono => {
            mkdir(&dir.join("image_0"))?;
            if layout == Layout::KittiStereo {
                mkdir(&dir.join("image_1"))?;
            }
            if masks {
                mkdir(&dir.join("mask_0"))?;
                if layout == Layout::KittiStereo {
                    mkdir(&dir.join("mask_1"))?;
                }
            }
            let k = &config.intrinsics;
            let p0 = format!("{:.12e} 0 {:.12e} 0 0 {:.12e} {:.12e} 0 0 0 1 0", k.fx, k.cx, k.fy, k.cy);
            let p1 = format!(
                "{:.12e} 0 {:.12e} {:.12e} 0 {:.12e} {:.12e} 0 0 0 1 0",
                k.fx,
                k.cx,
                -k.fx * config.baseline_m,
                k.fy,
                k.cy
            );
            write_atomically(
                &dir.join("calib.txt"),
                format!("P0: {p0}\nP1: {p1}\nP2: {p0}\nP3: {p1}\n").as_bytes(),
            )?;
            let lines: String = times.iter().map(|t| format!("{t:.6e}\n")).collect();
            write_atomically(&dir.join("times.txt"), lines.as_bytes())?;
            write_trajectory(&dir.join("poses.txt"), &ground_truth, TrajectoryFormat::Kitti)?;
            write_atomically(&dir.join("settings.yaml"), settings_yaml(config, false).as_bytes())?;
        }
        Layout::TumRgbd => {
            mkdir(&dir.join("rgb"))?;
            mkdir(&dir.join("depth"))?;
            if masks {
                mkdir(&dir.join("mask"))?;
            }
            let list = |folder: &str| -> String {
                let mut s = format!("# {folder} images of a synthetic sequence\n# timestamp filename\n");
                for t in &times {
                    s += &format!("{t:.6} {folder}/{t:.6}.png\n");
                }
                s
            };
            write_atomically(&dir.join("rgb.txt"), list("rgb").as_bytes())?;
            write_atomically(&dir.join("depth.txt"), list("depth").as_bytes())?;
            write_trajectory(&dir.join("groundtruth.txt"), &ground_truth, TrajectoryFormat::Tum)?;
            write_atomically(&dir.join("settings.yaml"), settings_yaml(config, true).as_bytes())?;
        }
    }

    let next = AtomicUsize::new(0);
    let done = AtomicUsize::new(0);
    let failure: Mutex<Option<SynthError>> = Mutex::new(None);
    let worker = || {
        loop {
            let index = next.fetch_add(1, Ordering::Relaxed);
            if index >= scene.len() || failure.lock().map_or(true, |f| f.is_some()) {
                return;
            }
            let result = (|| -> Result<(), SynthError> {
                let frame = scene.render_frame(index, layout == Layout::KittiStereo);
                match layout {
                    Layout::KittiStereo | Layout::KittiMono => {
                        write_gray(&dir.join(format!("image_0/{index:06}.png")), &frame.left)?;
                        if let Some(right) = &frame.right {
                            write_gray(&dir.join(format!("image_1/{index:06}.png")), right)?;
                        }
                        if let Some(mask) = &frame.left_mask {
                            write_gray(&dir.join(format!("mask_0/{index:06}.png")), mask)?;
                        }
                        if let Some(mask) = &frame.right_mask {
                            write_gray(&dir.join(format!("mask_1/{index:06}.png")), mask)?;
                        }
                    }
                    Layout::TumRgbd => {
                        let t = times[index];
                        write_gray(&dir.join(format!("rgb/{t:.6}.png")), &frame.left)?;
                        if let Some(mask) = &frame.left_mask {
                            write_gray(&dir.join(format!("mask/{t:.6}.png")), mask)?;
                        }
                        let k = &config.intrinsics;
                        write_depth(
                            &dir.join(format!("depth/{t:.6}.png")),
                            k.width,
                            k.height,
                            &frame.depth_m,
                        )?;
                    }
                }
                Ok(())
            })();
            match result {
                Ok(()) => progress(done.fetch_add(1, Ordering::Relaxed) + 1),
                Err(e) => {
                    if let Ok(mut slot) = failure.lock() {
                        slot.get_or_insert(e);
                    }
                    return;
                }
            }
        }
    };
    std::thread::scope(|s| {
        for _ in 1..threads.max(1) {
            s.spawn(worker);
        }
        worker();
    });
    if let Some(error) = failure.into_inner().ok().flatten() {
        return Err(error);
    }
    write_atomically(&dir.join(COMPLETE_MARKER), describe(config, layout).as_bytes())?;
    Ok(())
}

/// A text that changes whenever anything that affects the output changes.
fn describe(config: &SynthConfig, layout: Layout) -> String {
    let poses = config
        .trajectory
        .iter()
        .flat_map(|p| {
            let t = p.translation.vector;
            let q = p.rotation.coords;
            [t.x, t.y, t.z, q.x, q.y, q.z, q.w]
        })
        .map(f64::to_bits)
        .collect::<Vec<u64>>();
    let mut text = format!(
        "synth v{GENERATOR_VERSION}\nlayout {layout:?}\nseed {}\nframes {}\nintrinsics {:?}\nbaseline {}\nrate {}\nsensor {:?}\nposes {:016x}\n",
        config.seed,
        config.trajectory.len(),
        config.intrinsics,
        config.baseline_m,
        config.rate_hz,
        config.sensor,
        hash(&poses)
    );
    if config.world != WorldOptions::default() {
        text += &format!("world {:?}\n", config.world);
    }
    text
}

/// The folder of the sequence `config` in `layout` under `cache_root`, rendering it first unless a
/// complete one for the same configuration is there. Returns the folder and whether it was rendered.
pub fn cached_sequence(
    cache_root: &Path,
    config: &SynthConfig,
    layout: Layout,
    threads: usize,
    progress: &(dyn Fn(usize) + Sync),
) -> Result<(PathBuf, bool), SynthError> {
    let description = describe(config, layout);
    let key = hash(&description.bytes().map(u64::from).collect::<Vec<_>>());
    let dir = cache_root.join(format!("{key:016x}"));
    if std::fs::read_to_string(dir.join(COMPLETE_MARKER)).is_ok_and(|d| d == description) {
        return Ok((dir, false));
    }
    let scene = Scene::new(config.clone());
    write_sequence(&scene, &dir, layout, threads, progress)?;
    Ok((dir, true))
}
