//! The MAML baseline's view of a step (DESIGN section 4): besides the goal
//! image, the last five actions and the time, read from the step tokens.
//!
//! For step `t` (1-based) the features are `[a_{t-1}, a_{t-2}, .., a_{t-5},
//! (t - 1) / H]`, each action as `[x, y, lift]`, zeros before the episode start.
//! The trainer builds its meta-training batches and the runtime its closed-loop
//! inputs with the same function, so the two cannot drift apart.

use crate::world::stroke_env::{ACTION_DIM, OBS_DIM};

/// Actions of history the MAML policy sees.
pub const HISTORY_ACTIONS: usize = 5;
/// Floats of history per step: five actions and the time.
pub const HISTORY_DIM: usize = HISTORY_ACTIONS * ACTION_DIM + 1;
/// The names of the history features, in order (recorded in model metadata).
pub fn history_layout() -> Vec<String> {
    let mut names = Vec::with_capacity(HISTORY_DIM);
    for k in 1..=HISTORY_ACTIONS {
        for c in ["x", "y", "lift"] {
            names.push(format!("action_t-{k}_{c}"));
        }
    }
    names.push("time".into());
    names
}

/// The history features of step `t` (0-based) of an episode whose step tokens
/// `o_1, o_2, ..` are `tokens` (flat, [`OBS_DIM`] floats each, in
/// [`crate::world::stroke_env::OBS_LAYOUT`] order; at least `t + 1` of them). Token `o_j` holds
/// `a_{j-1}`, so the history of step `t` is the previous actions of tokens
/// `t, t - 1, .., t - 4`.
pub fn history_at(tokens: &[f32], t: usize) -> [f32; HISTORY_DIM] {
    let mut out = [0f32; HISTORY_DIM];
    for k in 0..HISTORY_ACTIONS {
        let Some(j) = t.checked_sub(k) else { break };
        let tok = &tokens[j * OBS_DIM..j * OBS_DIM + ACTION_DIM];
        out[k * ACTION_DIM..(k + 1) * ACTION_DIM].copy_from_slice(tok);
    }
    out[HISTORY_DIM - 1] = tokens[t * OBS_DIM + OBS_DIM - 1];
    out
}

/// The history rows `(H, HISTORY_DIM)` of a whole episode of `h` step tokens
/// (flat, at least `h` tokens; an END token after them is ignored), appended to `out`.
pub fn episode_history(tokens: &[f32], h: usize, out: &mut Vec<f32>) {
    out.reserve(h * HISTORY_DIM);
    for t in 0..h {
        out.extend_from_slice(&history_at(tokens, t));
    }
}

/// The actions an episode executed, `(H, ACTION_DIM)`, read back from its step
/// tokens `o_2..o_H` and its END token (`h + 1` tokens, flat): what a learner
/// that only sees the demonstration can imitate.
pub fn executed_actions(tokens: &[f32], h: usize, out: &mut Vec<f32>) {
    for j in 1..=h {
        out.extend_from_slice(&tokens[j * OBS_DIM..j * OBS_DIM + ACTION_DIM]);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tokens(h: usize) -> Vec<f32> {
        // token j holds a_{j} = (j, 10 j, 0) as its previous action (a_0 = 0), time j / h
        (0..=h)
            .flat_map(|j| [j as f32, 10.0 * j as f32, 0.0, 0.5, 0.5, -0.1, j as f32 / h as f32])
            .collect()
    }

    #[test]
    fn the_first_step_sees_only_zeros_and_time_zero() {
        let f = history_at(&tokens(50), 0);
        assert!(f.iter().all(|&v| v == 0.0), "{f:?}");
    }

    #[test]
    fn history_lists_the_last_five_actions_newest_first() {
        let f = history_at(&tokens(50), 7);
        let xs: Vec<f32> = (0..HISTORY_ACTIONS).map(|k| f[k * ACTION_DIM]).collect();
        assert_eq!(xs, vec![7.0, 6.0, 5.0, 4.0, 3.0]);
        assert_eq!(f[1], 70.0);
        assert!((f[HISTORY_DIM - 1] - 7.0 / 50.0).abs() < 1e-7);
        let early = history_at(&tokens(50), 2);
        assert_eq!(
            &early[2 * ACTION_DIM..HISTORY_DIM - 1],
            &[0.0; HISTORY_DIM - 2 * ACTION_DIM - 1][..],
            "{early:?}"
        );
        assert_eq!(history_layout().len(), HISTORY_DIM);
    }

    #[test]
    fn executed_actions_come_from_the_next_tokens() {
        let mut a = Vec::new();
        executed_actions(&tokens(4), 4, &mut a);
        assert_eq!(a.len(), 4 * ACTION_DIM);
        assert_eq!(a[0], 1.0);
        assert_eq!(a[3 * ACTION_DIM], 4.0);
        let mut rows = Vec::new();
        episode_history(&tokens(4), 4, &mut rows);
        assert_eq!(rows.len(), 4 * HISTORY_DIM);
    }
}
