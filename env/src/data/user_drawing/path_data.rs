//! SVG path data (the `d` attribute) to polylines: the commands M, L, H, V, C,
//! S, Q, T and Z, absolute (upper case) and relative (lower case), with implicit
//! repeats as the SVG grammar allows. Curves are flattened into
//! [`CURVE_SEGMENTS`] straight pieces each; arcs (A) are refused, since a
//! handwritten character rarely needs them and a wrong arc is worse than none.
//!
//! Every subpath (each M) becomes its own polyline: a pen lift.

/// Straight pieces per Bézier curve. The drawing is resampled to the horizon
/// along arc length afterwards, so this only needs to follow the curve closely.
pub const CURVE_SEGMENTS: usize = 16;

/// A point in the SVG's user space.
pub type UserPoint = [f64; 2];

/// Parses path data into polylines (one per subpath). The error names the
/// offending command or number and its byte offset.
pub fn parse(d: &str) -> Result<Vec<Vec<UserPoint>>, String> {
    let mut tokens = Tokens { text: d, pos: 0 };
    let mut builder = Builder::default();
    let mut command: Option<char> = None;
    loop {
        tokens.skip_separators();
        let Some(c) = tokens.peek() else { break };
        let cmd = if c.is_ascii_alphabetic() {
            tokens.pos += 1;
            c
        } else {
            // Implicit repeat: after M the pairs are L, otherwise the command repeats.
            match command {
                Some('M') => 'L',
                Some('m') => 'l',
                Some('Z' | 'z') | None => {
                    return Err(format!(
                        "expected a command letter at byte {}, found {c:?}",
                        tokens.pos
                    ))
                }
                Some(other) => other,
            }
        };
        if command.is_none() && !matches!(cmd, 'M' | 'm') {
            return Err(format!(
                "path data must start with M (moveto), found {cmd:?} at byte {}",
                tokens.pos - 1
            ));
        }
        command = Some(cmd);
        builder.apply(cmd, &mut tokens)?;
    }
    Ok(builder.finish())
}

struct Tokens<'a> {
    text: &'a str,
    pos: usize,
}

impl Tokens<'_> {
    fn peek(&self) -> Option<char> {
        self.text[self.pos..].chars().next()
    }

    fn skip_separators(&mut self) {
        while let Some(c) = self.peek() {
            if c.is_ascii_whitespace() || c == ',' {
                self.pos += 1;
            } else {
                break;
            }
        }
    }

    /// One number: sign, digits, fraction, exponent (`-1.5e-3`, `.5`, `1.`).
    fn number(&mut self, cmd: char) -> Result<f64, String> {
        self.skip_separators();
        let rest = &self.text[self.pos..];
        let bytes = rest.as_bytes();
        let mut i = 0;
        if i < bytes.len() && (bytes[i] == b'+' || bytes[i] == b'-') {
            i += 1;
        }
        let mut digits = 0;
        while i < bytes.len() && bytes[i].is_ascii_digit() {
            i += 1;
            digits += 1;
        }
        if i < bytes.len() && bytes[i] == b'.' {
            i += 1;
            while i < bytes.len() && bytes[i].is_ascii_digit() {
                i += 1;
                digits += 1;
            }
        }
        if digits == 0 {
            let found: String = rest.chars().take(12).collect();
            return Err(format!(
                "command {cmd}: expected a number at byte {}, found {:?}",
                self.pos,
                if found.is_empty() { "the end".to_string() } else { found }
            ));
        }
        if i < bytes.len() && (bytes[i] == b'e' || bytes[i] == b'E') {
            let mut j = i + 1;
            if j < bytes.len() && (bytes[j] == b'+' || bytes[j] == b'-') {
                j += 1;
            }
            let start = j;
            while j < bytes.len() && bytes[j].is_ascii_digit() {
                j += 1;
            }
            if j > start {
                i = j;
            }
        }
        let v: f64 = rest[..i].parse().map_err(|_| {
            format!("command {cmd}: bad number {:?} at byte {}", &rest[..i], self.pos)
        })?;
        if !v.is_finite() {
            return Err(format!(
                "command {cmd}: number {:?} at byte {} is out of range",
                &rest[..i],
                self.pos
            ));
        }
        self.pos += i;
        Ok(v)
    }

    fn pair(&mut self, cmd: char) -> Result<UserPoint, String> {
        Ok([self.number(cmd)?, self.number(cmd)?])
    }
}

/// The pen state while the commands are read.
#[derive(Default)]
struct Builder {
    done: Vec<Vec<UserPoint>>,
    current: Vec<UserPoint>,
    pen: UserPoint,
    subpath_start: UserPoint,
    /// The last control point of the previous C/S (for S) or Q/T (for T).
    last_cubic: Option<UserPoint>,
    last_quad: Option<UserPoint>,
}

impl Builder {
    fn apply(&mut self, cmd: char, t: &mut Tokens) -> Result<(), String> {
        let relative = cmd.is_ascii_lowercase();
        let base = if relative { self.pen } else { [0.0, 0.0] };
        let at = |p: UserPoint| [base[0] + p[0], base[1] + p[1]];
        let (mut next_cubic, mut next_quad) = (None, None);
        match cmd.to_ascii_uppercase() {
            'M' => {
                let p = at(t.pair(cmd)?);
                self.close_polyline();
                self.current.push(p);
                self.pen = p;
                self.subpath_start = p;
            }
            'L' => {
                let p = at(t.pair(cmd)?);
                self.line_to(p);
            }
            'H' => {
                let x = t.number(cmd)? + if relative { self.pen[0] } else { 0.0 };
                self.line_to([x, self.pen[1]]);
            }
            'V' => {
                let y = t.number(cmd)? + if relative { self.pen[1] } else { 0.0 };
                self.line_to([self.pen[0], y]);
            }
            'C' => {
                let (c1, c2, p) = (at(t.pair(cmd)?), at(t.pair(cmd)?), at(t.pair(cmd)?));
                self.cubic(c1, c2, p);
                next_cubic = Some(c2);
            }
            'S' => {
                let c1 = reflect(self.last_cubic, self.pen);
                let (c2, p) = (at(t.pair(cmd)?), at(t.pair(cmd)?));
                self.cubic(c1, c2, p);
                next_cubic = Some(c2);
            }
            'Q' => {
                let (c, p) = (at(t.pair(cmd)?), at(t.pair(cmd)?));
                self.quad(c, p);
                next_quad = Some(c);
            }
            'T' => {
                let c = reflect(self.last_quad, self.pen);
                let p = at(t.pair(cmd)?);
                self.quad(c, p);
                next_quad = Some(c);
            }
            'Z' => {
                if !self.current.is_empty() {
                    let start = self.subpath_start;
                    self.line_to(start);
                }
            }
            'A' => return Err(format!("arcs (command {cmd} at byte {}) are not supported: convert them to curves (e.g. Inkscape's Path > Object to Path)", t.pos - 1)),
            _ => return Err(format!("unknown path command {cmd:?} at byte {}", t.pos - 1)),
        }
        self.last_cubic = next_cubic;
        self.last_quad = next_quad;
        Ok(())
    }

    fn ensure_started(&mut self) {
        if self.current.is_empty() {
            // A drawing command right after Z (or at the very start) continues from the pen.
            self.current.push(self.pen);
            self.subpath_start = self.pen;
        }
    }

    fn line_to(&mut self, p: UserPoint) {
        self.ensure_started();
        self.current.push(p);
        self.pen = p;
    }

    fn cubic(&mut self, c1: UserPoint, c2: UserPoint, p: UserPoint) {
        self.ensure_started();
        let p0 = self.pen;
        for k in 1..=CURVE_SEGMENTS {
            let s = k as f64 / CURVE_SEGMENTS as f64;
            let u = 1.0 - s;
            let w = [u * u * u, 3.0 * u * u * s, 3.0 * u * s * s, s * s * s];
            self.current.push([
                w[0] * p0[0] + w[1] * c1[0] + w[2] * c2[0] + w[3] * p[0],
                w[0] * p0[1] + w[1] * c1[1] + w[2] * c2[1] + w[3] * p[1],
            ]);
        }
        self.pen = p;
    }

    fn quad(&mut self, c: UserPoint, p: UserPoint) {
        self.ensure_started();
        let p0 = self.pen;
        for k in 1..=CURVE_SEGMENTS {
            let s = k as f64 / CURVE_SEGMENTS as f64;
            let u = 1.0 - s;
            let w = [u * u, 2.0 * u * s, s * s];
            self.current.push([
                w[0] * p0[0] + w[1] * c[0] + w[2] * p[0],
                w[0] * p0[1] + w[1] * c[1] + w[2] * p[1],
            ]);
        }
        self.pen = p;
    }

    /// Ends the current polyline, if it has points.
    fn close_polyline(&mut self) {
        if !self.current.is_empty() {
            self.done.push(std::mem::take(&mut self.current));
        }
    }

    fn finish(mut self) -> Vec<Vec<UserPoint>> {
        self.close_polyline();
        self.done
    }
}

/// The reflection of the previous control point about the pen (S and T), or the
/// pen itself when the previous command was not of the same kind.
fn reflect(previous: Option<UserPoint>, pen: UserPoint) -> UserPoint {
    match previous {
        Some(c) => [2.0 * pen[0] - c[0], 2.0 * pen[1] - c[1]],
        None => pen,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lines_and_subpaths_become_polylines() {
        let p = parse("M 0 0 L 10 0 10 10 M20,20 h 5 v -5 z").unwrap();
        assert_eq!(
            p,
            vec![
                vec![[0.0, 0.0], [10.0, 0.0], [10.0, 10.0]],
                vec![[20.0, 20.0], [25.0, 20.0], [25.0, 15.0], [20.0, 20.0]]
            ]
        );
        // Relative moveto's implicit pairs are relative linetos.
        assert_eq!(parse("m1 1 2 0 0 2").unwrap(), vec![vec![[1.0, 1.0], [3.0, 1.0], [3.0, 3.0]]]);
        // Compact number syntax: signs and dots separate numbers.
        assert_eq!(parse("M1-2L.5.5").unwrap(), vec![vec![[1.0, -2.0], [0.5, 0.5]]]);
        assert_eq!(parse("M1e1,2E-1").unwrap(), vec![vec![[10.0, 0.2]]]);
    }

    #[test]
    fn curves_are_flattened_through_their_end_points() {
        let p = parse("M0 0 C 0 10 10 10 10 0").unwrap();
        assert_eq!(p[0].len(), 1 + CURVE_SEGMENTS);
        assert_eq!(*p[0].last().unwrap(), [10.0, 0.0]);
        // The midpoint of this symmetric cubic is at (5, 7.5).
        let mid = p[0][CURVE_SEGMENTS / 2];
        assert!((mid[0] - 5.0).abs() < 1e-12 && (mid[1] - 7.5).abs() < 1e-12, "{mid:?}");
        // S reflects the previous control point: a smooth continuation.
        let s = parse("M0 0 C 0 10 10 10 10 0 S 20 -10 20 0").unwrap();
        let q = parse("M0 0 C 0 10 10 10 10 0 C 10 -10 20 -10 20 0").unwrap();
        assert_eq!(s, q);
        let t = parse("M0 0 Q 5 10 10 0 T 20 0").unwrap();
        let q2 = parse("M0 0 Q 5 10 10 0 Q 15 -10 20 0").unwrap();
        assert_eq!(t, q2);
    }

    #[test]
    fn bad_path_data_is_refused_with_its_place() {
        for (d, needle) in [
            ("L 1 2", "must start with M"),
            ("M 1", "expected a number"),
            ("M 0 0 A 5 5 0 0 1 10 10", "arcs"),
            ("M 0 0 X 1 2", "unknown path command"),
            ("M 0 0 L 1e999 0", "out of range"),
            ("M 0 0 Z 1 2", "expected a command letter"),
            ("M 0 0 L abc", "expected a number"),
        ] {
            let e = parse(d).unwrap_err();
            assert!(e.contains(needle), "{d}: {e}");
        }
        assert_eq!(parse("").unwrap(), Vec::<Vec<UserPoint>>::new());
    }
}
