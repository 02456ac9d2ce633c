//! Whole-system criterion benches (`cargo bench -p pipeline-benches`): the paper's four versions
//! — CPU, CPU + pipelining, CPU + GPU, CPU + GPU + pipelining — each running the first frames of
//! the built-in sequence end to end. The library is empty; the benches are in `pipeline.rs`.
