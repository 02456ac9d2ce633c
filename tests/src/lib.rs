//! Cross-crate tests live in `tests/*.rs` beside this crate; the library itself is empty.
