//! ORB extraction as a dataflow graph (Fig. 4 of Data Flow ORB-SLAM): per pyramid level
//! `resize → FAST → cells → quadtree → angle`, `resize → gaussian`, `angle + gaussian →
//! descriptor`, `angle → scale`, then one `merge`. Node names are `resize/L`, `fast/L`,
//! `cells/L`, `quadtree/L`, `angle/L`, `gaussian/L`, `descriptor/L`, `scale/L` and `merge`, so
//! that another crate can add a GPU implementation to a node or a user can replace one.

use std::sync::Arc;

use vx_graph::{DataId, GraphBuilder, GraphError, Target};

use crate::blur::BlurScratch;
use crate::descriptor::Descriptor;
use crate::extractor::{
    DetectScratch, ExtractError, Features, Keypoint, LevelKeypoint, MIN_IMAGE_SIDE, blur_level,
    cell_candidates, compute_descriptors, compute_orientations, distribute_candidates, fast_scores,
    scale_keypoints,
};
use crate::image::{ImageView, PaddedImage};
use crate::params::OrbParams;
use crate::pyramid::{EDGE_THRESHOLD, ResizeScratch, resize_linear};
use crate::quadtree::{Candidate, Quadtree};

/// An owned 8-bit gray image, the graph's input.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct GrayFrame {
    /// Pixels, row-major, `width × height`.
    pub data: Vec<u8>,
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
}

/// A pyramid level with its resize scratch.
#[derive(Default)]
pub struct LevelImage {
    /// The level, with its reflected border.
    pub image: PaddedImage,
    scratch: ResizeScratch,
}

/// The FAST score map of a level at the first threshold.
#[derive(Default)]
pub struct ScoreMap {
    /// Scores, row-major over the level's interior.
    pub scores: Vec<u8>,
}

/// The corners of the cells of a level, before distribution.
#[derive(Default)]
pub struct CellCorners {
    /// Candidates in cell-grid coordinates.
    pub candidates: Vec<Candidate>,
    scratch: DetectScratch,
}

/// The keypoints the quadtree kept in a level, before orientation.
#[derive(Default)]
pub struct KeptKeypoints {
    /// Level coordinates, angle 0.
    pub keypoints: Vec<LevelKeypoint>,
    tree: Quadtree,
}

/// The blurred copy of a level.
#[derive(Default)]
pub struct Blurred {
    /// Pixels, tightly packed, the level's size.
    pub pixels: Vec<u8>,
    scratch: BlurScratch,
}

/// The scaled keypoints and descriptors of one level, merged at the end.
type LevelOutputs = (DataId<Vec<Keypoint>>, DataId<Vec<Descriptor>>);

/// A verified extraction graph with the handles of its input and output.
pub struct BuiltOrbGraph {
    /// The graph.
    pub graph: Arc<vx_graph::Graph>,
    /// The image to extract from.
    pub input: DataId<GrayFrame>,
    /// The features.
    pub output: DataId<Features>,
    /// The pyramid levels, finest first (what stereo matching reads after a run).
    pub levels: Vec<DataId<LevelImage>>,
}

/// The extraction graph, ready to build, with the handles of its input and output.
pub struct OrbGraph {
    /// The graph's declarations; nodes can be given other implementations before building.
    pub builder: GraphBuilder,
    /// The image to extract from.
    pub input: DataId<GrayFrame>,
    /// The features, in [`crate::OrbExtractor`]'s order.
    pub output: DataId<Features>,
    /// The pyramid levels, finest first.
    pub levels: Vec<DataId<LevelImage>>,
}

/// The handles of one image's extraction declared into a larger graph by [`OrbGraph::declare`].
#[derive(Clone, Debug)]
pub struct OrbHandles {
    /// The image to extract from.
    pub input: DataId<GrayFrame>,
    /// The features, in [`crate::OrbExtractor`]'s order.
    pub output: DataId<Features>,
    /// The pyramid levels, finest first.
    pub levels: Vec<DataId<LevelImage>>,
}

impl OrbGraph {
    /// Declares the extraction of `params` for images of `width × height`.
    pub fn new(params: OrbParams, width: usize, height: usize) -> Result<Self, ExtractError> {
        let mut builder = GraphBuilder::new();
        let OrbHandles { input, output, levels } = Self::declare(&mut builder, "", params, width, height)?;
        Ok(Self { builder, input, output, levels })
    }

    /// Declares one image's extraction into `g`, every data object and node name starting with
    /// `prefix` (`left/` and `right/` make a stereo pair's graph: one run per frame, the two
    /// images' levels in parallel). With an empty prefix the names are those of the module doc.
    pub fn declare(
        g: &mut GraphBuilder,
        prefix: &str,
        params: OrbParams,
        width: usize,
        height: usize,
    ) -> Result<OrbHandles, ExtractError> {
        params.validate()?;
        if width < MIN_IMAGE_SIDE || height < MIN_IMAGE_SIDE {
            return Err(ExtractError::TooSmall { width, height, min: MIN_IMAGE_SIDE });
        }
        let scales = params.scales();
        let per_level = params.features_per_level();
        let (ini, min) = (params.ini_th_fast, params.min_th_fast);
        let input = g.input(&format!("{prefix}image"), GrayFrame::default);
        g.set_shape(input, &[width, height]);
        let output = g.data(&format!("{prefix}features"), Features::default);
        let mut levels = Vec::with_capacity(scales.len());
        let mut previous: Option<DataId<LevelImage>> = None;
        let mut merged: Vec<LevelOutputs> = Vec::new();
        for (l, &scale) in scales.iter().enumerate() {
            let inv = 1.0 / scale;
            let (w, h) = (
                (width as f32 * inv).round_ties_even() as usize,
                (height as f32 * inv).round_ties_even() as usize,
            );
            let level = g.data(&format!("{prefix}level/{l}"), LevelImage::default);
            g.set_shape(level, &[w, h]);
            levels.push(level);
            let scores = g.data(&format!("{prefix}scores/{l}"), ScoreMap::default);
            let cells = g.data(&format!("{prefix}cells/{l}"), CellCorners::default);
            let keys = g.data(&format!("{prefix}keys/{l}"), KeptKeypoints::default);
            let oriented = g.data(&format!("{prefix}oriented/{l}"), Vec::<LevelKeypoint>::new);
            let blurred = g.data(&format!("{prefix}blurred/{l}"), Blurred::default);
            let descriptors = g.data(&format!("{prefix}descriptors/{l}"), Vec::<Descriptor>::new);
            let scaled = g.data(&format!("{prefix}scaled/{l}"), Vec::<Keypoint>::new);

            match previous {
                None => g
                    .node(&format!("{prefix}resize/0"))
                    .reads_shaped(input, &[width, height])
                    .writes(level)
                    .kernel(Target::Cpu, move |ctx| {
                        let frame = ctx.read(input)?;
                        let view = ImageView::packed(&frame.data, frame.width, frame.height)
                            .map_err(|e| e.to_string())?;
                        let mut out = ctx.write(level)?;
                        out.image.reshape(frame.width, frame.height, EDGE_THRESHOLD);
                        for y in 0..frame.height {
                            out.image.interior_row_mut(y).copy_from_slice(view.row(y));
                        }
                        out.image.fill_border_reflect101();
                        Ok(())
                    })
                    .add(),
                Some(finer) => g
                    .node(&format!("{prefix}resize/{l}"))
                    .reads(finer)
                    .writes(level)
                    .kernel(Target::Cpu, move |ctx| {
                        let src = ctx.read(finer)?;
                        let mut out = ctx.write(level)?;
                        let LevelImage { image, scratch } = &mut *out;
                        image.reshape(w, h, EDGE_THRESHOLD);
                        resize_linear(src.image.interior(), image, scratch);
                        image.fill_border_reflect101();
                        Ok(())
                    })
                    .add(),
            }
            g.node(&format!("{prefix}fast/{l}"))
                .reads(level)
                .writes(scores)
                .kernel(Target::Cpu, move |ctx| {
                    let level = ctx.read(level)?;
                    let mut out = ctx.write(scores)?;
                    fast_scores(&level.image, min, &mut out.scores);
                    Ok(())
                })
                .add();
            g.node(&format!("{prefix}cells/{l}"))
                .reads(level)
                .reads(scores)
                .writes(cells)
                .kernel(Target::Cpu, move |ctx| {
                    let (level, map) = (ctx.read(level)?, ctx.read(scores)?);
                    let mut out = ctx.write(cells)?;
                    let CellCorners { candidates, scratch } = &mut *out;
                    cell_candidates(&level.image, &map.scores, ini, min, scratch, candidates);
                    Ok(())
                })
                .add();
            let wanted = per_level[l];
            g.node(&format!("{prefix}quadtree/{l}"))
                .reads(level)
                .reads(cells)
                .writes(keys)
                .kernel(Target::Cpu, move |ctx| {
                    let (level, cells) = (ctx.read(level)?, ctx.read(cells)?);
                    let mut out = ctx.write(keys)?;
                    let KeptKeypoints { keypoints, tree } = &mut *out;
                    distribute_candidates(&level.image, &cells.candidates, wanted, tree, keypoints);
                    Ok(())
                })
                .add();
            g.node(&format!("{prefix}angle/{l}"))
                .reads(level)
                .reads(keys)
                .writes(oriented)
                .kernel(Target::Cpu, move |ctx| {
                    let (level, keys) = (ctx.read(level)?, ctx.read(keys)?);
                    let mut out = ctx.write(oriented)?;
                    out.clear();
                    out.extend_from_slice(&keys.keypoints);
                    compute_orientations(&level.image, &mut out);
                    Ok(())
                })
                .add();
            g.node(&format!("{prefix}gaussian/{l}"))
                .reads(level)
                .writes(blurred)
                .kernel(Target::Cpu, move |ctx| {
                    let level = ctx.read(level)?;
                    let mut out = ctx.write(blurred)?;
                    let Blurred { pixels, scratch } = &mut *out;
                    blur_level(&level.image, pixels, scratch);
                    Ok(())
                })
                .add();
            g.node(&format!("{prefix}descriptor/{l}"))
                .reads(blurred)
                .reads(oriented)
                .writes(descriptors)
                .kernel(Target::Cpu, move |ctx| {
                    let (blurred, keys) = (ctx.read(blurred)?, ctx.read(oriented)?);
                    let mut out = ctx.write(descriptors)?;
                    out.clear();
                    compute_descriptors(&blurred.pixels, w, &keys, &mut out);
                    Ok(())
                })
                .add();
            g.node(&format!("{prefix}scale/{l}"))
                .reads(oriented)
                .writes(scaled)
                .kernel(Target::Cpu, move |ctx| {
                    let keys = ctx.read(oriented)?;
                    let mut out = ctx.write(scaled)?;
                    out.clear();
                    scale_keypoints(&keys, l, scale, &mut out);
                    Ok(())
                })
                .add();
            merged.push((scaled, descriptors));
            previous = Some(level);
        }
        let parts = Arc::new(merged);
        let mut merge = g.node(&format!("{prefix}merge"));
        for &(k, d) in parts.iter() {
            merge = merge.reads(k).reads(d);
        }
        merge
            .writes(output)
            .kernel(Target::Cpu, move |ctx| {
                let mut out = ctx.write(output)?;
                out.keypoints.clear();
                out.descriptors.clear();
                for &(k, d) in parts.iter() {
                    out.keypoints.extend_from_slice(&ctx.read(k)?);
                    out.descriptors.extend_from_slice(&ctx.read(d)?);
                }
                Ok(())
            })
            .add();
        Ok(OrbHandles { input, output, levels })
    }

    /// Verifies the graph (preferring `target` where a node has it) and returns it with its handles.
    pub fn build(self, target: Target) -> Result<BuiltOrbGraph, GraphError> {
        Ok(BuiltOrbGraph {
            graph: Arc::new(self.builder.build(target)?),
            input: self.input,
            output: self.output,
            levels: self.levels,
        })
    }
}
