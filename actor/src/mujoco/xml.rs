//! Small, exact edits of MJCF text: what dm_control does with lxml
//! (remove named elements, set an attribute) and what the object swap of the
//! pen task needs (replace an element's children), on the pinned asset files.
//!
//! Not a general XML parser: elements are found by tag and `name` attribute
//! outside comments; an element is either self-closing or closed by the
//! matching `</tag>` (nested elements of the same tag are counted).
//! Every edit fails with [`XmlError`] when the element is not there, so a
//! changed asset file is reported instead of silently loading another model.

use std::ops::Range;

/// An edit that did not find what it was to change.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum XmlError {
    #[error("no <{tag} name=\"{name}\"> element")]
    NotFound { tag: String, name: String },
    #[error("<{tag}> element at byte {at} is not closed")]
    Unclosed { tag: String, at: usize },
}

/// The text with every `<!-- ... -->` comment removed (MuJoCo ignores them;
/// removing them keeps commented-out elements from being matched).
pub fn strip_comments(xml: &str) -> String {
    let mut out = String::with_capacity(xml.len());
    let mut rest = xml;
    while let Some(start) = rest.find("<!--") {
        out.push_str(&rest[..start]);
        match rest[start..].find("-->") {
            Some(end) => rest = &rest[start + end + 3..],
            None => return out,
        }
    }
    out.push_str(rest);
    out
}

/// The start tag beginning at `at` (`<tag ...>` or `<tag .../>`): its end
/// (one past `>`) and whether it closes itself.
fn start_tag_end(xml: &str, at: usize) -> Option<(usize, bool)> {
    let mut quote = None;
    for (i, c) in xml[at..].char_indices() {
        match (quote, c) {
            (Some(q), c) if c == q => quote = None,
            (Some(_), _) => {}
            (None, '"') | (None, '\'') => quote = Some(c),
            (None, '>') => return Some((at + i + 1, xml[..at + i].ends_with('/'))),
            _ => {}
        }
    }
    None
}

/// Byte offsets of every start tag `<tag` (followed by white space, `>` or
/// `/`).
fn start_tags(xml: &str, tag: &str) -> Vec<usize> {
    let open = format!("<{tag}");
    xml.match_indices(&open)
        .map(|(i, _)| i)
        .filter(|&i| matches!(xml[i + open.len()..].chars().next(), Some(c) if c.is_whitespace() || c == '>' || c == '/'))
        .collect()
}

/// The value of attribute `attr` in the start tag `tag_text`.
pub fn attribute<'a>(tag_text: &'a str, attr: &str) -> Option<&'a str> {
    attribute_range(tag_text, attr).map(|r| &tag_text[r])
}

/// Where the value of attribute `attr` lies in `tag_text` (the name must
/// follow white space, so `classname` is not `name`).
fn attribute_range(tag_text: &str, attr: &str) -> Option<Range<usize>> {
    for q in ['"', '\'']{
        let key = format!("{attr}={q}");
        let mut from = 0;
        while let Some(pos) = tag_text[from..].find(&key) {
            let p = from + pos;
            let vstart = p + key.len();
            if p > 0 && tag_text[..p].ends_with(|c: char| c.is_whitespace()) {
                let vend = tag_text[vstart..].find(q)? + vstart;
                return Some(vstart..vend);
            }
            from = vstart;
        }
    }
    None
}

/// The whole element (start tag to end of its close tag) of the element
/// `<tag ... name="name" ...>`.
pub fn find_element(xml: &str, tag: &str, name: &str) -> Result<Range<usize>, XmlError> {
    for at in start_tags(xml, tag) {
        let (end, closed) = start_tag_end(xml, at).ok_or(XmlError::Unclosed { tag: tag.into(), at })?;
        if attribute(&xml[at..end], "name") != Some(name) {
            continue;
        }
        return if closed { Ok(at..end) } else { element_end(xml, tag, at, end).map(|e| at..e) };
    }
    Err(XmlError::NotFound { tag: tag.into(), name: name.into() })
}

/// One past the `</tag>` closing the element whose start tag ends at
/// `inner_start`, counting nested elements of the same tag.
fn element_end(xml: &str, tag: &str, at: usize, inner_start: usize) -> Result<usize, XmlError> {
    let close = format!("</{tag}>");
    let mut depth = 1usize;
    let mut pos = inner_start;
    loop {
        let next_close = xml[pos..].find(&close).map(|i| pos + i).ok_or(XmlError::Unclosed { tag: tag.into(), at })?;
        let next_open = start_tags(&xml[pos..next_close], tag).first().map(|i| pos + i);
        match next_open {
            Some(o) => {
                let (end, closed) = start_tag_end(xml, o).ok_or(XmlError::Unclosed { tag: tag.into(), at: o })?;
                if !closed {
                    depth += 1;
                }
                pos = end;
            }
            None => {
                depth -= 1;
                pos = next_close + close.len();
                if depth == 0 {
                    return Ok(pos);
                }
            }
        }
    }
}

/// Removes the element `<tag name="name">` (with its children).
pub fn remove_element(xml: &str, tag: &str, name: &str) -> Result<String, XmlError> {
    let r = find_element(xml, tag, name)?;
    Ok(format!("{}{}", &xml[..r.start], &xml[r.end..]))
}

/// Removes every element of `tag` (all self-closing or all with children);
/// returns the text and how many were removed.
pub fn remove_all(xml: &str, tag: &str) -> Result<(String, usize), XmlError> {
    let mut out = xml.to_string();
    let mut n = 0;
    while let Some(&at) = start_tags(&out, tag).first() {
        let (end, closed) = start_tag_end(&out, at).ok_or(XmlError::Unclosed { tag: tag.into(), at })?;
        let end = if closed { end } else { element_end(&out, tag, at, end)? };
        out.replace_range(at..end, "");
        n += 1;
    }
    Ok((out, n))
}

/// Sets attribute `attr` of the element `<tag name="name">` to `value`
/// (replacing its value, or adding the attribute).
pub fn set_attribute(xml: &str, tag: &str, name: &str, attr: &str, value: &str) -> Result<String, XmlError> {
    let r = find_element(xml, tag, name)?;
    let (tag_end, closed) = start_tag_end(xml, r.start).expect("found above");
    let start_tag = &xml[r.start..tag_end];
    let new_tag = match attribute_range(start_tag, attr) {
        Some(v) => format!("{}{}{}", &start_tag[..v.start], value, &start_tag[v.end..]),
        None => {
            let cut = start_tag.len() - if closed { 2 } else { 1 };
            format!("{} {attr}=\"{value}\"{}", &start_tag[..cut], &start_tag[cut..])
        }
    };
    Ok(format!("{}{}{}", &xml[..r.start], new_tag, &xml[tag_end..]))
}

/// Inserts `text` just before the closing tag of the element
/// `<tag name="name">` (which must have a close tag).
pub fn append_children(xml: &str, tag: &str, name: &str, text: &str) -> Result<String, XmlError> {
    let r = find_element(xml, tag, name)?;
    let close = format!("</{tag}>");
    if !xml[..r.end].ends_with(&close) {
        return Err(XmlError::Unclosed { tag: tag.into(), at: r.start });
    }
    let at = r.end - close.len();
    Ok(format!("{}{}{}", &xml[..at], text, &xml[at..]))
}

#[cfg(test)]
mod tests {
    use super::*;

    const DOC: &str = r#"<mujoco>
  <!-- <geom name="ghost"/> -->
  <worldbody>
    <geom name="floor" type="plane" size="15 15 .5"/>
    <body name="a" pos="0 0 1">
      <body name="inner"><geom name="g2"/></body>
      <geom name='g1' size=".1"/>
    </body>
    <body name="b"/>
  </worldbody>
  <sensor><rangefinder name="r1" site="s"/><touch name="t"/><rangefinder name="r2" site="s"/></sensor>
</mujoco>"#;

    #[test]
    fn finds_nested_and_self_closing_elements() {
        let r = find_element(DOC, "body", "a").unwrap();
        let a = &DOC[r];
        assert!(a.starts_with("<body name=\"a\"") && a.ends_with("size=\".1\"/>\n    </body>"), "{a}");
        assert!(a.contains("name=\"inner\"") && !a.contains("name=\"b\""), "the nested body is inside, the next is not");
        let r = find_element(DOC, "body", "b").unwrap();
        assert_eq!(&DOC[r], "<body name=\"b\"/>");
        assert_eq!(&DOC[find_element(DOC, "geom", "g1").unwrap()], "<geom name='g1' size=\".1\"/>");
        assert!(matches!(find_element(DOC, "geom", "nope"), Err(XmlError::NotFound { .. })));
        let plain = strip_comments(DOC);
        assert!(find_element(&plain, "geom", "ghost").is_err(), "commented elements are not matched");
    }

    #[test]
    fn removes_sets_and_appends() {
        let x = remove_element(DOC, "body", "a").unwrap();
        assert!(!x.contains("g1") && !x.contains("inner") && x.contains("name=\"b\""));
        let (x, n) = remove_all(DOC, "rangefinder").unwrap();
        assert_eq!(n, 2);
        assert!(!x.contains("rangefinder") && x.contains("<touch name=\"t\"/>"));
        let x = set_attribute(DOC, "geom", "floor", "size", "10 10 .5").unwrap();
        assert!(x.contains("<geom name=\"floor\" type=\"plane\" size=\"10 10 .5\"/>"), "{x}");
        let x = set_attribute(DOC, "geom", "g1", "rgba", "1 0 0 1").unwrap();
        assert!(x.contains("<geom name='g1' size=\".1\" rgba=\"1 0 0 1\"/>"), "{x}");
        let x = append_children(DOC, "body", "a", "<site name=\"new\"/>").unwrap();
        assert!(x.contains("<site name=\"new\"/></body>\n  </worldbody>") || x.contains("<site name=\"new\"/></body>"), "{x}");
        let r = find_element(&x, "body", "a").unwrap();
        assert!(x[r].contains("name=\"new\""));
        assert!(append_children(DOC, "body", "b", "x").is_err(), "self-closing has no children");
    }

    #[test]
    fn attribute_needs_a_word_boundary() {
        assert_eq!(attribute("<geom classname=\"x\" name=\"y\"/>", "name"), Some("y"));
        assert_eq!(attribute("<geom size='1'/>", "size"), Some("1"));
        assert_eq!(attribute("<geom/>", "size"), None);
    }
}
