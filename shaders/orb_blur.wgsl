// The 7×7 Gaussian (σ = 2) of every pyramid level, OpenCV 4's fixed-point `GaussianBlur` on 8-bit
// images with `BORDER_REFLECT_101`: Q8 taps, an exact horizontal pass, the vertical pass in Q16
// rounded to nearest. Both passes are exact integer sums, so one 2-D sum gives the same bytes as
// `orb_features::blur::gaussian_blur`.
//
// One invocation writes one word (four consecutive pixels, tightly packed).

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

// One row's horizontal 7-tap sum at columns x0..x6.
fn row_sum(level: Level, row: u32, x0: u32, x1: u32, x2: u32, x3: u32, x4: u32, x5: u32, x6: u32) -> u32 {
    let t0 = params.taps[0].x;
    let t1 = params.taps[0].y;
    let t2 = params.taps[0].z;
    let t3 = params.taps[0].w;
    let t4 = params.taps[1].x;
    let t5 = params.taps[1].y;
    let t6 = params.taps[1].z;
    return t0 * pixel(level.offset, row + x0) + t1 * pixel(level.offset, row + x1) + t2 * pixel(level.offset, row + x2) + t3 * pixel(level.offset, row + x3) + t4 * pixel(level.offset, row + x4) + t5 * pixel(level.offset, row + x5) + t6 * pixel(level.offset, row + x6);
}

// Reflected coordinates, for pixels within 3 of an edge.
fn blur(level: Level, x: u32, y: u32) -> u32 {
    let w = i32(level.width);
    let h = i32(level.height);
    let x0 = reflect101(i32(x) - 3, w);
    let x1 = reflect101(i32(x) - 2, w);
    let x2 = reflect101(i32(x) - 1, w);
    let x3 = x;
    let x4 = reflect101(i32(x) + 1, w);
    let x5 = reflect101(i32(x) + 2, w);
    let x6 = reflect101(i32(x) + 3, w);
    var sum = 0u;
    for (var k = 0u; k < 7u; k++) {
        let row = reflect101(i32(y) + i32(k) - 3, h) * level.width;
        sum += tap(k) * row_sum(level, row, x0, x1, x2, x3, x4, x5, x6);
    }
    return min((sum + 32768u) >> 16u, 255u);
}

fn tap(k: u32) -> u32 {
    return params.taps[k >> 2u][k & 3u];
}

// Four pixels (x..x+3, y) away from the edges: each source pixel of the 7 rows × 10 columns read
// once.
fn blur4(level: Level, x: u32, y: u32) -> u32 {
    var acc = vec4<u32>(0u);
    let t = array<u32, 7>(tap(0u), tap(1u), tap(2u), tap(3u), tap(4u), tap(5u), tap(6u));
    for (var k = 0u; k < 7u; k++) {
        let start = (y + k - 3u) * level.width + x - 3u;
        let b0 = u32(pixel(level.offset, start));
        let b1 = u32(pixel(level.offset, start + 1u));
        let b2 = u32(pixel(level.offset, start + 2u));
        let b3 = u32(pixel(level.offset, start + 3u));
        let b4 = u32(pixel(level.offset, start + 4u));
        let b5 = u32(pixel(level.offset, start + 5u));
        let b6 = u32(pixel(level.offset, start + 6u));
        let b7 = u32(pixel(level.offset, start + 7u));
        let b8 = u32(pixel(level.offset, start + 8u));
        let b9 = u32(pixel(level.offset, start + 9u));
        let h = vec4<u32>(
            t[0] * b0 + t[1] * b1 + t[2] * b2 + t[3] * b3 + t[4] * b4 + t[5] * b5 + t[6] * b6,
            t[0] * b1 + t[1] * b2 + t[2] * b3 + t[3] * b4 + t[4] * b5 + t[5] * b6 + t[6] * b7,
            t[0] * b2 + t[1] * b3 + t[2] * b4 + t[3] * b5 + t[4] * b6 + t[5] * b7 + t[6] * b8,
            t[0] * b3 + t[1] * b4 + t[2] * b5 + t[3] * b6 + t[4] * b7 + t[5] * b8 + t[6] * b9,
        );
        acc += tap(k) * h;
    }
    let v = min((acc + vec4<u32>(32768u)) >> vec4<u32>(16u), vec4<u32>(255u));
    return v.x | (v.y << 8u) | (v.z << 16u) | (v.w << 24u);
}

@compute @workgroup_size(64)
fn main(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(local_invocation_id) lid: vec3<u32>,
    @builtin(num_workgroups) groups: vec3<u32>,
) {
    // One invocation per word of all levels of all images.
    let at = level_word(workgroup_index(wid, groups) * 64u + lid.x);
    if (!at.valid) {
        return;
    }
    let level = at.level;
    let word = at.word;
    let n = level.width * level.height;
    let first = word * 4u;
    let fx = first % level.width;
    let fy = first / level.width;
    if (fx >= 3u && fx + 6u < level.width && fy >= 3u && fy + 3u < level.height) {
        blurred[level.offset + word] = blur4(level, fx, fy);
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
