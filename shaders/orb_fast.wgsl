// FAST-9 scores of every pixel of every pyramid level at one threshold, before non-maximum
// suppression: OpenCV's `cornerScore<16>` where the 16-pixel circle has 9 contiguous pixels all
// darker (or all brighter) than the centre by more than the threshold, 0 elsewhere and within
// 3 pixels of the level's edge. The same values as `orb_features::fast::score_map`.
//
// One invocation writes one word (four consecutive pixels, tightly packed) of the score buffer;
// `gid.y` is the level index over all images.

struct Level {
    offset: u32,
    width: u32,
    height: u32,
    pad: u32,
}

struct Params {
    threshold: u32,
}

@group(0) @binding(0) var<storage, read> pyramid: array<u32>;
@group(0) @binding(1) var<storage, read_write> scores: array<u32>;
@group(0) @binding(2) var<storage, read> levels: array<Level>;
@group(0) @binding(3) var<uniform> params: Params;

// Circle offsets in OpenCV's order.
const CIRCLE_X = array<i32, 16>(0, 1, 2, 3, 3, 3, 2, 1, 0, -1, -2, -3, -3, -3, -2, -1);
const CIRCLE_Y = array<i32, 16>(3, 3, 2, 1, 0, -1, -2, -3, -3, -3, -2, -1, 0, 1, 2, 3);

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

// The largest over the 16 arcs of 9 of the smallest value in the arc.
fn strongest_arc(d: array<i32, 16>) -> i32 {
    var best = -1000;
    for (var start = 0u; start < 16u; start++) {
        var m = d[start];
        for (var k = 1u; k < 9u; k++) {
            m = min(m, d[(start + k) & 15u]);
        }
        best = max(best, m);
    }
    return best;
}

fn score(level: Level, x: u32, y: u32) -> u32 {
    if (x < 3u || y < 3u || x + 3u >= level.width || y + 3u >= level.height) {
        return 0u;
    }
    let t = i32(params.threshold);
    let v = pixel(level.offset, y * level.width + x);
    var darker_diff: array<i32, 16>;
    var brighter_diff: array<i32, 16>;
    var darker = 0u;
    var brighter = 0u;
    for (var k = 0u; k < 16u; k++) {
        let px = u32(i32(x) + CIRCLE_X[k]);
        let py = u32(i32(y) + CIRCLE_Y[k]);
        let p = pixel(level.offset, py * level.width + px);
        darker_diff[k] = v - p;
        brighter_diff[k] = p - v;
        darker |= select(0u, 1u, p < v - t) << k;
        brighter |= select(0u, 1u, p > v + t) << k;
    }
    if (!has_arc_of_nine(darker) && !has_arc_of_nine(brighter)) {
        return 0u;
    }
    let best = max(max(strongest_arc(darker_diff), strongest_arc(brighter_diff)), t);
    return u32(best - 1);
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
        packed |= score(level, i % level.width, i / level.width) << (k * 8u);
    }
    scores[level.offset + word] = packed;
}
