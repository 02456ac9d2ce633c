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

// The index of a workgroup in a grid the host folded into 2-D past 65535 workgroups.
fn workgroup_index(wid: vec3<u32>, groups: vec3<u32>) -> u32 {
    return wid.y * groups.x + wid.x;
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

// Where the invocation `global` of a grid over every word of every level writes: the level and
// the word within it; `valid` is false past the end of the last level.
struct LevelWord {
    level: Level,
    word: u32,
    valid: bool,
}

fn level_word(global: u32) -> LevelWord {
    let level = levels[level_of(global)];
    let words = (level.width * level.height + 3u) / 4u;
    let valid = global >= level.offset && global < level.offset + words;
    return LevelWord(level, global - level.offset, valid);
}

