//! Line-oriented reading of the numeric text files every dataset uses.

use std::path::Path;

use crate::{Error, Result};

/// One non-empty, non-comment line of a text file, with its 1-based number.
pub(crate) struct Line<'a> {
    pub(crate) number: usize,
    pub(crate) text: &'a str,
}

/// Reads a whole text file, naming it in the error.
pub(crate) fn read_to_string(path: &Path) -> Result<String> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    String::from_utf8(bytes).map_err(|e| {
        let line = 1 + e.as_bytes()[..e.utf8_error().valid_up_to()].iter().filter(|&&b| b == b'\n').count();
        Error::parse(path, line, "not UTF-8 text")
    })
}

/// The lines that carry data: blank lines and lines starting with `#` are skipped.
pub(crate) fn data_lines(content: &str) -> impl Iterator<Item = Line<'_>> {
    content.lines().enumerate().filter_map(|(i, raw)| {
        let text = raw.trim();
        (!text.is_empty() && !text.starts_with('#')).then_some(Line { number: i + 1, text })
    })
}

/// Parses one finite number, naming file, line and column on failure.
pub(crate) fn parse_f64(token: &str, path: &Path, line: usize, column: usize) -> Result<f64> {
    let value: f64 = token
        .parse()
        .map_err(|_| Error::parse(path, line, format!("column {column}: `{token}` is not a number")))?;
    if !value.is_finite() {
        return Err(Error::parse(path, line, format!("column {column}: `{token}` is not a finite number")));
    }
    Ok(value)
}

/// Splits a line at whitespace (and, with `commas`, at commas too) and parses exactly `N` finite
/// numbers, or at least `N` when `allow_extra` is set (the rest is ignored).
pub(crate) fn parse_numbers<const N: usize>(
    line: &Line<'_>,
    path: &Path,
    commas: bool,
    allow_extra: bool,
) -> Result<[f64; N]> {
    let tokens: Vec<&str> = if commas {
        line.text.split(|c: char| c == ',' || c.is_whitespace()).filter(|t| !t.is_empty()).collect()
    } else {
        line.text.split_whitespace().collect()
    };
    if tokens.len() < N || (!allow_extra && tokens.len() > N) {
        let expected = if allow_extra { format!("at least {N}") } else { N.to_string() };
        return Err(Error::parse(
            path,
            line.number,
            format!("expected {expected} values, found {}", tokens.len()),
        ));
    }
    let mut out = [0.0; N];
    for (i, (slot, token)) in out.iter_mut().zip(&tokens).enumerate() {
        *slot = parse_f64(token, path, line.number, i + 1)?;
    }
    Ok(out)
}
