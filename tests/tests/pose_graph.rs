//! The pose-graph solver against GTSAM 4.3 (`benches/gtsam_posegraph.py`, Levenberg–Marquardt,
//! first pose held by a tight prior) on graphs built here and written as g2o files: the same
//! final cost, through the same file reader `slam posegraph` uses.
#![allow(clippy::print_stderr)] // the test prints the figures it checks

use std::path::PathBuf;

use bundle_adjust::pose_graph::{PoseGraph, PoseGraphOptions, cost, optimize, sphere_graph};
use slam::pose_graph_io::{from_g2o, to_g2o};

/// Writes the graph as g2o (for GTSAM), reads it back as `slam posegraph` does, optimizes it.
fn solve_through_g2o(name: &str, graph: &PoseGraph) -> (f64, f64, usize) {
    let path = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(format!("{name}.g2o"));
    let ids: Vec<u64> = (0..graph.poses.len() as u64).collect();
    dataset_io::write_g2o(&path, &to_g2o(graph, &ids)).expect("write g2o");
    let (mut read, _) = from_g2o(&dataset_io::read_g2o(&path).expect("read g2o"));
    assert!((cost(&read) - cost(graph)).abs() <= 1e-9 * cost(graph), "the file keeps the graph");
    let start = std::time::Instant::now();
    let s = optimize(&mut read, &PoseGraphOptions::default()).expect("optimize");
    eprintln!(
        "{name} ({}): {} vertices, {} edges, cost {:.9e} → {:.9e} in {} iterations, {:.3} s",
        path.display(),
        read.poses.len(),
        read.edges.len(),
        s.initial_cost,
        s.final_cost,
        s.iterations,
        start.elapsed().as_secs_f64()
    );
    assert!(s.converged, "{name}: {s:?}");
    (s.initial_cost, s.final_cost, s.iterations)
}

/// GTSAM's figures for these graphs (initial cost of the g2o file, final cost after its
/// Levenberg–Marquardt), recorded from `python3 benches/gtsam_posegraph.py FILE` with gtsam 4.3.0.
const GTSAM: [(&str, f64, f64); 2] =
    [("sphere_10x50", 6.795810045e6, 3.743571480e3), ("sphere_20x100", 9.348165162e7, 1.495558891e4)];

#[test]
fn final_cost_matches_gtsam() {
    for (name, rings, per_ring) in [("sphere_10x50", 10, 50), ("sphere_20x100", 20, 100)] {
        let graph = sphere_graph(rings, per_ring, 0.01, 0.05);
        let (initial, final_cost, _) = solve_through_g2o(name, &graph);
        let (_, gtsam_initial, gtsam_final) =
            GTSAM.iter().copied().find(|g| g.0 == name).expect("a reference");
        eprintln!("{name}: GTSAM {gtsam_initial:.9e} → {gtsam_final:.9e}");
        assert!(
            (initial - gtsam_initial).abs() <= 1e-6 * gtsam_initial,
            "{name}: initial {initial} vs {gtsam_initial}"
        );
        assert!(
            final_cost <= gtsam_final * (1.0 + 1e-6),
            "{name}: final {final_cost} vs GTSAM {gtsam_final}"
        );
        assert!(
            final_cost >= gtsam_final * (1.0 - 1e-3),
            "{name}: final {final_cost} far below GTSAM {gtsam_final}?"
        );
    }
}
