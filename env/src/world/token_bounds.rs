//! Finite bounds of the step token `[a_{t-1} (3), p_{t-1} (2), r_{t-1}, (t-1)/H]`
//! for actions kept inside a box: what Gymnasium's observation space states
//! when a wrapper clips the actions (the environment itself takes any finite
//! action, so its own token is unbounded).
//!
//! With the action's `(x, y)` in `[lo, hi]^2` and the dynamics
//! `A(a) = c + Z R S (a - c) + shift` drawn from an [`AugmentConfig`], the pen
//! lies within `|p - c| <= z_max sigma_max(S) |a - c| + shift_max` per axis,
//! and the reward `-|a - a*|` is at least `-(|a - c| + |a* - c|)`, where the
//! expert's `a* = A^-1(g)` for a drawing point `g`. Drawing points lie in the
//! unit canvas; the bound allows them half a canvas beyond it on every side.

use crate::error::{Error, Result};
use crate::world::geometry::CENTRE;
use crate::world::geometry::OMNIGLOT_PIXELS;
use crate::world::stroke_env::OBS_DIM;
use crate::world::task::AugmentConfig;

/// How far beyond the unit canvas the bound lets a drawing point lie.
const CANVAS_MARGIN: f32 = 0.5;

/// The largest and smallest singular values of the shear `[[1, k], [0, 1]]`.
fn shear_singular_values(k: f32) -> (f32, f32) {
    let root = (k * k + 4.0).sqrt();
    ((root + k.abs()) / 2.0, (root - k.abs()) / 2.0)
}

/// `(low, high)` of the step token when every action lies in the box
/// `[low, high]` (x, y, lift).
pub fn step_token_bounds(
    augment: &AugmentConfig,
    action_low: [f32; 3],
    action_high: [f32; 3],
) -> Result<([f32; OBS_DIM], [f32; OBS_DIM])> {
    augment.validate()?;
    if action_low.iter().chain(&action_high).any(|v| !v.is_finite())
        || action_low.iter().zip(&action_high).any(|(l, h)| l > h)
    {
        return Err(Error::Config(format!(
            "the action box must be finite with low <= high, got {action_low:?} to {action_high:?}"
        )));
    }
    // The farthest an action's (x, y) lies from the centre, in the Euclidean norm.
    let reach =
        |k: usize| (action_low[k] - CENTRE[k]).abs().max((action_high[k] - CENTRE[k]).abs());
    let action_radius = reach(0).hypot(reach(1));
    let (s_max, s_min) = shear_singular_values(augment.shear);
    let (z_max, z_min) = (1.0 + augment.zoom, 1.0 - augment.zoom);
    let shift = augment.shift_px / OMNIGLOT_PIXELS;
    let pen_reach = z_max * s_max * action_radius + shift;
    let goal_radius =
        (0.5 + CANVAS_MARGIN) * std::f32::consts::SQRT_2 + shift * std::f32::consts::SQRT_2;
    let expert_radius = goal_radius / (z_min * s_min);
    let worst_reward = -(action_radius + expert_radius);
    let low = [
        action_low[0],
        action_low[1],
        action_low[2],
        CENTRE[0] - pen_reach,
        CENTRE[1] - pen_reach,
        worst_reward,
        0.0,
    ];
    let high = [
        action_high[0],
        action_high[1],
        action_high[2],
        CENTRE[0] + pen_reach,
        CENTRE[1] + pen_reach,
        0.0,
        1.0,
    ];
    Ok((low, high))
}
