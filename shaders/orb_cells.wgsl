// FAST corners of every 30-pixel cell with ORB-SLAM2's threshold fallback, and the
// intensity-centroid moments of each, from the score buffer made by `orb_fast.wgsl` at the
// lower threshold.
//
// One workgroup per cell. A cell's corners are the pixels of its window's detection area
// (3 pixels in from the window's edges) whose score is at least the threshold and larger than
// each of their 8 neighbours, neighbours outside the area or below the threshold counting 0 —
// exactly what `cv::FAST` on the cell gives (`orb_features::fast::window_corners`). The upper
// threshold is tried first; a cell with no corner at it uses the lower one. Corners are written
// in row-major order at `base..base + count` of `candidates` (`base` from one atomic counter),
// and `cell_out[cell] = (base, count)`.
//
// Moments (`m_10`, `m_01`) are the sums over the radius-15 circular patch of the unblurred level
// (`orb_features::orientation::ic_angle_deg`); the angle itself is computed on the CPU.

struct Cell {
    level: u32, // index into `levels`
    x0: u32,
    y0: u32,
    x1: u32,
    y1: u32,
    pad0: u32,
    pad1: u32,
    pad2: u32,
}

struct Params {
    ini_threshold: u32,
    min_threshold: u32,
    capacity: u32, // candidates the buffer holds
    pad: u32,
    // Half-widths of the orientation patch per row offset 0..=15, umax[v / 4][v % 4].
    umax: array<vec4<u32>, 4>,
}

@group(0) @binding(0) var<storage, read> pyramid: array<u32>;
@group(0) @binding(1) var<storage, read> scores: array<u32>;
@group(0) @binding(2) var<storage, read> levels: array<Level>;
@group(0) @binding(3) var<storage, read> cells: array<Cell>;
@group(0) @binding(4) var<uniform> params: Params;
// [0]: candidates written over all cells (may exceed the capacity: then some were not written).
@group(0) @binding(5) var<storage, read_write> counter: array<atomic<u32>>;
@group(0) @binding(6) var<storage, read_write> cell_out: array<vec2<u32>>;
// (x | y << 16, score, m_10, m_01 as i32 bits), level pixels.
@group(0) @binding(7) var<storage, read_write> candidates: array<vec4<u32>>;

const WORKGROUP: u32 = 64u;

var<workgroup> partial: array<u32, WORKGROUP>;
var<workgroup> row_starts: array<u32, WORKGROUP>;
var<workgroup> shared_total: u32;
var<workgroup> cell_base: u32;

fn byte_at(base: u32, i: u32) -> u32 {
    return (scores[base + (i >> 2u)] >> ((i & 3u) * 8u)) & 255u;
}

fn pixel(base: u32, i: u32) -> i32 {
    return i32((pyramid[base + (i >> 2u)] >> ((i & 3u) * 8u)) & 255u);
}

// The score at (x, y) as the window sees it: 0 outside the detection area or below threshold.
fn windowed(level: Level, cell: Cell, x: u32, y: u32, threshold: u32) -> u32 {
    if (x < cell.x0 + 3u || x + 3u >= cell.x1 || y < cell.y0 + 3u || y + 3u >= cell.y1) {
        return 0u;
    }
    let s = byte_at(level.offset, y * level.width + x);
    return select(0u, s, s >= threshold);
}

fn is_corner(level: Level, cell: Cell, x: u32, y: u32, threshold: u32) -> bool {
    let s = windowed(level, cell, x, y, threshold);
    if (s == 0u) {
        return false;
    }
    return s > windowed(level, cell, x - 1u, y - 1u, threshold)
        && s > windowed(level, cell, x, y - 1u, threshold)
        && s > windowed(level, cell, x + 1u, y - 1u, threshold)
        && s > windowed(level, cell, x - 1u, y, threshold)
        && s > windowed(level, cell, x + 1u, y, threshold)
        && s > windowed(level, cell, x - 1u, y + 1u, threshold)
        && s > windowed(level, cell, x, y + 1u, threshold)
        && s > windowed(level, cell, x + 1u, y + 1u, threshold);
}

fn count_row(level: Level, cell: Cell, y: u32, threshold: u32) -> u32 {
    var n = 0u;
    for (var x = cell.x0 + 3u; x + 3u < cell.x1; x++) {
        n += select(0u, 1u, is_corner(level, cell, x, y, threshold));
    }
    return n;
}

fn umax(v: u32) -> i32 {
    return i32(params.umax[v >> 2u][v & 3u]);
}

fn moments(level: Level, x: u32, y: u32) -> vec2<i32> {
    let w = i32(level.width);
    let centre = i32(y) * w + i32(x);
    var m_10 = 0;
    var m_01 = 0;
    for (var u = -15; u <= 15; u++) {
        m_10 += u * pixel(level.offset, u32(centre + u));
    }
    for (var v = 1; v <= 15; v++) {
        let d = umax(u32(v));
        var v_sum = 0;
        for (var u = -d; u <= d; u++) {
            let plus = pixel(level.offset, u32(centre + u + v * w));
            let minus = pixel(level.offset, u32(centre + u - v * w));
            v_sum += plus - minus;
            m_10 += u * (plus + minus);
        }
        m_01 += v * v_sum;
    }
    return vec2<i32>(m_10, m_01);
}

// The sum of `partial` over the workgroup, the same value in every invocation.
fn workgroup_sum(t: u32, n: u32) -> u32 {
    partial[t] = n;
    workgroupBarrier();
    if (t == 0u) {
        var acc = 0u;
        for (var k = 0u; k < WORKGROUP; k++) {
            acc += partial[k];
        }
        shared_total = acc;
    }
    return workgroupUniformLoad(&shared_total);
}

@compute @workgroup_size(64)
fn main(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(local_invocation_id) lid: vec3<u32>,
    @builtin(num_workgroups) groups: vec3<u32>,
) {
    let cell_index = workgroup_index(wid, groups);
    let valid = cell_index < arrayLength(&cells);
    // Uniform per workgroup: every invocation of the group takes the same branches below.
    let cell = cells[min(cell_index, arrayLength(&cells) - 1u)];
    let level = levels[cell.level];
    let top = cell.y0 + 3u;
    let big_enough = cell.y1 >= cell.y0 + 7u && cell.x1 >= cell.x0 + 7u;
    let rows = select(0u, cell.y1 - 6u - cell.y0, valid && big_enough);
    let t = lid.x;

    // Count at the upper threshold, then at the lower one if the cell has none.
    var n = 0u;
    for (var r = t; r < rows; r += WORKGROUP) {
        n += count_row(level, cell, top + r, params.ini_threshold);
    }
    var found = workgroup_sum(t, n);
    var threshold = params.ini_threshold;
    if (found == 0u) {
        threshold = params.min_threshold;
        n = 0u;
        for (var r = t; r < rows; r += WORKGROUP) {
            n += count_row(level, cell, top + r, threshold);
        }
        found = workgroup_sum(t, n);
    }
    if (t == 0u) {
        cell_base = atomicAdd(&counter[0], found);
    }
    let base = workgroupUniformLoad(&cell_base);
    let fits = base + found <= params.capacity;

    // Write the corners row by row, WORKGROUP rows at a time, each row at its prefix offset.
    var written = 0u;
    for (var chunk = 0u; chunk < rows; chunk += WORKGROUP) {
        let r = chunk + t;
        n = 0u;
        if (r < rows) {
            n = count_row(level, cell, top + r, threshold);
        }
        partial[t] = n;
        workgroupBarrier();
        if (t == 0u) {
            var acc = 0u;
            for (var k = 0u; k < WORKGROUP; k++) {
                row_starts[k] = acc;
                acc += partial[k];
            }
            shared_total = acc;
        }
        workgroupBarrier();
        if (fits && n > 0u) {
            var slot = base + written + row_starts[t];
            let y = top + r;
            for (var x = cell.x0 + 3u; x + 3u < cell.x1; x++) {
                if (is_corner(level, cell, x, y, threshold)) {
                    let s = byte_at(level.offset, y * level.width + x);
                    candidates[slot] = vec4<u32>(x | (y << 16u), s, 0u, 0u);
                    slot++;
                }
            }
        }
        written += shared_total;
    }
    if (t == 0u && valid) {
        cell_out[cell_index] = vec2<u32>(base, found);
    }
    storageBarrier();
    if (!fits) {
        return;
    }
    for (var k = t; k < found; k += WORKGROUP) {
        let c = candidates[base + k];
        let m = moments(level, c.x & 0xffffu, c.x >> 16u);
        candidates[base + k] = vec4<u32>(c.x, c.y, bitcast<u32>(m.x), bitcast<u32>(m.y));
    }
}
