//! Points and the affine task dynamics (rotation, shear, zoom, shift about the
//! canvas centre).

use serde::{Deserialize, Serialize};

/// The side of an Omniglot image in pixels: the canvas's unit is this many
/// pixels, and motor coordinates and pixel shifts are divided by it.
pub const OMNIGLOT_PIXELS: f32 = 105.0;

/// A point in canvas or action coordinates (unit square, origin top-left, y down).
pub type Point = [f32; 2];

/// The canvas centre, about which the dynamics are composed.
pub const CENTRE: Point = [0.5, 0.5];

/// The parameters of one task's hidden dynamics `A_T` (action space -> canvas).
///
/// `A_T(a) = c + Z R S (a - c) + shift`, with `c` the canvas centre, `S` a shear
/// `[[1, shear], [0, 1]]`, `R` a rotation by `rotation` radians and `Z` an
/// isotropic zoom by `zoom`. All zero (and `zoom = 1`) is the identity.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Dynamics {
    /// Rotation in radians.
    pub rotation: f32,
    /// Horizontal shear factor.
    pub shear: f32,
    /// Isotropic scale factor (1 = no zoom).
    pub zoom: f32,
    /// Translation in canvas units.
    pub shift: Point,
}

impl Default for Dynamics {
    fn default() -> Self {
        Self::IDENTITY
    }
}

/// Length of [`Dynamics::features`].
pub const DYNAMICS_DIM: usize = 6;

impl Dynamics {
    /// The identity map.
    pub const IDENTITY: Dynamics =
        Dynamics { rotation: 0.0, shear: 0.0, zoom: 1.0, shift: [0.0, 0.0] };

    /// The affine map these parameters describe.
    pub fn affine(&self) -> Affine {
        let (s, c) = self.rotation.sin_cos();
        // R * Sh = [[c, -s], [s, c]] * [[1, k], [0, 1]]
        let k = self.shear;
        let z = self.zoom;
        let m = [[z * c, z * (c * k - s)], [z * s, z * (s * k + c)]];
        Affine::about_centre(m, self.shift)
    }

    /// The dynamics as the [`DYNAMICS_DIM`] numbers a model reads when it is
    /// given them (the ceiling reference of `model.dynamics_input`): the
    /// forward map's linear part row by row, then its offset, `[m00, m01,
    /// m10, m11, b0, b1]` (continuous in every parameter, unlike the angle).
    pub fn features(&self) -> [f32; DYNAMICS_DIM] {
        let a = self.affine();
        [a.m[0][0], a.m[0][1], a.m[1][0], a.m[1][1], a.b[0], a.b[1]]
    }

    /// Whether every parameter is finite and the zoom is positive.
    pub fn is_valid(&self) -> bool {
        [self.rotation, self.shear, self.zoom, self.shift[0], self.shift[1]]
            .iter()
            .all(|v| v.is_finite())
            && self.zoom > 0.0
    }
}

/// A 2-D affine map `p = m * a + b`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Affine {
    /// The linear part, row-major.
    pub m: [[f32; 2]; 2],
    /// The offset.
    pub b: Point,
}

impl Affine {
    /// The identity map.
    pub const IDENTITY: Affine = Affine { m: [[1.0, 0.0], [0.0, 1.0]], b: [0.0, 0.0] };

    /// `p = c + m (a - c) + shift` with `c` the canvas centre.
    pub fn about_centre(m: [[f32; 2]; 2], shift: Point) -> Affine {
        let mc = mul(m, CENTRE);
        Affine { m, b: [CENTRE[0] - mc[0] + shift[0], CENTRE[1] - mc[1] + shift[1]] }
    }

    /// Applies the map to a point.
    #[inline]
    pub fn apply(&self, a: Point) -> Point {
        let p = mul(self.m, a);
        [p[0] + self.b[0], p[1] + self.b[1]]
    }

    /// The determinant of the linear part.
    pub fn det(&self) -> f32 {
        self.m[0][0] * self.m[1][1] - self.m[0][1] * self.m[1][0]
    }

    /// The inverse map, or `None` when the linear part is singular.
    pub fn inverse(&self) -> Option<Affine> {
        let d = self.det();
        if !d.is_finite() || d.abs() < 1e-12 {
            return None;
        }
        let [[a, b], [c, e]] = self.m;
        let mi = [[e / d, -b / d], [-c / d, a / d]];
        let ob = mul(mi, self.b);
        Some(Affine { m: mi, b: [-ob[0], -ob[1]] })
    }
}

#[inline]
fn mul(m: [[f32; 2]; 2], v: Point) -> Point {
    [m[0][0] * v[0] + m[0][1] * v[1], m[1][0] * v[0] + m[1][1] * v[1]]
}

/// Euclidean distance between two points.
#[inline]
pub fn distance(a: Point, b: Point) -> f32 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn dynamics_features_are_the_forward_map() {
        assert_eq!(Dynamics::IDENTITY.features(), [1.0, 0.0, 0.0, 1.0, 0.0, 0.0]);
        let d = Dynamics { rotation: 0.3, shear: 0.2, zoom: 1.1, shift: [0.05, -0.02] };
        let (f, a) = (d.features(), d.affine());
        let p = [0.3f32, 0.7];
        let mapped = a.apply(p);
        let by_features = [f[0] * p[0] + f[1] * p[1] + f[4], f[2] * p[0] + f[3] * p[1] + f[5]];
        assert!(
            (mapped[0] - by_features[0]).abs() < 1e-6 && (mapped[1] - by_features[1]).abs() < 1e-6
        );
    }

    proptest! {
        #[test]
        fn dynamics_and_inverse_round_trip(
            rotation in -3.2f32..3.2, shear in -0.4f32..0.4, zoom in 0.7f32..1.3,
            sx in -0.1f32..0.1, sy in -0.1f32..0.1, x in -1.0f32..2.0, y in -1.0f32..2.0,
        ) {
            let a = Dynamics { rotation, shear, zoom, shift: [sx, sy] }.affine();
            let inv = a.inverse().expect("zoom > 0 and |shear| < 1 keep the map invertible");
            let back = inv.apply(a.apply([x, y]));
            prop_assert!(distance(back, [x, y]) < 1e-5, "{back:?} vs {:?}", [x, y]);
            let fwd = a.apply(inv.apply([x, y]));
            prop_assert!(distance(fwd, [x, y]) < 1e-5);
        }

        #[test]
        fn centre_moves_only_by_shift(rotation in -3.2f32..3.2, shear in -0.4f32..0.4, zoom in 0.7f32..1.3) {
            let a = Dynamics { rotation, shear, zoom, shift: [0.05, -0.02] }.affine();
            let c = a.apply(CENTRE);
            prop_assert!(distance(c, [0.55, 0.48]) < 1e-6);
        }
    }

    #[test]
    fn identity_parameters_give_identity_map() {
        let a = Dynamics::IDENTITY.affine();
        assert_eq!(a.apply([0.25, 0.75]), [0.25, 0.75]);
        assert!(Affine { m: [[1.0, 2.0], [2.0, 4.0]], b: [0.0, 0.0] }.inverse().is_none());
    }

    #[test]
    fn rotation_is_counter_clockwise_in_math_convention() {
        // A quarter turn maps the offset (+x) to (+y) about the centre.
        let a = Dynamics { rotation: std::f32::consts::FRAC_PI_2, ..Dynamics::IDENTITY }.affine();
        let p = a.apply([0.75, 0.5]);
        assert!(distance(p, [0.5, 0.75]) < 1e-6, "{p:?}");
    }
}
