//! A small, strict JSON reader and writer for the driver protocol.
//!
//! Why not serde_json: numbers are kept as their text and converted with
//! the standard library's correctly rounded parser, so a value the driver
//! writes in shortest round-trip form (Python's `repr`) arrives bit for bit
//! (serde_json's default float parser may be off by one unit in the last
//! place, and its exact mode is a workspace-wide feature); and every
//! accessor knows the path of the value it reads, so an error names the
//! field (`field "obs[1]": expected a number, got null`).
//!
//! The grammar is RFC 8259: no comments, no trailing commas, no `NaN` or
//! `Infinity` (Python's `json.dumps` writes those unless `allow_nan=False`;
//! they are rejected here with a message saying so).

use std::fmt::Write as _;

/// A parsed JSON value. Numbers keep their text; objects keep their order.
#[derive(Debug, Clone, PartialEq)]
pub enum Json {
    Null,
    Bool(bool),
    Num(String),
    Str(String),
    Arr(Vec<Json>),
    Obj(Vec<(String, Json)>),
}

const NON_FINITE: &str =
    "NaN and Infinity are not JSON (a Python driver should use json.dumps(..., allow_nan=False) and never send non-finite values)";

/// How deep arrays and objects may nest (the protocol needs 4).
const MAX_DEPTH: usize = 64;
/// Values one document may hold: 2^20, far above any layout (a 64x64 RGB
/// observation is 12,288 numbers) and far below what a 64 MiB frame of
/// `[0,0,...]` would otherwise become (~32M values, ~2 GB parsed).
pub const MAX_VALUES: usize = 1 << 20;

impl Json {
    /// Parses one JSON document (surrounding whitespace allowed).
    pub fn parse(text: &str) -> Result<Json, String> {
        let mut p = Parser { s: text.as_bytes(), i: 0, values: 0 };
        p.ws();
        let v = p.value(0)?;
        p.ws();
        if p.i != p.s.len() {
            return Err(p.err("unexpected text after the JSON value"));
        }
        Ok(v)
    }

    /// The member `key` of an object (the first one, if repeated).
    pub fn get(&self, key: &str) -> Option<&Json> {
        match self {
            Json::Obj(members) => members.iter().find(|(k, _)| k == key).map(|(_, v)| v),
            _ => None,
        }
    }

    /// A short description of the value for error messages: strings and
    /// numbers as written (cut at 40 characters), containers by kind.
    pub fn describe(&self) -> String {
        let cut = |s: &str| {
            if s.chars().count() > 40 {
                format!("{}...", s.chars().take(40).collect::<String>())
            } else {
                s.to_string()
            }
        };
        match self {
            Json::Null => "null".into(),
            Json::Bool(b) => b.to_string(),
            Json::Num(t) => cut(t),
            Json::Str(s) => format!("\"{}\"", cut(s)),
            Json::Arr(a) => format!("an array of {} elements", a.len()),
            Json::Obj(_) => "an object".into(),
        }
    }
}

struct Parser<'a> {
    s: &'a [u8],
    i: usize,
    /// Values parsed so far (bounded by [`MAX_VALUES`]).
    values: usize,
}

impl Parser<'_> {
    fn err(&self, what: &str) -> String {
        format!("invalid JSON at byte {}: {what}", self.i)
    }

    fn ws(&mut self) {
        while let Some(b' ' | b'\t' | b'\n' | b'\r') = self.s.get(self.i) {
            self.i += 1;
        }
    }

    fn eat(&mut self, lit: &str) -> bool {
        if self.s[self.i..].starts_with(lit.as_bytes()) {
            self.i += lit.len();
            true
        } else {
            false
        }
    }

    fn peek_any(&self, lits: &[&str]) -> bool {
        lits.iter().any(|l| self.s[self.i..].starts_with(l.as_bytes()))
    }

    fn value(&mut self, depth: usize) -> Result<Json, String> {
        if depth > MAX_DEPTH {
            return Err(self.err("nested too deeply"));
        }
        self.values += 1;
        if self.values > MAX_VALUES {
            return Err(self.err(&format!("more than {MAX_VALUES} values in one document")));
        }
        match self.s.get(self.i) {
            None => Err(self.err("unexpected end of text, expected a value")),
            Some(b'{') => self.object(depth),
            Some(b'[') => self.array(depth),
            Some(b'"') => self.string().map(Json::Str),
            Some(b'-') if self.peek_any(&["-Infinity"]) => Err(self.err(NON_FINITE)),
            Some(b'-' | b'0'..=b'9') => self.number(),
            Some(_) if self.eat("true") => Ok(Json::Bool(true)),
            Some(_) if self.eat("false") => Ok(Json::Bool(false)),
            Some(_) if self.eat("null") => Ok(Json::Null),
            Some(_) if self.peek_any(&["NaN", "Infinity"]) => Err(self.err(NON_FINITE)),
            Some(&c) => Err(self.err(&format!("unexpected character {:?}, expected a value", c as char))),
        }
    }

    fn object(&mut self, depth: usize) -> Result<Json, String> {
        self.i += 1;
        let mut members = Vec::new();
        self.ws();
        if self.eat("}") {
            return Ok(Json::Obj(members));
        }
        loop {
            self.ws();
            if self.s.get(self.i) != Some(&b'"') {
                return Err(self.err("expected a string key"));
            }
            let k = self.string()?;
            self.ws();
            if !self.eat(":") {
                return Err(self.err("expected ':' after a key"));
            }
            self.ws();
            let v = self.value(depth + 1)?;
            members.push((k, v));
            self.ws();
            if self.eat(",") {
                continue;
            }
            if self.eat("}") {
                return Ok(Json::Obj(members));
            }
            return Err(self.err("expected ',' or '}' in an object"));
        }
    }

    fn array(&mut self, depth: usize) -> Result<Json, String> {
        self.i += 1;
        let mut items = Vec::new();
        self.ws();
        if self.eat("]") {
            return Ok(Json::Arr(items));
        }
        loop {
            self.ws();
            items.push(self.value(depth + 1)?);
            self.ws();
            if self.eat(",") {
                continue;
            }
            if self.eat("]") {
                return Ok(Json::Arr(items));
            }
            return Err(self.err("expected ',' or ']' in an array"));
        }
    }

    fn hex4(&mut self) -> Result<u32, String> {
        let h = self.s.get(self.i..self.i + 4).ok_or_else(|| self.err("short \\u escape"))?;
        let h = std::str::from_utf8(h).map_err(|_| self.err("bad \\u escape"))?;
        let v = u32::from_str_radix(h, 16).map_err(|_| self.err("bad \\u escape"))?;
        self.i += 4;
        Ok(v)
    }

    fn string(&mut self) -> Result<String, String> {
        self.i += 1; // opening quote
        let mut out = String::new();
        loop {
            let start = self.i;
            while let Some(&c) = self.s.get(self.i) {
                if c == b'"' || c == b'\\' || c < 0x20 {
                    break;
                }
                self.i += 1;
            }
            // The input is a &str, so any run of bytes between ASCII
            // delimiters is valid UTF-8.
            out.push_str(std::str::from_utf8(&self.s[start..self.i]).expect("input is UTF-8"));
            match self.s.get(self.i) {
                None => return Err(self.err("unterminated string")),
                Some(b'"') => {
                    self.i += 1;
                    return Ok(out);
                }
                Some(b'\\') => {
                    self.i += 1;
                    let c = *self.s.get(self.i).ok_or_else(|| self.err("unterminated escape"))?;
                    self.i += 1;
                    match c {
                        b'"' => out.push('"'),
                        b'\\' => out.push('\\'),
                        b'/' => out.push('/'),
                        b'b' => out.push('\u{8}'),
                        b'f' => out.push('\u{c}'),
                        b'n' => out.push('\n'),
                        b'r' => out.push('\r'),
                        b't' => out.push('\t'),
                        b'u' => {
                            let hi = self.hex4()?;
                            let code = if (0xd800..0xdc00).contains(&hi) {
                                if !self.eat("\\u") {
                                    return Err(self.err("unpaired surrogate in \\u escape"));
                                }
                                let lo = self.hex4()?;
                                if !(0xdc00..0xe000).contains(&lo) {
                                    return Err(self.err("unpaired surrogate in \\u escape"));
                                }
                                0x10000 + ((hi - 0xd800) << 10) + (lo - 0xdc00)
                            } else {
                                hi
                            };
                            out.push(char::from_u32(code).ok_or_else(|| self.err("bad \\u escape"))?);
                        }
                        _ => return Err(self.err("unknown escape")),
                    }
                }
                Some(_) => return Err(self.err("control character in a string")),
            }
        }
    }

    fn number(&mut self) -> Result<Json, String> {
        let start = self.i;
        let digits = |p: &mut Self| {
            let s = p.i;
            while let Some(b'0'..=b'9') = p.s.get(p.i) {
                p.i += 1;
            }
            p.i - s
        };
        self.eat("-");
        if self.eat("0") {
            // no leading zeros
        } else if digits(self) == 0 {
            return Err(self.err("a number needs digits"));
        }
        if self.eat(".") && digits(self) == 0 {
            return Err(self.err("a number needs digits after '.'"));
        }
        if let Some(b'e' | b'E') = self.s.get(self.i) {
            self.i += 1;
            if let Some(b'+' | b'-') = self.s.get(self.i) {
                self.i += 1;
            }
            if digits(self) == 0 {
                return Err(self.err("a number needs digits in its exponent"));
            }
        }
        let text = std::str::from_utf8(&self.s[start..self.i]).expect("ASCII");
        Ok(Json::Num(text.to_string()))
    }
}

/// Writes `s` as a JSON string (quoted, escaped) onto `out`.
pub fn write_str(out: &mut String, s: &str) {
    out.push('"');
    for c in s.chars() {
        match c {
            '"' => out.push_str("\\\""),
            '\\' => out.push_str("\\\\"),
            '\n' => out.push_str("\\n"),
            '\r' => out.push_str("\\r"),
            '\t' => out.push_str("\\t"),
            c if (c as u32) < 0x20 => {
                let _ = write!(out, "\\u{:04x}", c as u32);
            }
            c => out.push(c),
        }
    }
    out.push('"');
}

/// Writes a finite number in shortest round-trip form (`{:?}` of f64:
/// `0.5`, `1e-7`, `2.0`), which every JSON parser reads back exactly.
pub fn write_f64(out: &mut String, x: f64) {
    debug_assert!(x.is_finite());
    let _ = write!(out, "{x:?}");
}

/// Writes `[x0, x1, ...]`.
pub fn write_f64s(out: &mut String, xs: impl IntoIterator<Item = f64>) {
    out.push('[');
    for (i, x) in xs.into_iter().enumerate() {
        if i > 0 {
            out.push(',');
        }
        write_f64(out, x);
    }
    out.push(']');
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_the_grammar() {
        let v = Json::parse(r#" {"a": [1, -2.5e3, true, null], "b": "x\"\u00e9\ud83d\ude00\n", "c": {}} "#).unwrap();
        assert_eq!(
            v.get("a"),
            Some(&Json::Arr(vec![Json::Num("1".into()), Json::Num("-2.5e3".into()), Json::Bool(true), Json::Null]))
        );
        assert_eq!(v.get("b"), Some(&Json::Str("x\"é😀\n".into())));
        assert_eq!(v.get("c"), Some(&Json::Obj(vec![])));
        for bad in ["", "{", "[1,]", "{\"a\" 1}", "01", "1.", "-", "\"abc", "[1] x", "{'a': 1}", "1e"] {
            assert!(Json::parse(bad).is_err(), "{bad:?} should not parse");
        }
        let e = Json::parse("[NaN]").unwrap_err();
        assert!(e.contains("allow_nan=False"), "{e}");
        let deep = "[".repeat(100) + &"]".repeat(100);
        assert!(Json::parse(&deep).unwrap_err().contains("deeply"));
        // A document of more values than any layout needs is refused while
        // it is read, before it becomes gigabytes of parsed values.
        let many = |n: usize| format!("[{}0]", "0,".repeat(n - 1));
        assert!(Json::parse(&many(MAX_VALUES - 1)).is_ok());
        let e = Json::parse(&many(MAX_VALUES)).unwrap_err();
        assert!(e.contains("more than 1048576 values"), "{e}");
    }

    #[test]
    fn numbers_round_trip_exactly() {
        // Python's repr of doubles that hold f32 values, and awkward doubles.
        for x in [0.10000000149011612f64, -3.1415927410125732, 1e-300, 2.2250738585072014e-308, 123_456_789.123_456_79, 0.1 + 0.2] {
            let mut s = String::new();
            write_f64(&mut s, x);
            let Json::Num(t) = Json::parse(&s).unwrap() else { panic!() };
            assert_eq!(t.parse::<f64>().unwrap().to_bits(), x.to_bits(), "{s}");
        }
    }

    #[test]
    fn strings_escape_and_parse_back() {
        let mut s = String::new();
        write_str(&mut s, "a\"b\\c\n\u{1}é");
        assert_eq!(Json::parse(&s).unwrap(), Json::Str("a\"b\\c\n\u{1}é".into()));
    }
}
