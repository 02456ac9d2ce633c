//! The format-independent view of a dataset: frame records, lazy loading, prefetching.

use std::ops::Range;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use geometry::Trajectory;

use crate::euroc::EurocCalibration;
use crate::images::{DepthImage, GrayImage, image_size, load_depth, load_gray};
use crate::kitti::KittiCalibration;
use crate::{Error, Result};

/// The dataset layouts this crate reads.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DatasetFormat {
    /// KITTI odometry `sequences/NN`: `image_0`, `image_1`, `calib.txt`, `times.txt`.
    Kitti,
    /// EuRoC MAV: `mav0/cam0`, `mav0/cam1` with `data.csv` and `sensor.yaml`.
    Euroc,
    /// TUM RGB-D: `rgb.txt`, `depth.txt`, `groundtruth.txt`.
    Tum,
}

impl std::str::FromStr for DatasetFormat {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        match s.to_ascii_lowercase().as_str() {
            "kitti" => Ok(Self::Kitti),
            "euroc" => Ok(Self::Euroc),
            "tum" => Ok(Self::Tum),
            other => Err(format!("unknown dataset format `{other}` (expected kitti, euroc or tum)")),
        }
    }
}

/// Calibration found in the dataset folder itself (settings files may add to it).
#[derive(Clone, Debug, PartialEq)]
#[expect(clippy::large_enum_variant, reason = "one value per opened sequence, never copied in a loop")]
pub enum Calibration {
    /// KITTI `calib.txt`.
    Kitti(KittiCalibration),
    /// EuRoC `sensor.yaml` of each camera.
    Euroc(EurocCalibration),
    /// TUM RGB-D folders carry no calibration: it comes from the settings file.
    None,
}

/// Where one frame's images are, before any is decoded.
#[derive(Clone, Debug, PartialEq)]
pub struct FrameRecord {
    /// Position in the sequence, from 0.
    pub index: usize,
    /// Capture time, seconds.
    pub timestamp_s: f64,
    /// The left (or only) image.
    pub left: PathBuf,
    /// The right image of a stereo pair.
    pub right: Option<PathBuf>,
    /// The depth image of an RGB-D pair.
    pub depth: Option<PathBuf>,
}

/// A decoded frame.
#[derive(Debug)]
pub struct Frame {
    /// Position in the sequence, from 0.
    pub index: usize,
    /// Capture time, seconds.
    pub timestamp_s: f64,
    /// The left (or only) image, 8-bit gray.
    pub left: GrayImage,
    /// The right image, when the record has one and it could be read.
    pub right: Option<GrayImage>,
    /// The depth image, when the record has one and it could be read.
    pub depth: Option<DepthImage>,
    /// Why a right or depth image named by the record is missing here: the frame is still usable
    /// from its left image alone.
    pub warnings: Vec<Error>,
}

/// An opened dataset: frame records, calibration and ground truth; images are decoded on demand.
#[derive(Clone, Debug)]
pub struct Sequence {
    format: DatasetFormat,
    root: PathBuf,
    frames: Vec<FrameRecord>,
    calibration: Calibration,
    ground_truth: Option<Trajectory>,
    image_size: (u32, u32),
    warnings: Vec<String>,
}

/// Timestamp problems reported at most, before a count of the rest.
const MAX_TIMESTAMP_WARNINGS: usize = 10;

/// The file a layout's frame timestamps come from, for messages.
fn timestamp_file(root: &Path, format: DatasetFormat) -> PathBuf {
    match format {
        DatasetFormat::Kitti => root.join("times.txt"),
        DatasetFormat::Tum => root.join("rgb.txt"),
        DatasetFormat::Euroc if root.join("mav0").is_dir() => root.join("mav0/cam0/data.csv"),
        DatasetFormat::Euroc => root.join("cam0/data.csv"),
    }
}

/// One line per frame whose timestamp is not after the one before it (a duplicate, or a frame
/// out of order), the first [`MAX_TIMESTAMP_WARNINGS`] of them and a count of the rest.
fn timestamp_warnings(frames: &[FrameRecord], file: &Path) -> Vec<String> {
    let late: Vec<(&FrameRecord, &FrameRecord)> =
        frames.windows(2).filter(|w| w[1].timestamp_s <= w[0].timestamp_s).map(|w| (&w[0], &w[1])).collect();
    let mut out: Vec<String> = late
        .iter()
        .take(MAX_TIMESTAMP_WARNINGS)
        .map(|(before, frame)| {
            format!(
                "{}: frame {} at {} s is not after frame {} at {} s; frames are processed in the order listed",
                file.display(),
                frame.index,
                frame.timestamp_s,
                before.index,
                before.timestamp_s
            )
        })
        .collect();
    if late.len() > MAX_TIMESTAMP_WARNINGS {
        out.push(format!(
            "{}: {} more frames whose timestamp is not after the one before",
            file.display(),
            late.len() - MAX_TIMESTAMP_WARNINGS
        ));
    }
    out
}

impl Sequence {
    /// Opens a dataset folder in the given layout.
    pub fn open(root: &Path, format: DatasetFormat) -> Result<Self> {
        let (frames, calibration, ground_truth) = match format {
            DatasetFormat::Kitti => crate::kitti::open(root)?,
            DatasetFormat::Euroc => crate::euroc::open(root)?,
            DatasetFormat::Tum => crate::tum::open(root)?,
        };
        let first = frames.first().ok_or_else(|| Error::invalid(root, "the dataset has no frames"))?;
        let image_size = image_size(&first.left)?;
        let warnings = timestamp_warnings(&frames, &timestamp_file(root, format));
        Ok(Self { format, root: root.to_path_buf(), frames, calibration, ground_truth, image_size, warnings })
    }

    /// What is odd about the folder but does not stop a run: frames whose timestamp is not after
    /// the previous one (duplicates, or out of order), each naming the file. Frames stay in the
    /// order the files list them.
    pub fn warnings(&self) -> &[String] {
        &self.warnings
    }

    /// Guesses the layout of a folder from the files in it.
    pub fn detect_format(root: &Path) -> Result<DatasetFormat> {
        if root.join("calib.txt").is_file() || root.join("times.txt").is_file() {
            Ok(DatasetFormat::Kitti)
        } else if root.join("mav0").is_dir() || root.join("cam0").join("data.csv").is_file() {
            Ok(DatasetFormat::Euroc)
        } else if root.join("rgb.txt").is_file() {
            Ok(DatasetFormat::Tum)
        } else {
            Err(Error::invalid(
                root,
                "not a KITTI (calib.txt, times.txt), EuRoC (mav0/) or TUM RGB-D (rgb.txt) dataset folder",
            ))
        }
    }

    /// The layout the sequence was read in.
    pub fn format(&self) -> DatasetFormat {
        self.format
    }

    /// The dataset folder.
    pub fn root(&self) -> &Path {
        &self.root
    }

    /// Every frame, in capture order.
    pub fn frames(&self) -> &[FrameRecord] {
        &self.frames
    }

    /// Number of frames.
    pub fn len(&self) -> usize {
        self.frames.len()
    }

    /// Whether there are no frames (never true for an opened sequence).
    pub fn is_empty(&self) -> bool {
        self.frames.is_empty()
    }

    /// The calibration the dataset folder carries.
    pub fn calibration(&self) -> &Calibration {
        &self.calibration
    }

    /// Ground-truth `world_from_camera` of the left camera, stamped in seconds, when the dataset has
    /// it. For KITTI it covers every line of `times.txt`, which may be more than the frames present.
    pub fn ground_truth(&self) -> Option<&Trajectory> {
        self.ground_truth.as_ref()
    }

    /// `(width, height)` of the first left image; every image of the sequence must have it.
    pub fn image_size(&self) -> (u32, u32) {
        self.image_size
    }

    /// Decodes frame `index`. A missing or broken left image is an error; a missing or broken right
    /// or depth image becomes a warning in [`Frame::warnings`].
    pub fn load(&self, index: usize) -> Result<Frame> {
        let record = self.frames.get(index).ok_or_else(|| {
            Error::invalid(&self.root, format!("frame {index} asked of a sequence of {}", self.frames.len()))
        })?;
        let size = Some(self.image_size);
        let left = load_gray(&record.left, size)?;
        let mut warnings = Vec::new();
        let right = record.right.as_ref().and_then(|p| load_gray(p, size).map_err(|e| warnings.push(e)).ok());
        let depth =
            record.depth.as_ref().and_then(|p| load_depth(p, size).map_err(|e| warnings.push(e)).ok());
        Ok(Frame { index: record.index, timestamp_s: record.timestamp_s, left, right, depth, warnings })
    }

    /// Decodes the frames of `range` on a background thread, keeping up to `depth` decoded frames
    /// ready. The thread stops when the iterator is dropped. Fails only if no thread can be started.
    pub fn prefetch(self: &Arc<Self>, range: Range<usize>, depth: usize) -> Result<Prefetch> {
        let (sender, receiver) = crossbeam_channel::bounded(depth.max(1));
        let sequence = Arc::clone(self);
        let range = range.start.min(self.len())..range.end.min(self.len());
        let worker = std::thread::Builder::new()
            .name("dataset-prefetch".into())
            .spawn(move || {
                for index in range {
                    if sender.send(sequence.load(index)).is_err() {
                        break;
                    }
                }
            })
            .map_err(|e| Error::io(&self.root, e))?;
        Ok(Prefetch { receiver, worker: Some(worker) })
    }
}

/// Frames decoded ahead on a background thread, in order; see [`Sequence::prefetch`].
pub struct Prefetch {
    receiver: crossbeam_channel::Receiver<Result<Frame>>,
    worker: Option<std::thread::JoinHandle<()>>,
}

impl Iterator for Prefetch {
    type Item = Result<Frame>;

    fn next(&mut self) -> Option<Self::Item> {
        self.receiver.recv().ok()
    }
}

impl Drop for Prefetch {
    fn drop(&mut self) {
        // Disconnect first so that a worker blocked on a full channel wakes up and exits.
        let (_, empty) = crossbeam_channel::bounded(0);
        drop(std::mem::replace(&mut self.receiver, empty));
        if let Some(worker) = self.worker.take() {
            let _ = worker.join();
        }
    }
}
