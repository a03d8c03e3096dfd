//! SVG's `transform` attribute: a list of `matrix`, `translate`, `scale`,
//! `rotate` (with an optional centre), `skewX` and `skewY`, applied right to
//! left as SVG specifies.

use super::path_data::UserPoint;

/// A 2-D affine map in SVG's `matrix(a b c d e f)` order:
/// `x' = a x + c y + e`, `y' = b x + d y + f`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Transform(pub [f64; 6]);

impl Transform {
    /// The identity.
    pub const IDENTITY: Transform = Transform([1.0, 0.0, 0.0, 1.0, 0.0, 0.0]);

    /// `self * other`: `other` applies first.
    pub fn then_inner(&self, other: &Transform) -> Transform {
        let [a, b, c, d, e, f] = self.0;
        let [a2, b2, c2, d2, e2, f2] = other.0;
        Transform([
            a * a2 + c * b2,
            b * a2 + d * b2,
            a * c2 + c * d2,
            b * c2 + d * d2,
            a * e2 + c * f2 + e,
            b * e2 + d * f2 + f,
        ])
    }

    /// The image of a point.
    pub fn apply(&self, p: UserPoint) -> UserPoint {
        let [a, b, c, d, e, f] = self.0;
        [a * p[0] + c * p[1] + e, b * p[0] + d * p[1] + f]
    }

    /// Whether the map collapses the plane onto a line or a point (its
    /// determinant is zero relative to its size).
    pub fn is_degenerate(&self) -> bool {
        let [a, b, c, d, ..] = self.0;
        (a * d - b * c).abs() < 1e-12 * (a * a + b * b + c * c + d * d).max(1e-300)
    }
}

/// Parses a transform list. The error names the function that does not parse.
pub fn parse(text: &str) -> Result<Transform, String> {
    let mut total = Transform::IDENTITY;
    let mut rest = text.trim();
    while !rest.is_empty() {
        let open = rest
            .find('(')
            .ok_or_else(|| format!("transform {text:?}: expected name(...), found {rest:?}"))?;
        let close = rest.find(')').ok_or_else(|| format!("transform {text:?}: missing ')'"))?;
        if close < open {
            return Err(format!("transform {text:?}: ')' before '('"));
        }
        let name = rest[..open].trim();
        let args: Vec<f64> = rest[open + 1..close]
            .split(|c: char| c == ',' || c.is_ascii_whitespace())
            .filter(|s| !s.is_empty())
            .map(|s| {
                s.parse::<f64>()
                    .ok()
                    .filter(|v| v.is_finite())
                    .ok_or_else(|| format!("transform {name}: bad number {s:?}"))
            })
            .collect::<Result<_, _>>()?;
        total = total.then_inner(&function(name, &args)?);
        rest = rest[close + 1..].trim_start_matches(|c: char| c == ',' || c.is_ascii_whitespace());
    }
    if total.is_degenerate() {
        return Err(format!("transform {text:?} collapses the drawing to a line or a point"));
    }
    Ok(total)
}

fn function(name: &str, args: &[f64]) -> Result<Transform, String> {
    let arity = |ok: &[usize]| {
        if ok.contains(&args.len()) {
            Ok(())
        } else {
            Err(format!("transform {name} takes {ok:?} numbers, got {}", args.len()))
        }
    };
    Ok(match name {
        "matrix" => {
            arity(&[6])?;
            Transform([args[0], args[1], args[2], args[3], args[4], args[5]])
        }
        "translate" => {
            arity(&[1, 2])?;
            Transform([1.0, 0.0, 0.0, 1.0, args[0], args.get(1).copied().unwrap_or(0.0)])
        }
        "scale" => {
            arity(&[1, 2])?;
            let sx = args[0];
            Transform([sx, 0.0, 0.0, args.get(1).copied().unwrap_or(sx), 0.0, 0.0])
        }
        "rotate" => {
            arity(&[1, 3])?;
            let (s, c) = args[0].to_radians().sin_cos();
            let r = Transform([c, s, -s, c, 0.0, 0.0]);
            if args.len() == 3 {
                let (cx, cy) = (args[1], args[2]);
                Transform([1.0, 0.0, 0.0, 1.0, cx, cy])
                    .then_inner(&r)
                    .then_inner(&Transform([1.0, 0.0, 0.0, 1.0, -cx, -cy]))
            } else {
                r
            }
        }
        "skewX" => {
            arity(&[1])?;
            Transform([1.0, 0.0, args[0].to_radians().tan(), 1.0, 0.0, 0.0])
        }
        "skewY" => {
            arity(&[1])?;
            Transform([1.0, args[0].to_radians().tan(), 0.0, 1.0, 0.0, 0.0])
        }
        other => return Err(format!("unknown transform function {other:?}")),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: UserPoint, b: UserPoint) -> bool {
        (a[0] - b[0]).abs() < 1e-9 && (a[1] - b[1]).abs() < 1e-9
    }

    #[test]
    fn functions_compose_right_to_left() {
        // translate then scale: the scale applies first.
        let t = parse("translate(10, 20) scale(2)").unwrap();
        assert!(close(t.apply([1.0, 1.0]), [12.0, 22.0]));
        let r = parse("rotate(90)").unwrap();
        assert!(close(r.apply([1.0, 0.0]), [0.0, 1.0]));
        let rc = parse("rotate(180 5 5)").unwrap();
        assert!(close(rc.apply([0.0, 0.0]), [10.0, 10.0]));
        let m = parse("matrix(1 0 0 1 3 4)").unwrap();
        assert!(close(m.apply([0.0, 0.0]), [3.0, 4.0]));
        let k = parse("skewX(45)").unwrap();
        assert!(close(k.apply([0.0, 1.0]), [1.0, 1.0]));
        assert_eq!(parse("  ").unwrap(), Transform::IDENTITY);
    }

    #[test]
    fn bad_transforms_are_refused() {
        for (t, needle) in [
            ("scale(0)", "collapses"),
            ("matrix(1 2 3)", "takes"),
            ("wobble(3)", "unknown transform"),
            ("translate(x)", "bad number"),
            ("rotate(30", "missing"),
        ] {
            let e = parse(t).unwrap_err();
            assert!(e.contains(needle), "{t}: {e}");
        }
    }
}
