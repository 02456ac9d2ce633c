//! The frames an earlier run kept, read from its `frames.csv`, for `slam run --replay-kept`.

use std::collections::BTreeSet;
use std::path::Path;

use anyhow::{Context, Result, bail};

/// The frame indices of `frames.csv` (as `slam run` writes it) whose state is not `dropped`.
pub(crate) fn read(path: &Path) -> Result<BTreeSet<usize>> {
    let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    parse(&text).with_context(|| format!("{}: not a frames.csv of `slam run`", path.display()))
}

fn parse(text: &str) -> Result<BTreeSet<usize>> {
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap_or_default().split(',').collect();
    let column = |name: &str| header.iter().position(|h| *h == name);
    let (Some(index), Some(state)) = (column("index"), column("state")) else {
        bail!("its first line has no `index` and `state` columns");
    };
    let mut kept = BTreeSet::new();
    for (n, line) in lines.enumerate().filter(|(_, l)| !l.trim().is_empty()) {
        let fields: Vec<&str> = line.split(',').collect();
        let (Some(i), Some(s)) = (fields.get(index), fields.get(state)) else {
            bail!("line {} has {} fields", n + 2, fields.len());
        };
        let i: usize = i.parse().with_context(|| format!("line {}: frame index {i:?}", n + 2))?;
        if *s != "dropped" {
            kept.insert(i);
        }
    }
    Ok(kept)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keeps_every_frame_not_dropped_and_names_what_is_wrong() {
        let csv = "index,timestamp_s,state,tracked_points\n0,0.0,ok,10\n1,0.1,dropped,0\n2,0.2,lost,0\n";
        assert_eq!(parse(csv).unwrap(), BTreeSet::from([0, 2]));
        let no_state = parse("index,timestamp_s\n0,0.0\n").unwrap_err();
        assert!(no_state.to_string().contains("`state`"), "{no_state}");
        let short = parse("index,state\n0\n").unwrap_err();
        assert!(short.to_string().contains("line 2 has 1 fields"), "{short}");
        let bad = parse("index,state\nx,ok\n").unwrap_err();
        assert!(format!("{bad:#}").contains("line 2: frame index \"x\""), "{bad:#}");
    }
}
