//! The probing teacher of the attempts context (`data.sequence.attempt_teacher
//! = "trilateration"`): what an attempt of a training sequence plays, so that
//! the model learns to explore by itself rather than by the evaluator's noise.
//!
//! An imitation-trained attempt repeats its best guess, which leaves the
//! circles its rewards draw concentric: nothing new is learned from them
//! (docs/RESULTS.md, section 9). In the manner of Algorithm Distillation, the
//! attempts after the model's own first one are played by a teacher that
//! probes around that guess and whose probes fix the expert's point, and the
//! model is trained to imitate the teacher there and the expert elsewhere:
//! - attempt 1: the model's own guess (played by the model; target: the expert);
//! - attempt 2: the first attempt's executed point moved `step` to the right;
//! - attempt 3: one of the two points where the circles of attempts 1 and 2
//!   meet (the one below their centres' line): exact when it is the right one,
//!   and in any case off the line, so that three circles fix the point;
//! - attempt 4 on: the model again, its target the expert (what trilateration
//!   of the three circles gives exactly).
//!
//! Every quantity is the model's own information: its executed actions and
//! their rewards. The teacher's pen lift is the expert's (rewards do not
//! measure the lift; it is read from the goal image).
//!
//! The continuity teacher (`attempt_teacher = "continuity"`,
//! [`continuity_path`]) plays attempts 2 and 3 as the `reward-continuity`
//! floor would: its best path from the circles before, the goal image and
//! the dynamics (which the model can fit to its own pens exactly).

use crate::policies::continuity_oracle::ContinuityConfig;
use crate::policies::image_oracle::Map;
use crate::policies::reward_oracles::{intersections, Circle};
use crate::world::geometry::Dynamics;
use crate::world::render::GoalImage;

/// The continuity teacher's settings: the floor's, with fewer candidates
/// refined (about the same precision at a sixteenth of the pass's cost, one
/// pass per sequence and attempt in the data builder).
const CONTINUITY_TEACHER: ContinuityConfig =
    ContinuityConfig { angles: 64, step_sd: 0.15, jump: 0.1, floor: 0.02, refine: 8 };

/// The continuity teacher's points for an attempt, one per step, from each
/// step's circles of the attempts before, the attempt's goal image and the
/// task's dynamics; empty when a step has no circle.
pub(crate) fn continuity_path(
    circles: &[Vec<Circle>],
    goal: &GoalImage,
    dynamics: &Dynamics,
) -> Vec<[f64; 2]> {
    let views: Vec<&[Circle]> = circles.iter().map(Vec::as_slice).collect();
    CONTINUITY_TEACHER.best_path(&views, goal, &Map::of_dynamics(dynamics))
}

/// The attempts a probing teacher plays: the second and the third (0-based 1 and 2).
pub const PROBE_EPISODES: std::ops::RangeInclusive<usize> = 1..=2;

/// The teacher's point at one step, given the circles (executed point and
/// distance) of the earlier attempts at that step; `None` past the probes
/// (one circle or none, or three and more: the model plays there).
pub fn probe_point(earlier: &[([f32; 2], f32)], step: f32) -> Option<[f32; 2]> {
    let circle =
        |&(c, r): &([f32; 2], f32)| Circle { centre: [c[0] as f64, c[1] as f64], radius: r as f64 };
    match earlier {
        [(c, _)] => Some([c[0] + step, c[1]]),
        [a, b] => {
            let p = intersections(&circle(a), &circle(b))[0];
            Some([p[0] as f32, p[1] as f32])
        }
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dist(a: [f32; 2], b: [f32; 2]) -> f32 {
        ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
    }

    #[test]
    fn the_second_probe_lands_on_the_point_or_its_mirror_and_three_circles_fix_it() {
        let step = 0.1;
        // An expert point and a first guess around it, in every direction.
        for k in 0..16 {
            let angle = k as f32 * std::f32::consts::TAU / 16.0 + 0.1;
            let star = [0.4, 0.6];
            let guess = [star[0] + 0.2 * angle.cos(), star[1] + 0.2 * angle.sin()];
            let first = probe_point(&[(guess, dist(guess, star))], step).unwrap();
            assert_eq!(first, [guess[0] + step, guess[1]]);
            let circles = [(guess, dist(guess, star)), (first, dist(first, star))];
            let second = probe_point(&circles, step).unwrap();
            // On both circles: the expert's point or its mirror in the centres' line.
            let mirror = [star[0], 2.0 * guess[1] - star[1]];
            let off = dist(second, star).min(dist(second, mirror));
            assert!(off < 1e-4, "angle {angle}: {second:?} against {star:?} / {mirror:?}");
            // Below the line (y down) is the one chosen.
            assert!(second[1] >= guess[1] - 1e-5, "{second:?} {guess:?}");
            // Off the line of the first two, so three circles fix the point.
            assert!((second[1] - guess[1]).abs() > 1e-3 || dist(second, star) < 1e-4);
        }
        assert_eq!(probe_point(&[], step), None);
        let three = [([0.0, 0.0], 1.0); 3];
        assert_eq!(probe_point(&three, step), None);
    }
}
