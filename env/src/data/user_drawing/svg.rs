//! An SVG file's strokes: every `<path>` (each subpath a stroke), `<line>`,
//! `<polyline>` and `<polygon>`, in document order, with the `transform`
//! attributes of the element and its ancestors applied.
//!
//! The drawing is normalised into the canvas afterwards (position and scale
//! removed), so the root's `width`, `height` and `viewBox` and the units of the
//! document do not matter and are ignored. What would change the drawing's shape
//! and is not handled is refused with a message: `preserveAspectRatio="none"`,
//! nested `<svg>` viewports, shapes other than lines (`<rect>`, `<circle>`,
//! `<ellipse>`), `<text>`, `<use>`, `<image>`, arcs in path data, and lengths in
//! units other than user units or `px`. Elements that are not drawn (`<defs>`,
//! `<clipPath>`, `<mask>`, `<symbol>`, `<marker>`, `<pattern>`, metadata, and
//! anything with `display="none"` or outside the SVG namespace) are skipped.

use super::path_data::{self, UserPoint};
use super::transform::{self, Transform};

const SVG_NS: &str = "http://www.w3.org/2000/svg";
const NOT_DRAWN: [&str; 11] = [
    "defs", "clipPath", "mask", "symbol", "marker", "pattern", "metadata", "title", "desc",
    "style", "script",
];
const REFUSED: [&str; 6] = ["rect", "circle", "ellipse", "text", "use", "image"];

/// The deepest nesting of elements read. The XML parser recurses once per
/// level, so tens of thousands of nested `<g>` (a few hundred kilobytes)
/// would overflow the stack, an abort no caller could catch; drawing
/// programs nest a few levels.
pub const MAX_DEPTH: usize = 256;

/// The deepest nesting of elements in `text`, read before the XML parser
/// sees it: start tags less end tags, skipping comments, CDATA, processing
/// instructions and declarations, and quoted attribute values (which may
/// hold `>`). Malformed text is left to the parser to refuse.
fn nesting_depth(text: &str) -> usize {
    let b = text.as_bytes();
    let (mut i, mut depth, mut deepest) = (0usize, 0usize, 0usize);
    let skip_to = |from: usize, end: &[u8]| {
        b[from..]
            .windows(end.len())
            .position(|w| w == end)
            .map_or(b.len(), |p| from + p + end.len())
    };
    while i < b.len() {
        if b[i] != b'<' {
            i += 1;
            continue;
        }
        let rest = &b[i..];
        if rest.starts_with(b"<!--") {
            i = skip_to(i + 4, b"-->");
        } else if rest.starts_with(b"<![CDATA[") {
            i = skip_to(i + 9, b"]]>");
        } else if rest.starts_with(b"<?") {
            i = skip_to(i + 2, b"?>");
        } else if rest.starts_with(b"<!") {
            // A declaration; an internal DTD subset ends with "]>".
            let close = skip_to(i + 2, b">");
            let open = b[i..close].contains(&b'[');
            i = if open { skip_to(i + 2, b"]>") } else { close };
        } else if rest.starts_with(b"</") {
            depth = depth.saturating_sub(1);
            i = skip_to(i + 2, b">");
        } else {
            // A start tag: to its '>' outside quotes; "/>" closes it at once.
            let (mut j, mut quote) = (i + 1, None);
            while j < b.len() {
                match (quote, b[j]) {
                    (None, b'"' | b'\'') => quote = Some(b[j]),
                    (Some(q), c) if c == q => quote = None,
                    (None, b'>') => break,
                    _ => {}
                }
                j += 1;
            }
            if !(j > i + 1 && b[j - 1] == b'/') {
                depth += 1;
                deepest = deepest.max(depth);
            }
            i = j + 1;
        }
    }
    deepest
}

/// The strokes of an SVG document, in user space after transforms.
pub fn strokes(text: &str) -> Result<Vec<Vec<UserPoint>>, String> {
    let depth = nesting_depth(text);
    if depth > MAX_DEPTH {
        return Err(format!("elements nested {depth} levels deep: at most {MAX_DEPTH} are read"));
    }
    let doc = roxmltree::Document::parse(text).map_err(|e| format!("not well-formed XML: {e}"))?;
    let root = doc.root_element();
    if root.tag_name().name() != "svg" {
        return Err(format!("the root element is <{}>, not <svg>", root.tag_name().name()));
    }
    if root.attribute("preserveAspectRatio").is_some_and(|v| v.trim_start().starts_with("none")) {
        return Err("preserveAspectRatio=\"none\" stretches the drawing unevenly: not supported (remove it)".into());
    }
    let mut out = Vec::new();
    // Depth first in document order, on a stack of its own rather than the
    // call stack: tens of thousands of nested <g> (a few hundred kilobytes)
    // would overflow that, an abort no caller could catch.
    let mut pending = vec![(root, Transform::IDENTITY)];
    while let Some((node, parent)) = pending.pop() {
        let is_root = node == root;
        visit(node, parent, is_root, &mut out, &mut pending)?;
    }
    Ok(out)
}

fn in_svg_namespace(node: &roxmltree::Node) -> bool {
    matches!(node.tag_name().namespace(), None | Some(SVG_NS))
}

/// Reads one element: its strokes into `out`, or its drawn children onto
/// `pending` (last first, so that they pop in document order).
fn visit<'a, 'input>(
    node: roxmltree::Node<'a, 'input>,
    parent: Transform,
    is_root: bool,
    out: &mut Vec<Vec<UserPoint>>,
    pending: &mut Vec<(roxmltree::Node<'a, 'input>, Transform)>,
) -> Result<(), String> {
    let name = node.tag_name().name();
    let here = match node.attribute("transform") {
        Some(t) => parent.then_inner(&transform::parse(t).map_err(|e| format!("<{name}>: {e}"))?),
        None => parent,
    };
    let offset = node.range().start;
    let place = |what: String| format!("<{name}> at byte {offset}: {what}");
    match name {
        "svg" if !is_root => return Err(place("nested <svg> viewports are not supported".into())),
        "path" => {
            let d = node.attribute("d").unwrap_or("");
            let lines = path_data::parse(d).map_err(place)?;
            out.extend(lines.into_iter().map(|l| l.into_iter().map(|p| here.apply(p)).collect()));
            return Ok(());
        }
        "line" => {
            let mut c = [0.0; 4];
            for (v, a) in c.iter_mut().zip(["x1", "y1", "x2", "y2"]) {
                *v = length(node.attribute(a).unwrap_or("0")).map_err(|e| place(format!("{a}: {e}")))?;
            }
            let [x1, y1, x2, y2] = c;
            out.push(vec![here.apply([x1, y1]), here.apply([x2, y2])]);
            return Ok(());
        }
        "polyline" | "polygon" => {
            let mut pts = points(node.attribute("points").unwrap_or("")).map_err(place)?;
            if name == "polygon" && pts.len() > 1 {
                pts.push(pts[0]);
            }
            if !pts.is_empty() {
                out.push(pts.into_iter().map(|p| here.apply(p)).collect());
            }
            return Ok(());
        }
        n if REFUSED.contains(&n) => {
            return Err(place("only paths, lines and polylines are read: convert shapes and text to paths (e.g. Inkscape's Path > Object to Path)".into()))
        }
        _ => {}
    }
    let first = pending.len();
    for child in node.children().filter(|c| c.is_element()) {
        if !in_svg_namespace(&child)
            || NOT_DRAWN.contains(&child.tag_name().name())
            || child.attribute("display") == Some("none")
        {
            continue;
        }
        pending.push((child, here));
    }
    pending[first..].reverse();
    Ok(())
}

/// A length in user units (a bare number or `px`).
fn length(text: &str) -> Result<f64, String> {
    let t = text.trim();
    let number = t.strip_suffix("px").unwrap_or(t).trim();
    match number.parse::<f64>() {
        Ok(v) if v.is_finite() => Ok(v),
        Ok(_) => Err(format!("{t:?} is not a finite number")),
        Err(_) if number.ends_with(|c: char| c.is_ascii_alphabetic() || c == '%') => {
            Err(format!("{t:?}: lengths in units other than px are not supported: use user units"))
        }
        Err(_) => Err(format!("{t:?} is not a number")),
    }
}

/// A `points` list: `x,y x,y ...` (commas or whitespace).
fn points(text: &str) -> Result<Vec<UserPoint>, String> {
    let nums: Vec<f64> = text
        .split(|c: char| c == ',' || c.is_ascii_whitespace())
        .filter(|s| !s.is_empty())
        .map(|s| {
            s.parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| format!("points: {s:?} is not a finite number"))
        })
        .collect::<Result<_, _>>()?;
    if !nums.len().is_multiple_of(2) {
        return Err(format!("points: an odd count of numbers ({})", nums.len()));
    }
    Ok(nums.chunks(2).map(|c| [c[0], c[1]]).collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn svg(body: &str) -> String {
        format!(
            r#"<?xml version="1.0"?><svg xmlns="http://www.w3.org/2000/svg" width="10cm" height="10cm" viewBox="0 0 100 100">{body}</svg>"#
        )
    }

    #[test]
    fn the_depth_scan_skips_what_is_not_a_tag() {
        let text = r#"<?xml version="1.0"?><!DOCTYPE svg [ <!ENTITY a "<g>"> ]>
            <svg><!-- <g><g> --><g a=">" b='/>'><![CDATA[<g>]]><path/></g></svg>"#;
        assert_eq!(nesting_depth(text), 2);
        assert_eq!(nesting_depth("<svg><g/><g><g></g></g></svg>"), 3);
    }

    #[test]
    fn deep_nesting_is_refused_or_walked_without_overflowing_the_stack() {
        let deep = |n: usize| {
            format!(
                "<svg xmlns=\"http://www.w3.org/2000/svg\">{}<path d=\"M0 0 L1 1\"/>{}<line x2=\"1\"/></svg>",
                "<g transform=\"translate(1 0)\">".repeat(n),
                "</g>".repeat(n)
            )
        };
        // 20,000 levels (about 700 KB) once aborted the process in the parser.
        let err = strokes(&deep(20_000)).unwrap_err();
        assert!(err.contains("20001 levels deep") && err.contains("256"), "{err}");
        let s = strokes(&deep(MAX_DEPTH - 1)).unwrap();
        assert_eq!(s.len(), 2, "both strokes, in document order");
        assert_eq!(s[0][0], [255.0, 0.0], "every ancestor's transform applied");
        assert_eq!(s[1], vec![[0.0, 0.0], [1.0, 0.0]]);
    }

    #[test]
    fn paths_lines_and_polylines_in_document_order_with_transforms() {
        let s = strokes(&svg(
            r#"<defs><path d="M 0 0 L 1 1"/></defs>
               <g transform="translate(10 0)"><path d="M 0 0 L 10 0 M 0 5 L 10 5" transform="scale(2)"/></g>
               <line x1="0" y1="0" x2="3px" y2="4"/>
               <polygon points="0,0 1,0 1,1"/>
               <path d="M 0 0 L 9 9" display="none"/>"#,
        ))
        .unwrap();
        assert_eq!(
            s,
            vec![
                vec![[10.0, 0.0], [30.0, 0.0]],
                vec![[10.0, 10.0], [30.0, 10.0]],
                vec![[0.0, 0.0], [3.0, 4.0]],
                vec![[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 0.0]],
            ]
        );
    }

    #[test]
    fn what_would_change_the_shape_is_refused_with_a_message() {
        for (doc, needle) in [
            (svg(r#"<circle cx="5" cy="5" r="3"/>"#), "convert shapes and text to paths"),
            (svg(r#"<line x1="1mm" y1="0" x2="2" y2="2"/>"#), "units other than px"),
            (svg(r#"<svg><path d="M0 0 L1 1"/></svg>"#), "nested"),
            (svg(r#"<path d="M0 0 A 1 1 0 0 1 2 2"/>"#), "arcs"),
            (svg(r#"<path d="M0 0 L1 1" transform="scale(0 1)"/>"#), "collapses"),
            (
                r#"<svg xmlns="http://www.w3.org/2000/svg" preserveAspectRatio="none"/>"#
                    .to_string(),
                "preserveAspectRatio",
            ),
            ("<html/>".to_string(), "not <svg>"),
            ("<svg><path d=".to_string(), "not well-formed"),
        ] {
            let e = strokes(&doc).unwrap_err();
            assert!(e.contains(needle), "{doc}: {e}");
        }
    }
}
