//! Reading and writing the data SLAM runs on.
//!
//! - Datasets: KITTI odometry, EuRoC MAV and TUM RGB-D folders, opened as a [`Sequence`] of frame
//!   records whose images are decoded on demand ([`Sequence::load`]) or ahead of time on a
//!   background thread ([`Sequence::prefetch`]).
//! - ORB-SLAM2 settings files ([`Settings`]) and the OpenCV YAML subset they are written in
//!   ([`yaml`]).
//! - Trajectories in KITTI, TUM and EuRoC formats ([`read_trajectory`], [`write_trajectory`]).
//! - 3-D pose graphs in g2o's format ([`read_g2o`], [`write_g2o`]).
//!
//! Every error names the file and, for text files, the line ([`Error`]). Nothing here panics on bad
//! input, and every file this crate writes is written atomically ([`write_atomically`]).

mod atomic;
mod error;
mod euroc;
mod g2o;
mod images;
mod kitti;
mod sequence;
mod settings;
mod text;
mod trajectory_io;
mod tum;
pub mod yaml;

pub use atomic::write_atomically;
pub use error::{Error, Result};
pub use euroc::{EurocCalibration, EurocCamera, camera_trajectory};
pub use g2o::{G2oEdge, G2oGraph, read_g2o, write_g2o};
pub use images::{DepthImage, GrayImage, gray_from_rgb, image_size, load_depth, load_gray};
pub use kitti::{KittiCalibration, read_timestamps};
pub use sequence::{Calibration, DatasetFormat, Frame, FrameRecord, Prefetch, Sequence};
pub use settings::{CameraSettings, OrbSettings, RectificationSide, Settings};
pub use trajectory_io::{TrajectoryFormat, detect_trajectory_format, read_trajectory, write_trajectory};
pub use tum::{MAX_RGB_DEPTH_DIFFERENCE_S, associate_one_to_one};

/// The README's example, compiled and run as a doctest.
#[cfg(doctest)]
#[doc = include_str!("../README.md")]
pub struct ReadmeDoctests;
