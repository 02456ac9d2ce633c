//! A g2o pose graph (`VERTEX_SE3:QUAT`, `EDGE_SE3:QUAT`): read, and what is read written and read
//! back to the same graph.
#![no_main]

use dataflow_orb_slam_fuzz::put;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let path = put("graph.g2o", data);
    if let Ok(graph) = dataset_io::read_g2o(&path) {
        let again = put("again.g2o", b"");
        dataset_io::write_g2o(&again, &graph).expect("writing a graph that was read");
        let back = dataset_io::read_g2o(&again).expect("reading back a graph we wrote");
        assert_eq!(back.vertices.len(), graph.vertices.len());
        assert_eq!(back.edges.len(), graph.edges.len());
    }
});
