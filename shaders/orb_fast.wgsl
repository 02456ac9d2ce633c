// FAST-9 scores of every pixel of every pyramid level at one threshold, before non-maximum
// suppression: OpenCV's `cornerScore<16>` where the 16-pixel circle has 9 contiguous pixels all
// darker (or all brighter) than the centre by more than the threshold, 0 elsewhere and within
// 3 pixels of the level's edge. The same values as `orb_features::fast::score_map`.
//
// One invocation writes one word (four consecutive pixels, tightly packed) of the score buffer.

struct Params {
    threshold: u32,
}

@group(0) @binding(0) var<storage, read> pyramid: array<u32>;
@group(0) @binding(1) var<storage, read_write> scores: array<u32>;
@group(0) @binding(2) var<storage, read> levels: array<Level>;
@group(0) @binding(3) var<uniform> params: Params;

fn pixel(base: u32, i: u32) -> i32 {
    return i32((pyramid[base + (i >> 2u)] >> ((i & 3u) * 8u)) & 255u);
}

// Whether the 16-bit circular mask has 9 consecutive set bits.
fn has_arc_of_nine(mask: u32) -> bool {
    let m = mask | (mask << 16u);
    var run = m;
    for (var k = 1u; k < 9u; k++) {
        run &= m >> k;
    }
    return run != 0u;
}

// The largest over the 16 arcs of 9 contiguous circle values of the smallest value in the arc,
// by doubling sliding minima, written out so that no array is indexed at run time.
fn strongest_arc(d0: i32, d1: i32, d2: i32, d3: i32, d4: i32, d5: i32, d6: i32, d7: i32, d8: i32, d9: i32, d10: i32, d11: i32, d12: i32, d13: i32, d14: i32, d15: i32) -> i32 {
    let m2_0 = min(d0, d1);
    let m2_1 = min(d1, d2);
    let m2_2 = min(d2, d3);
    let m2_3 = min(d3, d4);
    let m2_4 = min(d4, d5);
    let m2_5 = min(d5, d6);
    let m2_6 = min(d6, d7);
    let m2_7 = min(d7, d8);
    let m2_8 = min(d8, d9);
    let m2_9 = min(d9, d10);
    let m2_10 = min(d10, d11);
    let m2_11 = min(d11, d12);
    let m2_12 = min(d12, d13);
    let m2_13 = min(d13, d14);
    let m2_14 = min(d14, d15);
    let m2_15 = min(d15, d0);
    let m4_0 = min(m2_0, m2_2);
    let m4_1 = min(m2_1, m2_3);
    let m4_2 = min(m2_2, m2_4);
    let m4_3 = min(m2_3, m2_5);
    let m4_4 = min(m2_4, m2_6);
    let m4_5 = min(m2_5, m2_7);
    let m4_6 = min(m2_6, m2_8);
    let m4_7 = min(m2_7, m2_9);
    let m4_8 = min(m2_8, m2_10);
    let m4_9 = min(m2_9, m2_11);
    let m4_10 = min(m2_10, m2_12);
    let m4_11 = min(m2_11, m2_13);
    let m4_12 = min(m2_12, m2_14);
    let m4_13 = min(m2_13, m2_15);
    let m4_14 = min(m2_14, m2_0);
    let m4_15 = min(m2_15, m2_1);
    let m8_0 = min(m4_0, m4_4);
    let m8_1 = min(m4_1, m4_5);
    let m8_2 = min(m4_2, m4_6);
    let m8_3 = min(m4_3, m4_7);
    let m8_4 = min(m4_4, m4_8);
    let m8_5 = min(m4_5, m4_9);
    let m8_6 = min(m4_6, m4_10);
    let m8_7 = min(m4_7, m4_11);
    let m8_8 = min(m4_8, m4_12);
    let m8_9 = min(m4_9, m4_13);
    let m8_10 = min(m4_10, m4_14);
    let m8_11 = min(m4_11, m4_15);
    let m8_12 = min(m4_12, m4_0);
    let m8_13 = min(m4_13, m4_1);
    let m8_14 = min(m4_14, m4_2);
    let m8_15 = min(m4_15, m4_3);
    var best = min(m8_0, d8);
    best = max(best, min(m8_1, d9));
    best = max(best, min(m8_2, d10));
    best = max(best, min(m8_3, d11));
    best = max(best, min(m8_4, d12));
    best = max(best, min(m8_5, d13));
    best = max(best, min(m8_6, d14));
    best = max(best, min(m8_7, d15));
    best = max(best, min(m8_8, d0));
    best = max(best, min(m8_9, d1));
    best = max(best, min(m8_10, d2));
    best = max(best, min(m8_11, d3));
    best = max(best, min(m8_12, d4));
    best = max(best, min(m8_13, d5));
    best = max(best, min(m8_14, d6));
    best = max(best, min(m8_15, d7));
    return best;
}

fn at(level: Level, x: u32, y: u32, dx: i32, dy: i32) -> i32 {
    return pixel(level.offset, u32(i32(y) + dy) * level.width + u32(i32(x) + dx));
}

// OpenCV's quick test on one opposite pair: bit 0 if either is darker than v - t, bit 1 if
// either is brighter than v + t. Every arc of 9 holds one of each opposite pair, so a pixel
// whose pairs leave no bit set cannot be a corner.
fn pair_bits(a: i32, b: i32, lo: i32, hi: i32) -> u32 {
    let darker = select(0u, 1u, a < lo || b < lo);
    let brighter = select(0u, 2u, a > hi || b > hi);
    return darker | brighter;
}

fn score(level: Level, x: u32, y: u32) -> u32 {
    if (x < 3u || y < 3u || x + 3u >= level.width || y + 3u >= level.height) {
        return 0u;
    }
    let t = i32(params.threshold);
    let v = pixel(level.offset, y * level.width + x);
    let lo = v - t;
    let hi = v + t;
    // The 16-pixel circle in OpenCV's order, loaded one by one (a constant offset table indexed
    // at run time would be copied per invocation by some compilers).
    let p0 = at(level, x, y, 0, 3);
    let p8 = at(level, x, y, 0, -3);
    var quick = pair_bits(p0, p8, lo, hi);
    if (quick == 0u) {
        return 0u;
    }
    let p4 = at(level, x, y, 3, 0);
    let p12 = at(level, x, y, -3, 0);
    quick &= pair_bits(p4, p12, lo, hi);
    if (quick == 0u) {
        return 0u;
    }
    let p1 = at(level, x, y, 1, 3);
    let p2 = at(level, x, y, 2, 2);
    let p3 = at(level, x, y, 3, 1);
    let p5 = at(level, x, y, 3, -1);
    let p6 = at(level, x, y, 2, -2);
    let p7 = at(level, x, y, 1, -3);
    let p9 = at(level, x, y, -1, -3);
    let p10 = at(level, x, y, -2, -2);
    let p11 = at(level, x, y, -3, -1);
    let p13 = at(level, x, y, -3, 1);
    let p14 = at(level, x, y, -2, 2);
    let p15 = at(level, x, y, -1, 3);
    quick &= pair_bits(p2, p10, lo, hi) & pair_bits(p6, p14, lo, hi);
    quick &= pair_bits(p1, p9, lo, hi) & pair_bits(p3, p11, lo, hi);
    quick &= pair_bits(p5, p13, lo, hi) & pair_bits(p7, p15, lo, hi);
    if (quick == 0u) {
        return 0u;
    }
    let darker = 0u
        | select(0u, 1u, p0 < lo)
        | select(0u, 2u, p1 < lo)
        | select(0u, 4u, p2 < lo)
        | select(0u, 8u, p3 < lo)
        | select(0u, 16u, p4 < lo)
        | select(0u, 32u, p5 < lo)
        | select(0u, 64u, p6 < lo)
        | select(0u, 128u, p7 < lo)
        | select(0u, 256u, p8 < lo)
        | select(0u, 512u, p9 < lo)
        | select(0u, 1024u, p10 < lo)
        | select(0u, 2048u, p11 < lo)
        | select(0u, 4096u, p12 < lo)
        | select(0u, 8192u, p13 < lo)
        | select(0u, 16384u, p14 < lo)
        | select(0u, 32768u, p15 < lo);
    let brighter = 0u
        | select(0u, 1u, p0 > hi)
        | select(0u, 2u, p1 > hi)
        | select(0u, 4u, p2 > hi)
        | select(0u, 8u, p3 > hi)
        | select(0u, 16u, p4 > hi)
        | select(0u, 32u, p5 > hi)
        | select(0u, 64u, p6 > hi)
        | select(0u, 128u, p7 > hi)
        | select(0u, 256u, p8 > hi)
        | select(0u, 512u, p9 > hi)
        | select(0u, 1024u, p10 > hi)
        | select(0u, 2048u, p11 > hi)
        | select(0u, 4096u, p12 > hi)
        | select(0u, 8192u, p13 > hi)
        | select(0u, 16384u, p14 > hi)
        | select(0u, 32768u, p15 > hi);
    if (!has_arc_of_nine(darker) && !has_arc_of_nine(brighter)) {
        return 0u;
    }
    let darkest = strongest_arc(v - p0, v - p1, v - p2, v - p3, v - p4, v - p5, v - p6, v - p7, v - p8, v - p9, v - p10, v - p11, v - p12, v - p13, v - p14, v - p15);
    let brightest = strongest_arc(p0 - v, p1 - v, p2 - v, p3 - v, p4 - v, p5 - v, p6 - v, p7 - v, p8 - v, p9 - v, p10 - v, p11 - v, p12 - v, p13 - v, p14 - v, p15 - v);
    let best = max(max(darkest, brightest), t);
    return u32(best - 1);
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
    var packed = 0u;
    for (var k = 0u; k < 4u; k++) {
        let i = word * 4u + k;
        if (i >= n) {
            break;
        }
        packed |= score(level, i % level.width, i / level.width) << (k * 8u);
    }
    scores[level.offset + word] = packed;
}
