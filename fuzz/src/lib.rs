//! What the fuzz targets share: a scratch folder per process (the parsers read files, as a user's
//! run does) and the split of one input into the several files of a dataset folder.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

/// This process's scratch folder, in `/dev/shm` where it exists (no disk writes per input).
pub fn scratch() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let base = Path::new("/dev/shm");
        let base = if base.is_dir() { base.to_path_buf() } else { std::env::temp_dir() };
        let dir = base.join(format!("dataflow-orb-slam-fuzz-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("creating the fuzz scratch folder");
        dir
    })
}

/// Writes `bytes` to `name` under the scratch folder (creating its folders) and returns the path.
pub fn put(name: &str, bytes: &[u8]) -> PathBuf {
    let path = scratch().join(name);
    if let Some(parent) = path.parent() {
        std::fs::create_dir_all(parent).expect("creating a scratch subfolder");
    }
    std::fs::write(&path, bytes).expect("writing a scratch file");
    path
}

/// Removes `name` under the scratch folder if it is there (a file left by an earlier input).
pub fn remove(name: &str) {
    let _ = std::fs::remove_file(scratch().join(name));
}

/// Splits one input into up to `n` files at each NUL byte; missing parts are `None` (the file is
/// absent), so inputs with fewer parts test folders without the optional files.
pub fn parts(data: &[u8], n: usize) -> Vec<Option<&[u8]>> {
    let mut out: Vec<Option<&[u8]>> = data.splitn(n, |&b| b == 0).map(Some).collect();
    out.resize(n, None);
    out
}

/// Writes the parts of `data` to `names` (removing the files of missing parts), in order.
pub fn put_parts(data: &[u8], names: &[&str]) {
    for (name, part) in names.iter().zip(parts(data, names.len())) {
        match part {
            Some(bytes) => {
                put(name, bytes);
            }
            None => remove(name),
        }
    }
}
