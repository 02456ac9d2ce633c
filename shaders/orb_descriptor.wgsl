// Rotated BRIEF: 256 intensity comparisons of the blurred level around each keypoint, the test
// pattern rotated by the keypoint's angle, as ORB-SLAM2's `computeOrbDescriptor` and
// `orb_features::descriptor::compute`.
//
// A rotated test point (px, py) samples the pixel `cvRound(px·b + py·a)` rows and
// `cvRound(px·a − py·b)` columns from the keypoint, in f32 with each product rounded on its own
// (`a`, `b` are the cos and sin the CPU computed). Vulkan rounds f32 products and sums
// correctly but may fuse a product into the following sum (one rounding instead of two), which
// would change the rare point that lies within an ulp of a half pixel; each product therefore
// goes through its bits XORed with `params.zero`, a value only known at run time, so it must be
// rounded before the sum. Like ORB-SLAM2, a sample addresses the level buffer linearly, so a
// point past the left or right edge reads the neighbouring row; points outside the buffer read 0.
//
// Eight invocations per keypoint, one descriptor word (32 tests) each.

struct Keypoint {
    level: u32, // index into `levels`
    xy: u32,    // x | y << 16, level pixels
    cos: f32,
    sin: f32,
}

struct Params {
    keypoints: u32,
    zero: u32, // always 0
}

@group(0) @binding(0) var<storage, read> blurred: array<u32>;
@group(0) @binding(1) var<storage, read> levels: array<Level>;
@group(0) @binding(2) var<storage, read> keypoints: array<Keypoint>;
// The 256 tests (x1, y1, x2, y2).
@group(0) @binding(3) var<storage, read> pattern: array<vec4<i32>>;
@group(0) @binding(4) var<uniform> params: Params;
@group(0) @binding(5) var<storage, read_write> descriptors: array<u32>;

fn rounded_product(x: f32, y: f32) -> f32 {
    return bitcast<f32>(bitcast<u32>(x * y) ^ params.zero);
}

fn sample(level: Level, centre: i32, px: i32, py: i32, a: f32, b: f32) -> u32 {
    let fx = f32(px);
    let fy = f32(py);
    let dy = i32(round(rounded_product(fx, b) + rounded_product(fy, a)));
    let dx = i32(round(rounded_product(fx, a) - rounded_product(fy, b)));
    let i = centre + dy * i32(level.width) + dx;
    if (i < 0 || i >= i32(level.width * level.height)) {
        return 0u;
    }
    let j = u32(i);
    return (blurred[level.offset + (j >> 2u)] >> ((j & 3u) * 8u)) & 255u;
}

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let index = gid.x >> 3u;
    let word = gid.x & 7u;
    if (index >= params.keypoints) {
        return;
    }
    let kp = keypoints[index];
    let level = levels[kp.level];
    let centre = i32((kp.xy >> 16u) * level.width + (kp.xy & 0xffffu));
    var bits = 0u;
    for (var k = 0u; k < 32u; k++) {
        let p = pattern[word * 32u + k];
        let first = sample(level, centre, p.x, p.y, kp.cos, kp.sin);
        let second = sample(level, centre, p.z, p.w, kp.cos, kp.sin);
        bits |= select(0u, 1u, first < second) << k;
    }
    descriptors[index * 8u + word] = bits;
}
