//! The subset of YAML that OpenCV's `FileStorage` writes and ORB-SLAM2 / EuRoC files use.
//!
//! Supported: a `%YAML:1.0` directive, `#` comments, block mappings by indentation, flow sequences
//! `[a, b, ...]` (also spanning lines, also written `data:[...]` without a space), block sequences of
//! scalars (`- value`), plain and quoted scalars, and tags such as `!!opencv-matrix` (kept, not
//! interpreted). Anything else is an error naming the file and line.

use std::path::{Path, PathBuf};

use crate::text::read_to_string;
use crate::{Error, Result};

/// A parsed node with the line it starts on.
#[derive(Clone, Debug, PartialEq)]
pub struct Node {
    /// 1-based line of the node in its file.
    pub line: usize,
    /// The tag, e.g. `!!opencv-matrix`, if one was written.
    pub tag: Option<String>,
    /// The content.
    pub value: Value,
}

/// The content of a node.
#[derive(Clone, Debug, PartialEq)]
pub enum Value {
    /// A scalar, unquoted; an empty value is the empty string.
    Scalar(String),
    /// A sequence.
    Seq(Vec<Node>),
    /// A mapping, in file order.
    Map(Vec<(String, Node)>),
}

/// A parsed YAML file: its path (for error messages) and root mapping.
#[derive(Clone, Debug)]
pub struct YamlFile {
    path: PathBuf,
    root: Node,
}

struct RawLine {
    number: usize,
    indent: usize,
    text: String,
}

impl YamlFile {
    /// Reads and parses a file.
    pub fn read(path: &Path) -> Result<Self> {
        let content = read_to_string(path)?;
        Self::parse(path, &content)
    }

    /// Parses text; `path` is used in error messages only.
    pub fn parse(path: &Path, content: &str) -> Result<Self> {
        let mut lines = Vec::new();
        for (i, raw) in content.lines().enumerate() {
            let number = i + 1;
            if raw.contains('\t') && raw.trim_start().len() != raw.trim_start_matches('\t').len() {
                return Err(Error::parse(path, number, "tabs are not allowed for indentation"));
            }
            let text = strip_comment(raw).trim_end();
            let trimmed = text.trim_start();
            if trimmed.is_empty() || trimmed.starts_with('%') || trimmed == "---" || trimmed == "..." {
                continue;
            }
            lines.push(RawLine { number, indent: text.len() - trimmed.len(), text: trimmed.to_string() });
        }
        let mut parser = Parser { path, lines: &lines, next: 0 };
        let root = match lines.first() {
            None => Node { line: 1, tag: None, value: Value::Map(Vec::new()) },
            Some(first) => parser.block(first.indent)?,
        };
        if let Some(extra) = lines.get(parser.next) {
            return Err(Error::parse(path, extra.number, "unexpected indentation"));
        }
        if !matches!(root.value, Value::Map(_)) {
            return Err(Error::parse(path, root.line, "the top level must be a mapping of keys"));
        }
        Ok(Self { path: path.to_path_buf(), root })
    }

    /// The file this was read from.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The root mapping.
    pub fn root(&self) -> &Node {
        &self.root
    }

    /// The node at a top-level key (ORB-SLAM2 keys such as `Camera.fx` are flat, dots included).
    pub fn get(&self, key: &str) -> Option<&Node> {
        self.root.get(key)
    }

    /// A required number at a top-level key.
    pub fn number(&self, key: &str) -> Result<f64> {
        self.optional_number(key)?
            .ok_or_else(|| Error::invalid(&self.path, format!("missing required key `{key}`")))
    }

    /// An optional number at a top-level key; present but not a number is an error.
    pub fn optional_number(&self, key: &str) -> Result<Option<f64>> {
        self.get(key).map(|node| node.as_f64(&self.path, key)).transpose()
    }

    /// The numbers of a sequence or of an OpenCV matrix (`rows`, `cols`, `data`) at `node`, with
    /// its `(rows, cols)` (a plain sequence is one row).
    pub fn matrix(&self, node: &Node, key: &str) -> Result<(usize, usize, Vec<f64>)> {
        let err = |line, message: &str| Error::parse(&self.path, line, format!("`{key}`: {message}"));
        match &node.value {
            Value::Seq(items) => {
                let data = numbers(items, &self.path, key)?;
                Ok((1, data.len(), data))
            }
            Value::Map(_) => {
                let rows = node.get("rows").ok_or_else(|| err(node.line, "matrix without `rows`"))?;
                let cols = node.get("cols").ok_or_else(|| err(node.line, "matrix without `cols`"))?;
                let data = node.get("data").ok_or_else(|| err(node.line, "matrix without `data`"))?;
                let rows = rows.as_count(&self.path, key)?;
                let cols = cols.as_count(&self.path, key)?;
                let Value::Seq(items) = &data.value else {
                    return Err(err(data.line, "`data` must be a sequence"));
                };
                let values = numbers(items, &self.path, key)?;
                if values.len() != rows * cols {
                    return Err(err(
                        data.line,
                        &format!("{rows}×{cols} matrix with {} values", values.len()),
                    ));
                }
                Ok((rows, cols, values))
            }
            Value::Scalar(_) => Err(err(node.line, "expected a matrix or a sequence")),
        }
    }
}

impl Node {
    /// The child at `key` of a mapping node.
    pub fn get(&self, key: &str) -> Option<&Node> {
        match &self.value {
            Value::Map(entries) => entries.iter().find(|(k, _)| k == key).map(|(_, v)| v),
            _ => None,
        }
    }

    /// The scalar text, if this is a scalar.
    pub fn as_str(&self) -> Option<&str> {
        match &self.value {
            Value::Scalar(s) => Some(s),
            _ => None,
        }
    }

    fn as_f64(&self, path: &Path, key: &str) -> Result<f64> {
        let text = self
            .as_str()
            .ok_or_else(|| Error::parse(path, self.line, format!("`{key}` must be a number")))?;
        match text.parse::<f64>() {
            Ok(v) if v.is_finite() => Ok(v),
            _ => Err(Error::parse(path, self.line, format!("`{key}`: `{text}` is not a finite number"))),
        }
    }

    fn as_count(&self, path: &Path, key: &str) -> Result<usize> {
        let v = self.as_f64(path, key)?;
        if v < 0.0 || v.fract() != 0.0 || v > 1e6 {
            return Err(Error::parse(path, self.line, format!("`{key}`: `{v}` is not a count")));
        }
        Ok(v as usize)
    }
}

fn numbers(items: &[Node], path: &Path, key: &str) -> Result<Vec<f64>> {
    items.iter().map(|n| n.as_f64(path, key)).collect()
}

/// Removes a `#` comment that starts the line or follows whitespace, outside quotes.
fn strip_comment(line: &str) -> &str {
    let mut quote = None;
    let mut previous = ' ';
    for (i, c) in line.char_indices() {
        match (quote, c) {
            (None, '"' | '\'') => quote = Some(c),
            (Some(q), c) if c == q => quote = None,
            (None, '#') if previous.is_whitespace() => return &line[..i],
            _ => {}
        }
        previous = c;
    }
    line
}

fn unquote(text: &str) -> String {
    let t = text.trim();
    for q in ['"', '\''] {
        if t.len() >= 2 && t.starts_with(q) && t.ends_with(q) {
            return t[1..t.len() - 1].to_string();
        }
    }
    t.to_string()
}

struct Parser<'a> {
    path: &'a Path,
    lines: &'a [RawLine],
    next: usize,
}

impl Parser<'_> {
    /// A block (mapping or `- ` sequence) whose lines are at exactly `indent`.
    fn block(&mut self, indent: usize) -> Result<Node> {
        let first = &self.lines[self.next];
        let is_seq = first.text == "-" || first.text.starts_with("- ");
        let mut entries = Vec::new();
        let mut items = Vec::new();
        while let Some(line) = self.lines.get(self.next) {
            if line.indent < indent {
                break;
            }
            if line.indent > indent {
                return Err(Error::parse(self.path, line.number, "unexpected indentation"));
            }
            let line_is_seq = line.text == "-" || line.text.starts_with("- ");
            if line_is_seq != is_seq {
                return Err(Error::parse(self.path, line.number, "mixed sequence and mapping entries"));
            }
            self.next += 1;
            if is_seq {
                let rest = line.text[1..].trim();
                items.push(self.value(rest, line.number, indent)?);
            } else {
                let (key, rest) = split_key(&line.text)
                    .ok_or_else(|| Error::parse(self.path, line.number, "expected `key: value`"))?;
                if entries.iter().any(|(k, _): &(String, Node)| *k == key) {
                    return Err(Error::parse(self.path, line.number, format!("duplicate key `{key}`")));
                }
                let value = self.value(rest, line.number, indent)?;
                entries.push((key, value));
            }
        }
        let value = if is_seq { Value::Seq(items) } else { Value::Map(entries) };
        Ok(Node { line: first.number, tag: None, value })
    }

    /// The value after `key:` (or `-`) on line `number`, whose block is at `indent`.
    fn value(&mut self, rest: &str, number: usize, indent: usize) -> Result<Node> {
        let (tag, rest) = match rest.strip_prefix("!!") {
            Some(after) => {
                let end = after.find(char::is_whitespace).unwrap_or(after.len());
                (Some(format!("!!{}", &after[..end])), after[end..].trim())
            }
            None => (None, rest),
        };
        let mut node = if rest.is_empty() {
            match self.lines.get(self.next) {
                Some(child) if child.indent > indent => self.block(child.indent)?,
                _ => Node { line: number, tag: None, value: Value::Scalar(String::new()) },
            }
        } else if rest.starts_with('[') {
            self.flow_sequence(rest, number, indent)?
        } else if rest.starts_with('{') {
            return Err(Error::parse(self.path, number, "flow mappings `{...}` are not supported"));
        } else {
            Node { line: number, tag: None, value: Value::Scalar(unquote(rest)) }
        };
        node.line = number;
        node.tag = tag;
        Ok(node)
    }

    /// A `[ ... ]` sequence starting in `first`, continued on following deeper lines until balanced.
    fn flow_sequence(&mut self, first: &str, number: usize, indent: usize) -> Result<Node> {
        let mut text = first.to_string();
        while depth(&text) > 0 {
            match self.lines.get(self.next) {
                Some(line) if line.indent > indent => {
                    text.push(' ');
                    text.push_str(&line.text);
                    self.next += 1;
                }
                _ => return Err(Error::parse(self.path, number, "unterminated `[` sequence")),
            }
        }
        let mut chars = text.chars().peekable();
        let node = parse_flow(&mut chars, number)
            .ok_or_else(|| Error::parse(self.path, number, "malformed `[...]` sequence"))?;
        if chars.any(|c| !c.is_whitespace()) {
            return Err(Error::parse(self.path, number, "text after the closing `]`"));
        }
        Ok(node)
    }
}

fn depth(text: &str) -> i32 {
    text.chars().fold(0, |d, c| match c {
        '[' => d + 1,
        ']' => d - 1,
        _ => d,
    })
}

fn parse_flow(chars: &mut std::iter::Peekable<std::str::Chars<'_>>, line: usize) -> Option<Node> {
    while chars.peek().is_some_and(|c| c.is_whitespace()) {
        chars.next();
    }
    if chars.peek() == Some(&'[') {
        chars.next();
        let mut items = Vec::new();
        loop {
            while chars.peek().is_some_and(|c| c.is_whitespace()) {
                chars.next();
            }
            if chars.peek() == Some(&']') {
                chars.next();
                return Some(Node { line, tag: None, value: Value::Seq(items) });
            }
            items.push(parse_flow(chars, line)?);
            while chars.peek().is_some_and(|c| c.is_whitespace()) {
                chars.next();
            }
            match chars.next()? {
                ',' => {}
                ']' => return Some(Node { line, tag: None, value: Value::Seq(items) }),
                _ => return None,
            }
        }
    }
    let mut scalar = String::new();
    while let Some(&c) = chars.peek() {
        if c == ',' || c == ']' {
            break;
        }
        scalar.push(c);
        chars.next();
    }
    let scalar = unquote(&scalar);
    (!scalar.is_empty()).then_some(Node { line, tag: None, value: Value::Scalar(scalar) })
}

/// Splits `key: rest` at the first colon followed by a space, the end, or a flow/quote opener.
fn split_key(text: &str) -> Option<(String, &str)> {
    let bytes = text.as_bytes();
    for (i, &b) in bytes.iter().enumerate() {
        if b == b':' {
            let next = bytes.get(i + 1).copied();
            if matches!(next, None | Some(b' ' | b'[' | b'"' | b'\'' | b'!')) {
                let key = unquote(&text[..i]);
                return (!key.is_empty()).then(|| (key, text[i + 1..].trim()));
            }
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    const SAMPLE: &str = "%YAML:1.0\n---\n# comment\nCamera.fx: 718.856 # trailing\nname: \"a # b\"\n\
LEFT.K: !!opencv-matrix\n   rows: 2\n   cols: 2\n   dt: d\n   data:[1.0, 2.0,\n      3.0, 4e0]\n\
resolution: [752, 480]\nlist:\n  - 1\n  - 2\nempty:\n";

    #[test]
    fn parses_the_opencv_subset() {
        let file = YamlFile::parse(Path::new("s.yaml"), SAMPLE).unwrap();
        assert_eq!(file.number("Camera.fx").unwrap(), 718.856);
        assert_eq!(file.get("name").unwrap().as_str(), Some("a # b"));
        let k = file.get("LEFT.K").unwrap();
        assert_eq!(k.tag.as_deref(), Some("!!opencv-matrix"));
        assert_eq!(file.matrix(k, "LEFT.K").unwrap(), (2, 2, vec![1.0, 2.0, 3.0, 4.0]));
        let res = file.get("resolution").unwrap();
        assert_eq!(file.matrix(res, "resolution").unwrap(), (1, 2, vec![752.0, 480.0]));
        assert!(matches!(&file.get("list").unwrap().value, Value::Seq(v) if v.len() == 2));
        assert_eq!(file.get("empty").unwrap().as_str(), Some(""));
        assert_eq!(file.get("resolution").unwrap().line, 12);
    }

    #[test]
    fn errors_name_file_and_line() {
        let cases = [
            ("a: 1\n  b: 2\n", ":2: unexpected indentation"),
            ("a: [1, 2\n", ":1: unterminated"),
            ("a: 1\na: 2\n", ":2: duplicate key `a`"),
            ("just text\n", ":1: expected `key: value`"),
            ("a: {b: 1}\n", ":1: flow mappings"),
            ("a: [1, 2] x\n", ":1: text after"),
        ];
        for (text, needle) in cases {
            let message = YamlFile::parse(Path::new("bad.yaml"), text).unwrap_err().to_string();
            assert!(message.starts_with("bad.yaml") && message.contains(needle), "{message} / {needle}");
        }
        let file = YamlFile::parse(
            Path::new("f.yaml"),
            "m: !!opencv-matrix\n  rows: 2\n  cols: 2\n  data: [1, 2, 3]\nx: abc\n",
        )
        .unwrap();
        let m = file.matrix(file.get("m").unwrap(), "m").unwrap_err().to_string();
        assert!(m.contains(":4: `m`: 2×2 matrix with 3 values"), "{m}");
        let x = file.number("x").unwrap_err().to_string();
        assert!(x.contains(":5: `x`: `abc` is not a finite number"), "{x}");
        assert!(file.number("missing").unwrap_err().to_string().contains("missing required key `missing`"));
    }
}
