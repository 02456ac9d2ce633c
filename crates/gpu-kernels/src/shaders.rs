//! The WGSL sources of the kernels, compiled into the crate, each with `orb_common.wgsl` (the
//! level layout and its lookup) in front. They live in the top-level `shaders/` folder, linked
//! into the crate as `crates/gpu-kernels/shaders` so that the packaged crate carries them.

/// Pyramid level from the previous one (`orb_resize.wgsl`).
pub const RESIZE: &str =
    concat!(include_str!("../shaders/orb_common.wgsl"), include_str!("../shaders/orb_resize.wgsl"));
/// FAST scores of every level (`orb_fast.wgsl`).
pub const FAST: &str =
    concat!(include_str!("../shaders/orb_common.wgsl"), include_str!("../shaders/orb_fast.wgsl"));
/// Per-cell corners with the threshold fallback, and their moments (`orb_cells.wgsl`).
pub const CELLS: &str =
    concat!(include_str!("../shaders/orb_common.wgsl"), include_str!("../shaders/orb_cells.wgsl"));
/// 7×7 Gaussian of every level (`orb_blur.wgsl`).
pub const BLUR: &str =
    concat!(include_str!("../shaders/orb_common.wgsl"), include_str!("../shaders/orb_blur.wgsl"));
/// Rotated BRIEF of the kept keypoints (`orb_descriptor.wgsl`).
pub const DESCRIPTOR: &str =
    concat!(include_str!("../shaders/orb_common.wgsl"), include_str!("../shaders/orb_descriptor.wgsl"));

/// Every kernel as `(file name, source)`.
pub const ALL: [(&str, &str); 5] = [
    ("orb_resize.wgsl", RESIZE),
    ("orb_fast.wgsl", FAST),
    ("orb_cells.wgsl", CELLS),
    ("orb_blur.wgsl", BLUR),
    ("orb_descriptor.wgsl", DESCRIPTOR),
];

#[cfg(test)]
mod tests {
    use super::ALL;

    /// naga parses and validates every kernel, so a broken shader fails here without a GPU.
    #[test]
    fn every_shader_validates() {
        for (name, source) in ALL {
            let module = naga::front::wgsl::parse_str(source)
                .unwrap_or_else(|e| panic!("{name}: {}", e.emit_to_string(source)));
            let mut validator = naga::valid::Validator::new(
                naga::valid::ValidationFlags::all(),
                naga::valid::Capabilities::empty(),
            );
            if let Err(e) = validator.validate(&module) {
                panic!("{name}: {}", e.emit_to_string(source));
            }
        }
    }
}
