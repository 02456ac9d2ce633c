// Shared by every ORB kernel: `gpu_kernels::shaders` puts this file in front of each.
//
// Images are tightly packed bytes, four to a u32 word; every pyramid level of every image starts
// on a word of its own, one level after the other.

// Where one level of one image lives in the image buffers.
struct Level {
    offset: u32, // first word of the level
    width: u32,
    height: u32,
    pad: u32,
}

// The level holding global word `word` (needs the kernel's `levels` binding).
fn level_of(word: u32) -> u32 {
    var k = 0u;
    let n = arrayLength(&levels);
    while (k + 1u < n && levels[k + 1u].offset <= word) {
        k++;
    }
    return k;
}

