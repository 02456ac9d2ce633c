//! g2o pose-graph files (3-D): `VERTEX_SE3:QUAT id x y z qx qy qz qw`,
//! `EDGE_SE3:QUAT from to x y z qx qy qz qw` followed by the 21 upper-triangular entries of the
//! 6×6 information matrix (row by row, in g2o's order: translation then rotation), and
//! `FIX id`. `#` starts a comment. Vertices are `world_from_vertex`; an edge measures
//! `from_from_to = T_from⁻¹ · T_to`.

use std::fmt::Write as _;
use std::path::Path;

use geometry::Se3;
use geometry::nalgebra::{Quaternion, Translation3, UnitQuaternion};

use crate::{Error, Result, write_atomically};

/// One edge of a pose graph, as the file has it.
#[derive(Clone, Debug, PartialEq)]
pub struct G2oEdge {
    /// Id of the first vertex.
    pub from: u64,
    /// Id of the second vertex.
    pub to: u64,
    /// `from_from_to`, metres.
    pub measurement: Se3,
    /// Information matrix, g2o's order `(x, y, z, qx, qy, qz)`, symmetric.
    pub information: [[f64; 6]; 6],
}

/// A 3-D pose graph as read from or written to a g2o file.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct G2oGraph {
    /// `(id, world_from_vertex)`, in file order.
    pub vertices: Vec<(u64, Se3)>,
    /// Edges, in file order.
    pub edges: Vec<G2oEdge>,
    /// Ids of `FIX`ed vertices.
    pub fixed: Vec<u64>,
}

fn pose(values: &[f64]) -> Option<Se3> {
    let q = Quaternion::new(values[6], values[3], values[4], values[5]);
    let norm = q.norm();
    if !(norm.is_finite() && norm > 1e-9) {
        return None;
    }
    Some(Se3::from_parts(
        Translation3::new(values[0], values[1], values[2]),
        UnitQuaternion::from_quaternion(q / norm),
    ))
}

/// Reads a 3-D g2o file; an unknown or 2-D element, a malformed number, an edge to a vertex the
/// file does not define or a duplicate vertex id is an error naming the line.
pub fn read_g2o(path: &Path) -> Result<G2oGraph> {
    let text = std::fs::read_to_string(path).map_err(|error| Error::Io { path: path.into(), error })?;
    let parse_error = |line: usize, message: String| Error::Parse { path: path.into(), line, message };
    let mut graph = G2oGraph::default();
    let mut ids = std::collections::BTreeSet::new();
    for (n, raw) in text.lines().enumerate() {
        let line = n + 1;
        let content = raw.split('#').next().unwrap_or("").trim();
        let mut fields = content.split_whitespace();
        let Some(tag) = fields.next() else { continue };
        let rest: Vec<&str> = fields.collect();
        let numbers = |count: usize, skip: usize| -> Result<Vec<f64>> {
            if rest.len() != count + skip {
                return Err(parse_error(
                    line,
                    format!("{tag}: expected {} fields, found {}", count + skip, rest.len()),
                ));
            }
            rest[skip..]
                .iter()
                .map(|s| {
                    s.parse::<f64>()
                        .ok()
                        .filter(|v| v.is_finite())
                        .ok_or_else(|| parse_error(line, format!("{tag}: {s:?} is not a finite number")))
                })
                .collect()
        };
        let id = |s: &str| -> Result<u64> {
            s.parse().map_err(|_| parse_error(line, format!("{tag}: {s:?} is not a vertex id")))
        };
        match tag {
            "VERTEX_SE3:QUAT" => {
                let v = numbers(7, 1)?;
                let i = id(rest[0])?;
                if !ids.insert(i) {
                    return Err(parse_error(line, format!("vertex {i} is defined twice")));
                }
                let p = pose(&v).ok_or_else(|| parse_error(line, "zero quaternion".into()))?;
                graph.vertices.push((i, p));
            }
            "EDGE_SE3:QUAT" => {
                let v = numbers(28, 2)?;
                let (from, to) = (id(rest[0])?, id(rest[1])?);
                let measurement = pose(&v).ok_or_else(|| parse_error(line, "zero quaternion".into()))?;
                // Row r of the upper triangle starts after the r previous rows' 6, 5, … entries.
                let upper = |r: usize, c: usize| v[7 + r * 6 - r * (r.saturating_sub(1)) / 2 + (c - r)];
                let information: [[f64; 6]; 6] =
                    std::array::from_fn(|r| std::array::from_fn(|c| upper(r.min(c), r.max(c))));
                graph.edges.push(G2oEdge { from, to, measurement, information });
            }
            "FIX" => {
                if rest.is_empty() {
                    return Err(parse_error(line, "FIX: expected vertex ids".into()));
                }
                for s in &rest {
                    graph.fixed.push(id(s)?);
                }
            }
            "VERTEX_SE2" | "EDGE_SE2" => {
                return Err(parse_error(
                    line,
                    format!("{tag}: 2-D graphs are not supported, only VERTEX_SE3:QUAT / EDGE_SE3:QUAT"),
                ));
            }
            other => return Err(parse_error(line, format!("unknown element {other:?}"))),
        }
    }
    for (n, e) in graph.edges.iter().enumerate() {
        for v in [e.from, e.to] {
            if !ids.contains(&v) {
                return Err(Error::Invalid {
                    path: path.into(),
                    message: format!(
                        "edge {n} ({} → {}) uses vertex {v}, which the file does not define",
                        e.from, e.to
                    ),
                });
            }
        }
    }
    if graph.vertices.is_empty() {
        return Err(Error::Invalid { path: path.into(), message: "no VERTEX_SE3:QUAT in the file".into() });
    }
    Ok(graph)
}

fn write_pose(s: &mut String, p: &Se3) {
    let (t, q) = (p.translation.vector, p.rotation.quaternion());
    let _ = write!(s, "{} {} {} {} {} {} {}", t.x, t.y, t.z, q.i, q.j, q.k, q.w);
}

/// Writes a graph in the format [`read_g2o`] reads (atomically; numbers round-trip exactly).
pub fn write_g2o(path: &Path, graph: &G2oGraph) -> Result<()> {
    let mut s = String::new();
    for (id, p) in &graph.vertices {
        let _ = write!(s, "VERTEX_SE3:QUAT {id} ");
        write_pose(&mut s, p);
        s.push('\n');
    }
    for e in &graph.edges {
        let _ = write!(s, "EDGE_SE3:QUAT {} {} ", e.from, e.to);
        write_pose(&mut s, &e.measurement);
        for r in 0..6 {
            for c in r..6 {
                let _ = write!(s, " {}", e.information[r][c]);
            }
        }
        s.push('\n');
    }
    if !graph.fixed.is_empty() {
        s.push_str("FIX");
        for id in &graph.fixed {
            let _ = write!(s, " {id}");
        }
        s.push('\n');
    }
    write_atomically(path, s.as_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;

    const SAMPLE: &str = "# a comment\nVERTEX_SE3:QUAT 0 0 0 0 0 0 0 1\nVERTEX_SE3:QUAT 1 1 0 0 0 0 0.7071067811865476 0.7071067811865476\nEDGE_SE3:QUAT 0 1 1 0 0 0 0 0.7071067811865476 0.7071067811865476 1 0 0 0 0 0 1 0 0 0 0 1 0 0 0 4 0 0 4 0 4\nFIX 0\n";

    #[test]
    fn reads_and_writes_the_same_graph() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("g.g2o");
        std::fs::write(&path, SAMPLE).unwrap();
        let g = read_g2o(&path).unwrap();
        assert_eq!(g.vertices.len(), 2);
        assert_eq!(g.fixed, vec![0]);
        assert_eq!(g.edges[0].information[3][3], 4.0);
        assert_eq!(g.edges[0].information[0][1], 0.0);
        assert!((g.vertices[1].1.rotation.angle() - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        let out = dir.path().join("out.g2o");
        write_g2o(&out, &g).unwrap();
        assert_eq!(read_g2o(&out).unwrap(), g);
    }

    #[test]
    fn bad_files_name_the_line() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("bad.g2o");
        for (text, needle) in [
            ("VERTEX_SE2 0 0 0 0\n", "bad.g2o:1: VERTEX_SE2: 2-D graphs are not supported"),
            ("VERTEX_SE3:QUAT 0 0 0 0 0 0 0\n", "bad.g2o:1: VERTEX_SE3:QUAT: expected 8 fields"),
            (
                "VERTEX_SE3:QUAT 0 0 0 0 0 0 0 1\nVERTEX_SE3:QUAT 0 0 0 0 0 0 0 1\n",
                "bad.g2o:2: vertex 0 is defined twice",
            ),
            ("VERTEX_SE3:QUAT 0 0 0 x 0 0 0 1\n", "bad.g2o:1: VERTEX_SE3:QUAT: \"x\" is not a finite number"),
            ("VERTEX_SE3:QUAT 0 0 0 0 0 0 0 0\n", "bad.g2o:1: zero quaternion"),
            ("PARAMS_SE3OFFSET 0 0 0 0 0 0 0 1\n", "bad.g2o:1: unknown element"),
            (&SAMPLE.replace("EDGE_SE3:QUAT 0 1", "EDGE_SE3:QUAT 0 7") as &str, "uses vertex 7"),
            ("# nothing\n", "no VERTEX_SE3:QUAT"),
        ] {
            std::fs::write(&path, text).unwrap();
            let e = read_g2o(&path).unwrap_err().to_string();
            assert!(e.contains(needle), "{e:?} lacks {needle:?}");
        }
    }
}
