//! The Omniglot stroke file format: a line `START`, then for each stroke its
//! points one per line as `x,y,t` (pixels, y upward so negative inside the image,
//! t in milliseconds), then a line `BREAK` ending that stroke.
//!
//! The parser is strict about content (every point line has three finite numbers,
//! nothing before `START`, no empty stroke) and lenient about layout (blank lines,
//! CRLF, surrounding whitespace, a last stroke without its `BREAK`).

use crate::error::{Error, Result};
use crate::world::drawing::Drawing;

use crate::world::geometry::OMNIGLOT_PIXELS;

/// One point of a stroke file, in its own units.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotorPoint {
    /// x in pixels, to the right.
    pub x: f64,
    /// y in pixels, upward (negative inside the image).
    pub y: f64,
    /// Time in milliseconds.
    pub t: f64,
}

/// The strokes of one stroke file.
pub type MotorStrokes = Vec<Vec<MotorPoint>>;

/// Parses the text of a stroke file. `path` names the file in errors.
pub fn parse(text: &str, path: &str) -> Result<MotorStrokes> {
    let bad =
        |line: usize, reason: String| Error::BadStrokeFile { path: path.to_string(), line, reason };
    let mut strokes = Vec::new();
    let mut current: Vec<MotorPoint> = Vec::new();
    let mut started = false;
    for (i, raw) in text.lines().enumerate() {
        let line_no = i + 1;
        let line = raw.trim();
        match line {
            "" => continue,
            "START" => {
                if started {
                    return Err(bad(line_no, "a second START".into()));
                }
                started = true;
            }
            "BREAK" => {
                if !started {
                    return Err(bad(line_no, "BREAK before START".into()));
                }
                if current.is_empty() {
                    return Err(bad(line_no, "empty stroke (BREAK with no points)".into()));
                }
                strokes.push(std::mem::take(&mut current));
            }
            _ => {
                if !started {
                    return Err(bad(line_no, format!("expected START, found {line:?}")));
                }
                current.push(parse_point(line).map_err(|r| bad(line_no, r))?);
            }
        }
    }
    if !current.is_empty() {
        strokes.push(current);
    }
    if !started {
        return Err(bad(1, "no START line (empty or foreign file)".into()));
    }
    if strokes.is_empty() {
        return Err(bad(1, "no strokes".into()));
    }
    Ok(strokes)
}

fn parse_point(line: &str) -> std::result::Result<MotorPoint, String> {
    let fields: Vec<&str> = line.split(',').map(str::trim).collect();
    if fields.len() != 3 {
        return Err(format!("expected x,y,t, found {} fields in {line:?}", fields.len()));
    }
    let mut v = [0.0f64; 3];
    for (slot, (f, name)) in v.iter_mut().zip(fields.iter().zip(["x", "y", "t"])) {
        *slot = f.parse::<f64>().map_err(|_| format!("{name} is not a number: {f:?}"))?;
        if !slot.is_finite() {
            return Err(format!("{name} is not finite: {f:?}"));
        }
    }
    Ok(MotorPoint { x: v[0], y: v[1], t: v[2] })
}

/// Writes strokes in the stroke file format (the inverse of [`parse`]).
pub fn write(strokes: &MotorStrokes) -> String {
    let mut out = String::from("START\n");
    for stroke in strokes {
        for p in stroke {
            out.push_str(&format!("{},{},{}\n", p.x, p.y, p.t));
        }
        out.push_str("BREAK\n");
    }
    out
}

/// Converts motor strokes to a canvas drawing: `(x, y) -> (x / 105, -y / 105)`.
pub fn to_drawing(strokes: &MotorStrokes) -> Drawing {
    Drawing {
        strokes: strokes
            .iter()
            .map(|s| {
                s.iter()
                    .map(|p| {
                        [
                            (p.x / OMNIGLOT_PIXELS as f64) as f32,
                            (-p.y / OMNIGLOT_PIXELS as f64) as f32,
                        ]
                    })
                    .collect()
            })
            .collect(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn arb_strokes() -> impl Strategy<Value = MotorStrokes> {
        let p = (-20.0f64..130.0, -130.0f64..20.0, 0.0f64..1e5).prop_map(|(x, y, t)| MotorPoint {
            x,
            y,
            t,
        });
        prop::collection::vec(prop::collection::vec(p, 1..20), 1..8)
    }

    proptest! {
        #[test]
        fn any_well_formed_file_round_trips(s in arb_strokes()) {
            let text = write(&s);
            prop_assert_eq!(parse(&text, "mem").unwrap(), s.clone());
            // Layout leniency: CRLF and blank lines parse the same.
            let crlf = text.replace('\n', "\r\n\r\n");
            prop_assert_eq!(parse(&crlf, "mem").unwrap(), s);
        }

        #[test]
        fn a_corrupted_point_line_is_rejected_with_its_line(s in arb_strokes(), junk in "[a-z;]{1,5}") {
            let text = write(&s);
            let mut lines: Vec<String> = text.lines().map(String::from).collect();
            lines[1] = format!("{junk},{}", lines[1]);
            let err = parse(&lines.join("\n"), "f.txt").unwrap_err();
            match err {
                Error::BadStrokeFile { line, path, .. } => { prop_assert_eq!(line, 2); prop_assert_eq!(path, "f.txt"); }
                e => prop_assert!(false, "unexpected {e}"),
            }
        }
    }

    #[test]
    fn malformed_files_are_errors_naming_the_line() {
        let cases = [
            ("", 1),
            ("1,2,3\nBREAK\n", 1),
            ("START\n1,2\nBREAK\n", 2),
            ("START\n1,2,3\nBREAK\nBREAK\n", 4),
            ("START\n1,nan,3\nBREAK\n", 2),
            ("START\n1,2,3,4\nBREAK\n", 2),
            ("START\nSTART\n", 2),
            ("START\n", 1),
        ];
        for (text, want) in cases {
            match parse(text, "x.txt") {
                Err(Error::BadStrokeFile { line, .. }) => assert_eq!(line, want, "{text:?}"),
                other => panic!("{text:?} gave {other:?}"),
            }
        }
    }

    #[test]
    fn coordinates_map_to_the_unit_canvas() {
        let s = parse("START\n0,0,0\n105,-105,10\nBREAK\n", "m").unwrap();
        let d = to_drawing(&s);
        assert_eq!(d.strokes[0], vec![[0.0, 0.0], [1.0, 1.0]]);
    }
}
