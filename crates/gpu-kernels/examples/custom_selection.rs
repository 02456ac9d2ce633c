//! Swapping the CPU stage of the GPU extractor: detection and descriptors stay on the GPU, and
//! the keypoints of each level are chosen by a rule of the user's — here the strongest corners
//! of the level, without ORB-SLAM2's quadtree — instead of `LevelPlan::select`.
//!
//! `cargo run --release -p gpu-kernels --example custom_selection [IMAGE.png]` (default: a
//! synthetic frame). Prints how many keypoints each rule keeps and how far apart they lie.
#![allow(clippy::print_stdout)]

use gpu_kernels::{GpuContext, GpuError, GpuOrbExtractor, LevelSelection};
use orb_features::descriptor::rotation;
use orb_features::orientation::fast_atan2_deg;
use orb_features::quadtree::Quadtree;
use orb_features::{Features, ImageView, LevelKeypoint, OrbParams};

/// Mean distance from each keypoint to its nearest neighbour, level-0 pixels: larger is better
/// spread.
fn spread(features: &Features) -> f64 {
    let k = &features.keypoints;
    let total: f64 = k
        .iter()
        .map(|a| {
            k.iter()
                .filter(|b| !std::ptr::eq(*b, a))
                .map(|b| f64::from((a.x - b.x).hypot(a.y - b.y)))
                .fold(f64::INFINITY, f64::min)
        })
        .sum();
    total / k.len().max(1) as f64
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let image = match std::env::args().nth(1) {
        Some(path) => dataset_io::load_gray(std::path::Path::new(&path), None)?,
        None => synth::Scene::new(synth::SynthConfig::kitti_like(10, 3)).render_frame(5, false).left,
    };
    let (w, h) = (image.width() as usize, image.height() as usize);
    let view = ImageView::packed(image.as_raw(), w, h)?;
    let ctx = match GpuContext::new() {
        Ok(ctx) => ctx,
        Err(GpuError::NoAdapter) => {
            println!("no Vulkan adapter: nothing to show (install mesa-vulkan-drivers for lavapipe)");
            return Ok(());
        }
        Err(e) => return Err(e.into()),
    };
    let mut gpu = GpuOrbExtractor::new(&ctx, OrbParams::default(), w, h, 1)?;
    let mut found = Vec::new();
    gpu.detect(&[view], &mut found)?;
    let plans = gpu.plans();

    // ORB-SLAM2's rule.
    let mut tree = Quadtree::default();
    let quadtree: Vec<LevelSelection> = found
        .iter()
        .zip(&plans)
        .map(|(f, plan)| {
            let mut s = LevelSelection::default();
            plan.select(f, &mut tree, &mut s);
            s
        })
        .collect();

    // The user's rule: the strongest `wanted` corners of each level.
    let strongest: Vec<LevelSelection> = found
        .iter()
        .zip(&plans)
        .map(|(f, plan)| {
            let Some(grid) = plan.grid else { return LevelSelection::default() };
            let mut order: Vec<usize> = (0..f.candidates.len()).collect();
            order.sort_by(|&a, &b| f.candidates[b].response.total_cmp(&f.candidates[a].response));
            order.truncate(plan.wanted);
            let mut s = LevelSelection::default();
            for k in order {
                let c = f.candidates[k];
                let (m_10, m_01) = f.moments[k];
                let angle_deg = fast_atan2_deg(m_01 as f32, m_10 as f32);
                s.keypoints.push(LevelKeypoint {
                    x: c.x + grid.min_border as f32,
                    y: c.y + grid.min_border as f32,
                    response: c.response,
                    angle_deg,
                });
                s.rotations.push(rotation(angle_deg));
            }
            s
        })
        .collect();

    let mut out = Vec::new();
    println!("{w}×{h} on {}", ctx.name());
    for (name, selections) in [("quadtree (ORB-SLAM2)", &quadtree), ("strongest per level", &strongest)] {
        // The GPU computes the descriptors of whichever keypoints were chosen.
        gpu.describe(selections, &mut out)?;
        println!(
            "{name:>22}: {} keypoints, {} descriptors, nearest neighbour {:.1} px on average",
            out[0].keypoints.len(),
            out[0].descriptors.len(),
            spread(&out[0])
        );
    }
    Ok(())
}
