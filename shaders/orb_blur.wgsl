// The 7×7 Gaussian (σ = 2) of every pyramid level, OpenCV 4's fixed-point `GaussianBlur` on 8-bit
// images with `BORDER_REFLECT_101`: Q8 taps, an exact horizontal pass, the vertical pass in Q16
// rounded to nearest. Both passes are exact integer sums, so one 2-D sum gives the same bytes as
// `orb_features::blur::gaussian_blur`.
//
// One invocation writes one word (four consecutive pixels, tightly packed); `gid.y` is the level
// index over all images.

struct Level {
    offset: u32,
    width: u32,
    height: u32,
    pad: u32,
}

struct Params {
    // Q8 taps, tap k at taps[k / 4][k % 4].
    taps: array<vec4<u32>, 2>,
}

@group(0) @binding(0) var<storage, read> pyramid: array<u32>;
@group(0) @binding(1) var<storage, read_write> blurred: array<u32>;
@group(0) @binding(2) var<storage, read> levels: array<Level>;
@group(0) @binding(3) var<uniform> params: Params;

fn pixel(base: u32, i: u32) -> u32 {
    return (pyramid[base + (i >> 2u)] >> ((i & 3u) * 8u)) & 255u;
}

// OpenCV's BORDER_REFLECT_101 index for position i of a line of n pixels.
fn reflect101(i: i32, n: i32) -> u32 {
    if (n == 1) {
        return 0u;
    }
    var j = i;
    loop {
        if (j < 0) {
            j = -j;
        } else if (j >= n) {
            j = 2 * n - 2 - j;
        } else {
            break;
        }
    }
    return u32(j);
}

fn tap(k: u32) -> u32 {
    return params.taps[k >> 2u][k & 3u];
}

fn blur(level: Level, x: u32, y: u32) -> u32 {
    let w = i32(level.width);
    let h = i32(level.height);
    var xs: array<u32, 7>;
    for (var j = 0u; j < 7u; j++) {
        xs[j] = reflect101(i32(x) + i32(j) - 3, w);
    }
    var sum = 0u;
    for (var k = 0u; k < 7u; k++) {
        let row = reflect101(i32(y) + i32(k) - 3, h) * level.width;
        var horizontal = 0u;
        for (var j = 0u; j < 7u; j++) {
            horizontal += tap(j) * pixel(level.offset, row + xs[j]);
        }
        sum += tap(k) * horizontal;
    }
    return min((sum + 32768u) >> 16u, 255u);
}

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let level = levels[gid.y];
    let n = level.width * level.height;
    let word = gid.x;
    if (word * 4u >= n) {
        return;
    }
    var packed = 0u;
    for (var k = 0u; k < 4u; k++) {
        let i = word * 4u + k;
        if (i >= n) {
            break;
        }
        packed |= blur(level, i % level.width, i / level.width) << (k * 8u);
    }
    blurred[level.offset + word] = packed;
}
