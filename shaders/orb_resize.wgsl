// One pyramid level from the previous one: OpenCV's fixed-point bilinear resize on 8-bit pixels
// (11-bit weights, horizontal sums in i32, vertical `((b0·(S0>>4))>>16 + (b1·(S1>>4))>>16 + 2)>>2`),
// the same arithmetic as `orb_features::pyramid::resize_linear`.
//
// One invocation writes one word (four consecutive pixels) of the destination level.

struct Params {
    dst: u32,      // index of the destination level in `levels`, for image 0
    src: u32,      // index of the source level
    x_taps: u32,   // first x tap of the destination level in `taps`
    y_taps: u32,   // first y tap
    per_image: u32, // levels per image: image z uses level index + z · per_image
}

@group(0) @binding(0) var<storage, read_write> pyramid: array<u32>;
@group(0) @binding(1) var<storage, read> levels: array<Level>;
// (first source index, w0 | w1 << 16)
@group(0) @binding(2) var<storage, read> taps: array<vec2<u32>>;
@group(0) @binding(3) var<uniform> params: Params;

fn pixel(base: u32, i: u32) -> i32 {
    return i32((pyramid[base + (i >> 2u)] >> ((i & 3u) * 8u)) & 255u);
}

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let dst = levels[params.dst + gid.z * params.per_image];
    let src = levels[params.src + gid.z * params.per_image];
    let n = dst.width * dst.height;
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
        let x = i % dst.width;
        let y = i / dst.width;
        let tx = taps[params.x_taps + x];
        let ty = taps[params.y_taps + y];
        let x0 = tx.x;
        let x1 = min(x0 + 1u, src.width - 1u);
        let y0 = ty.x;
        let y1 = min(y0 + 1u, src.height - 1u);
        let a0 = i32(tx.y & 0xffffu);
        let a1 = i32(tx.y >> 16u);
        let b0 = i32(ty.y & 0xffffu);
        let b1 = i32(ty.y >> 16u);
        let r0 = pixel(src.offset, y0 * src.width + x0) * a0 + pixel(src.offset, y0 * src.width + x1) * a1;
        let r1 = pixel(src.offset, y1 * src.width + x0) * a0 + pixel(src.offset, y1 * src.width + x1) * a1;
        let v = ((b0 * (r0 >> 4u)) >> 16u) + ((b1 * (r1 >> 4u)) >> 16u) + 2;
        packed |= u32(clamp(v >> 2u, 0, 255)) << (k * 8u);
    }
    pyramid[dst.offset + word] = packed;
}
