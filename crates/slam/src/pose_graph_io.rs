//! Between g2o files ([`dataset_io::G2oGraph`]) and the pose-graph solver
//! ([`bundle_adjust::pose_graph::PoseGraph`]): vertex ids become indices in file order, and
//! information matrices move from g2o's `(translation, rotation)` order to the solver's
//! `(rotation, translation)` — the conversion GTSAM's `readG2o` makes, so costs compare.

use bundle_adjust::pose_graph::{PoseEdge, PoseGraph};
use dataset_io::{G2oEdge, G2oGraph};
use geometry::nalgebra::Matrix6;

/// g2o's `(t, r)` index of the solver's `(r, t)` index `k`, and back (the swap is its own
/// inverse).
fn swap(k: usize) -> usize {
    (k + 3) % 6
}

/// The solver's graph of a g2o file, with the vertex ids in index order. Vertices the file
/// `FIX`es are fixed; with none, the solver fixes the first.
pub fn from_g2o(file: &G2oGraph) -> (PoseGraph, Vec<u64>) {
    let ids: Vec<u64> = file.vertices.iter().map(|(id, _)| *id).collect();
    let index: std::collections::BTreeMap<u64, usize> =
        ids.iter().enumerate().map(|(i, id)| (*id, i)).collect();
    let poses = file.vertices.iter().map(|(_, p)| *p).collect();
    let fixed = if file.fixed.is_empty() {
        Vec::new()
    } else {
        ids.iter().map(|id| file.fixed.contains(id)).collect()
    };
    let edges = file
        .edges
        .iter()
        .filter_map(|e| {
            Some(PoseEdge {
                from: *index.get(&e.from)?,
                to: *index.get(&e.to)?,
                measurement: e.measurement,
                information: Matrix6::from_fn(|r, c| e.information[swap(r)][swap(c)]),
            })
        })
        .collect();
    (PoseGraph { poses, fixed, edges }, ids)
}

/// A g2o file of the solver's graph, vertices numbered by `ids`.
pub fn to_g2o(graph: &PoseGraph, ids: &[u64]) -> G2oGraph {
    G2oGraph {
        vertices: ids.iter().copied().zip(graph.poses.iter().copied()).collect(),
        edges: graph
            .edges
            .iter()
            .map(|e| G2oEdge {
                from: ids[e.from],
                to: ids[e.to],
                measurement: e.measurement,
                information: std::array::from_fn(|r| {
                    std::array::from_fn(|c| e.information[(swap(r), swap(c))])
                }),
            })
            .collect(),
        fixed: ids.iter().zip(&graph.fixed).filter(|(_, f)| **f).map(|(id, _)| *id).collect(),
    }
}
