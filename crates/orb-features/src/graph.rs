//! ORB extraction as a dataflow graph (Fig. 4 of Data Flow ORB-SLAM): per pyramid level
//! `resize → FAST → cells → quadtree → angle`, `resize → gaussian`, `angle + gaussian →
//! descriptor`, `angle → scale`, then one `merge`. Node names are `resize/L`, `fast/L`,
//! `cells/L`, `quadtree/L`, `angle/L`, `gaussian/L`, `descriptor/L`, `scale/L` and `merge`, so
//! that another crate can add a GPU implementation to a node or a user can replace one.

use std::sync::Arc;

use vx_graph::{DataId, GraphBuilder, GraphError, KernelError, Target};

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
        let input = g.input(&format!("{prefix}image"), GrayFrame::default);
        g.set_shape(input, &[width, height]);
        let output = g.data(&format!("{prefix}features"), Features::default);
        let mut levels = Vec::with_capacity(scales.len());
        let mut previous: Option<DataId<LevelImage>> = None;
        let mut merged: Vec<LevelOutputs> = Vec::new();
        for (l, &scale) in scales.iter().enumerate() {
            let inv = 1.0 / scale;
            let size = (
                (width as f32 * inv).round_ties_even() as usize,
                (height as f32 * inv).round_ties_even() as usize,
            );
            let level = LevelData::declare(g, prefix, l, size);
            levels.push(level.image);
            match previous {
                None => declare_copy(g, prefix, input, (width, height), level.image),
                Some(finer) => declare_resize(g, prefix, l, finer, level.image, size),
            }
            level.declare_detection(g, prefix, l, (params.ini_th_fast, params.min_th_fast), per_level[l]);
            level.declare_description(g, prefix, l, scale, size.0);
            merged.push((level.scaled, level.descriptors));
            previous = Some(level.image);
        }
        declare_merge(g, prefix, merged, output);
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

/// The data objects of one pyramid level's extraction.
#[derive(Clone, Copy)]
struct LevelData {
    image: DataId<LevelImage>,
    scores: DataId<ScoreMap>,
    cells: DataId<CellCorners>,
    keys: DataId<KeptKeypoints>,
    oriented: DataId<Vec<LevelKeypoint>>,
    blurred: DataId<Blurred>,
    descriptors: DataId<Vec<Descriptor>>,
    scaled: DataId<Vec<Keypoint>>,
}

impl LevelData {
    /// Declares level `l`'s data objects, its image of `(w, h)` pixels.
    fn declare(g: &mut GraphBuilder, prefix: &str, l: usize, (w, h): (usize, usize)) -> Self {
        let image = g.data(&format!("{prefix}level/{l}"), LevelImage::default);
        g.set_shape(image, &[w, h]);
        Self {
            image,
            scores: g.data(&format!("{prefix}scores/{l}"), ScoreMap::default),
            cells: g.data(&format!("{prefix}cells/{l}"), CellCorners::default),
            keys: g.data(&format!("{prefix}keys/{l}"), KeptKeypoints::default),
            oriented: g.data(&format!("{prefix}oriented/{l}"), Vec::<LevelKeypoint>::new),
            blurred: g.data(&format!("{prefix}blurred/{l}"), Blurred::default),
            descriptors: g.data(&format!("{prefix}descriptors/{l}"), Vec::<Descriptor>::new),
            scaled: g.data(&format!("{prefix}scaled/{l}"), Vec::<Keypoint>::new),
        }
    }

    /// `fast/l`, `cells/l`, `quadtree/l` and `angle/l`: FAST scores at the lower threshold,
    /// each cell's corners at the initial threshold or the lower one (`(ini, min)`), the
    /// quadtree keeping `wanted` of them, their orientations.
    fn declare_detection(
        self,
        g: &mut GraphBuilder,
        prefix: &str,
        l: usize,
        (ini, min): (u8, u8),
        wanted: usize,
    ) {
        let Self { image, scores, cells, keys, oriented, .. } = self;
        g.node(&format!("{prefix}fast/{l}"))
            .reads(image)
            .writes(scores)
            .kernel(Target::Cpu, move |ctx| {
                let level = ctx.read(image)?;
                let mut out = ctx.write(scores)?;
                fast_scores(&level.image, min, &mut out.scores);
                Ok(())
            })
            .add();
        g.node(&format!("{prefix}cells/{l}"))
            .reads(image)
            .reads(scores)
            .writes(cells)
            .kernel(Target::Cpu, move |ctx| {
                let (level, map) = (ctx.read(image)?, ctx.read(scores)?);
                let mut out = ctx.write(cells)?;
                let CellCorners { candidates, scratch } = &mut *out;
                cell_candidates(&level.image, &map.scores, ini, min, scratch, candidates);
                Ok(())
            })
            .add();
        g.node(&format!("{prefix}quadtree/{l}"))
            .reads(image)
            .reads(cells)
            .writes(keys)
            .kernel(Target::Cpu, move |ctx| {
                let (level, cells) = (ctx.read(image)?, ctx.read(cells)?);
                let mut out = ctx.write(keys)?;
                let KeptKeypoints { keypoints, tree } = &mut *out;
                distribute_candidates(&level.image, &cells.candidates, wanted, tree, keypoints);
                Ok(())
            })
            .add();
        g.node(&format!("{prefix}angle/{l}"))
            .reads(image)
            .reads(keys)
            .writes(oriented)
            .kernel(Target::Cpu, move |ctx| {
                let (level, keys) = (ctx.read(image)?, ctx.read(keys)?);
                let mut out = ctx.write(oriented)?;
                out.clear();
                out.extend_from_slice(&keys.keypoints);
                compute_orientations(&level.image, &mut out);
                Ok(())
            })
            .add();
    }

    /// `gaussian/l`, `descriptor/l` and `scale/l`: the blurred level, the descriptors of the
    /// oriented keypoints on it (`width` pixels a row), the keypoints in level-0 pixels
    /// (`scale` the level's).
    fn declare_description(self, g: &mut GraphBuilder, prefix: &str, l: usize, scale: f32, width: usize) {
        let Self { image, oriented, blurred, descriptors, scaled, .. } = self;
        g.node(&format!("{prefix}gaussian/{l}"))
            .reads(image)
            .writes(blurred)
            .kernel(Target::Cpu, move |ctx| {
                let level = ctx.read(image)?;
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
                compute_descriptors(&blurred.pixels, width, &keys, &mut out);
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
    }
}

/// `resize/0`: the input image of `(width, height)` copied into level 0 with its border.
fn declare_copy(
    g: &mut GraphBuilder,
    prefix: &str,
    input: DataId<GrayFrame>,
    (width, height): (usize, usize),
    level: DataId<LevelImage>,
) {
    g.node(&format!("{prefix}resize/0"))
        .reads_shaped(input, &[width, height])
        .writes(level)
        .kernel(Target::Cpu, move |ctx| {
            let frame = ctx.read(input)?;
            let view =
                ImageView::packed(&frame.data, frame.width, frame.height).map_err(KernelError::failed)?;
            let mut out = ctx.write(level)?;
            out.image.reshape(frame.width, frame.height, EDGE_THRESHOLD);
            for y in 0..frame.height {
                out.image.interior_row_mut(y).copy_from_slice(view.row(y));
            }
            out.image.fill_border_reflect101();
            Ok(())
        })
        .add();
}

/// `resize/l`: level `l` of `(w, h)` pixels, bilinear from the `finer` level, with its border.
fn declare_resize(
    g: &mut GraphBuilder,
    prefix: &str,
    l: usize,
    finer: DataId<LevelImage>,
    level: DataId<LevelImage>,
    (w, h): (usize, usize),
) {
    g.node(&format!("{prefix}resize/{l}"))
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
        .add();
}

/// `merge`: every level's keypoints and descriptors, finest first, into `output`.
fn declare_merge(g: &mut GraphBuilder, prefix: &str, merged: Vec<LevelOutputs>, output: DataId<Features>) {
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
}
