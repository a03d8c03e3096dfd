//! Drawings (lists of polyline strokes) and their resampling to exactly `H`
//! points along arc length.
//!
//! Resampling rule (DESIGN section 2): every stroke gets at least one point, the
//! remaining `H - strokes` points are shared in proportion to stroke length
//! (largest-remainder rounding, ties to the earlier stroke). A stroke with `n`
//! points gets them at arc lengths `k L / (n - 1)`, `k = 0..n`, so both its ends
//! are kept; with `n = 1` it is its start point. The first point of each stroke
//! carries `lift = true`. Drawings with more than `H` strokes keep their `H`
//! longest, in their original order.

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::world::geometry::{distance, Point};

/// The default episode horizon `H`: points per resampled drawing, steps per episode.
pub const DEFAULT_HORIZON: usize = 50;

/// One drawing: strokes as polylines in canvas coordinates.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Drawing {
    /// The strokes, in drawing order; each has at least one point.
    pub strokes: Vec<Vec<Point>>,
}

/// A drawing resampled to `H` points: the expert's pen positions `g_1..g_H`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Resampled {
    /// The points `g_t`, canvas coordinates.
    pub points: Vec<Point>,
    /// `lifts[t]` is true when `points[t]` starts a stroke (the pen travels there
    /// without ink).
    pub lifts: Vec<bool>,
}

impl Resampled {
    /// Number of points (the horizon).
    pub fn len(&self) -> usize {
        self.points.len()
    }

    /// True when there are no points.
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    /// The pen-down segments `(g_{t-1}, g_t)` for every `t` that is not a lift.
    pub fn segments(&self) -> impl Iterator<Item = (Point, Point)> + '_ {
        (1..self.points.len())
            .filter(|&t| !self.lifts[t])
            .map(move |t| (self.points[t - 1], self.points[t]))
    }

    /// Checks the invariants: equal lengths, finite points, a lift at t = 0.
    pub fn validate(&self, horizon: usize) -> Result<()> {
        if self.points.len() != horizon || self.lifts.len() != horizon {
            return Err(Error::InvalidDrawing(format!(
                "expected {horizon} points and lifts, got {} and {}",
                self.points.len(),
                self.lifts.len()
            )));
        }
        if let Some(t) = self.points.iter().position(|p| !p[0].is_finite() || !p[1].is_finite()) {
            return Err(Error::InvalidDrawing(format!("point {t} is not finite")));
        }
        if !self.lifts[0] {
            return Err(Error::InvalidDrawing("the first point must start a stroke (lift)".into()));
        }
        Ok(())
    }
}

impl Drawing {
    /// Total number of points over all strokes.
    pub fn num_points(&self) -> usize {
        self.strokes.iter().map(Vec::len).sum()
    }

    /// Length of one stroke (sum of its segment lengths).
    pub fn stroke_length(stroke: &[Point]) -> f32 {
        stroke.windows(2).map(|w| distance(w[0], w[1])).sum()
    }

    /// Checks that there is at least one stroke, every stroke has a point, and
    /// every coordinate is finite.
    pub fn validate(&self) -> Result<()> {
        if self.strokes.is_empty() {
            return Err(Error::InvalidDrawing("no strokes".into()));
        }
        for (i, s) in self.strokes.iter().enumerate() {
            if s.is_empty() {
                return Err(Error::InvalidDrawing(format!("stroke {i} has no points")));
            }
            if s.iter().any(|p| !p[0].is_finite() || !p[1].is_finite()) {
                return Err(Error::InvalidDrawing(format!("stroke {i} has a non-finite point")));
            }
        }
        Ok(())
    }

    /// Resamples the drawing to exactly `horizon` points (see the module docs).
    pub fn resample(&self, horizon: usize) -> Result<Resampled> {
        self.validate()?;
        if horizon == 0 {
            return Err(Error::Config("horizon must be at least 1".into()));
        }
        let strokes = self.kept_strokes(horizon);
        let lengths: Vec<f32> = strokes.iter().map(|s| Self::stroke_length(s)).collect();
        let counts = allocate(&lengths, horizon);
        let mut points = Vec::with_capacity(horizon);
        let mut lifts = Vec::with_capacity(horizon);
        for ((stroke, &len), &n) in strokes.iter().zip(&lengths).zip(&counts) {
            for k in 0..n {
                let s = if n == 1 { 0.0 } else { len * k as f32 / (n - 1) as f32 };
                points.push(point_at(stroke, s));
                lifts.push(k == 0);
            }
        }
        debug_assert_eq!(points.len(), horizon);
        Ok(Resampled { points, lifts })
    }

    /// The strokes kept for resampling: all of them, or the `horizon` longest in
    /// their original order.
    fn kept_strokes(&self, horizon: usize) -> Vec<&[Point]> {
        if self.strokes.len() <= horizon {
            return self.strokes.iter().map(Vec::as_slice).collect();
        }
        let mut order: Vec<usize> = (0..self.strokes.len()).collect();
        // Longest first; ties keep the earlier stroke (stable sort).
        order.sort_by(|&a, &b| {
            Self::stroke_length(&self.strokes[b]).total_cmp(&Self::stroke_length(&self.strokes[a]))
        });
        let mut keep = order[..horizon].to_vec();
        keep.sort_unstable();
        keep.into_iter().map(|i| self.strokes[i].as_slice()).collect()
    }
}

/// Points per stroke: one each, the rest in proportion to length by largest
/// remainder. Sums to `horizon` exactly (requires `lengths.len() <= horizon`).
fn allocate(lengths: &[f32], horizon: usize) -> Vec<usize> {
    let n = lengths.len();
    let extra = horizon - n;
    let total: f64 = lengths.iter().map(|&l| l as f64).sum();
    let mut counts = vec![1usize; n];
    if extra == 0 {
        return counts;
    }
    if total <= 0.0 {
        // All strokes are dots: share evenly, earlier strokes first.
        for i in 0..extra {
            counts[i % n] += 1;
        }
        return counts;
    }
    let quotas: Vec<f64> = lengths.iter().map(|&l| l as f64 / total * extra as f64).collect();
    let mut given = 0;
    for (c, q) in counts.iter_mut().zip(&quotas) {
        let f = q.floor() as usize;
        *c += f;
        given += f;
    }
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by(|&a, &b| {
        (quotas[b] - quotas[b].floor()).total_cmp(&(quotas[a] - quotas[a].floor()))
    });
    for &i in order.iter().take(extra - given) {
        counts[i] += 1;
    }
    counts
}

/// The point at arc length `s` along a polyline (clamped to its ends).
fn point_at(stroke: &[Point], s: f32) -> Point {
    let mut acc = 0.0;
    for w in stroke.windows(2) {
        let d = distance(w[0], w[1]);
        if d > 0.0 && acc + d >= s {
            let u = ((s - acc) / d).clamp(0.0, 1.0);
            return [w[0][0] + u * (w[1][0] - w[0][0]), w[0][1] + u * (w[1][1] - w[0][1])];
        }
        acc += d;
    }
    if s <= 0.0 {
        stroke[0]
    } else {
        *stroke.last().expect("validated strokes have at least one point")
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn arb_drawing() -> impl Strategy<Value = Drawing> {
        let point = (-0.2f32..1.2, -0.2f32..1.2).prop_map(|(x, y)| [x, y]);
        let stroke = prop::collection::vec(point, 1..30);
        prop::collection::vec(stroke, 1..70).prop_map(|strokes| Drawing { strokes })
    }

    proptest! {
        #[test]
        fn resampling_gives_h_points_with_a_lift_on_each_stroke_start(d in arb_drawing(), h in 1usize..80) {
            let r = d.resample(h).unwrap();
            prop_assert_eq!(r.points.len(), h);
            prop_assert_eq!(r.lifts.len(), h);
            prop_assert!(r.lifts[0]);
            let kept = d.strokes.len().min(h);
            prop_assert_eq!(r.lifts.iter().filter(|&&l| l).count(), kept);
            // Every point lies inside the drawing's bounding box.
            let all: Vec<Point> = d.strokes.iter().flatten().copied().collect();
            let (lo_x, hi_x) = all.iter().fold((f32::MAX, f32::MIN), |(a, b), p| (a.min(p[0]), b.max(p[0])));
            let (lo_y, hi_y) = all.iter().fold((f32::MAX, f32::MIN), |(a, b), p| (a.min(p[1]), b.max(p[1])));
            for p in &r.points {
                prop_assert!(p[0] >= lo_x - 1e-5 && p[0] <= hi_x + 1e-5 && p[1] >= lo_y - 1e-5 && p[1] <= hi_y + 1e-5);
            }
            r.validate(h).unwrap();
        }

        #[test]
        fn allocation_sums_to_horizon(lengths in prop::collection::vec(0.0f32..3.0, 1..50), h in 50usize..120) {
            let c = allocate(&lengths, h);
            prop_assert_eq!(c.iter().sum::<usize>(), h);
            prop_assert!(c.iter().all(|&n| n >= 1));
        }
    }

    #[test]
    fn straight_stroke_is_evenly_spaced_and_keeps_ends() {
        let d = Drawing { strokes: vec![vec![[0.0, 0.0], [0.3, 0.0], [1.0, 0.0]]] };
        let r = d.resample(11).unwrap();
        for (k, p) in r.points.iter().enumerate() {
            assert!((p[0] - k as f32 / 10.0).abs() < 1e-6, "{k}: {p:?}");
        }
        assert_eq!(r.lifts.iter().filter(|&&l| l).count(), 1);
    }

    #[test]
    fn longer_strokes_get_more_points() {
        let d = Drawing {
            strokes: vec![
                vec![[0.0, 0.0], [0.1, 0.0]],
                vec![[0.0, 0.5], [0.9, 0.5]],
                vec![[0.5, 0.5]],
            ],
        };
        let r = d.resample(50).unwrap();
        let starts: Vec<usize> =
            r.lifts.iter().enumerate().filter(|(_, &l)| l).map(|(i, _)| i).collect();
        assert_eq!(starts.len(), 3);
        let n0 = starts[1] - starts[0];
        let n1 = starts[2] - starts[1];
        assert_eq!(starts[2], 49, "the dot stroke gets exactly one point");
        assert!(n1 > 8 * n0 / 2, "{n0} vs {n1}");
    }

    #[test]
    fn too_many_strokes_keep_the_longest() {
        let mut strokes: Vec<Vec<Point>> = (0..60).map(|i| vec![[0.0, i as f32 / 60.0]]).collect();
        strokes[7] = vec![[0.0, 0.0], [1.0, 0.0]];
        let r = Drawing { strokes }.resample(50).unwrap();
        assert_eq!(r.lifts.iter().filter(|&&l| l).count(), 50);
        // Kept: the long stroke and the 49 earliest dots (ties keep earlier strokes).
        assert_eq!(r.points[7], [0.0, 0.0]);
        assert!(r.points.iter().all(|p| p[1] < 50.0 / 60.0));
    }

    #[test]
    fn empty_drawing_is_an_error() {
        assert!(Drawing { strokes: vec![] }.resample(50).is_err());
        assert!(Drawing { strokes: vec![vec![]] }.resample(50).is_err());
        assert!(Drawing { strokes: vec![vec![[f32::NAN, 0.0]]] }.resample(50).is_err());
    }
}
