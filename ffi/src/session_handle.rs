//! A stepwise session: the caller's own loop hands the policy goal images and
//! observations, and reads back actions. The context (demonstrations, earlier
//! episodes) grows until the session is reset.

use icrl_env::{Action, GoalImage, Observation, Policy as _, ACTION_DIM, OBS_DIM};
use icrl_runtime::Session as RuntimeSession;

use crate::args::{give, handle, handle_mut, slice, slice_mut};
use crate::policy_handle::Policy;
use crate::status::{guard, Failure, ICRL_ERR_INPUT};

/// A session of one policy (`icrl_session` in C): one rollout's context.
pub struct Session {
    inner: RuntimeSession<'static>,
    image_size: usize,
}

fn input(message: String) -> Failure {
    Failure(ICRL_ERR_INPUT, message)
}

fn goal(session: &Session, pixels: &[f32]) -> Result<GoalImage, Failure> {
    let s = session.image_size;
    if pixels.len() != s * s {
        return Err(input(format!(
            "the goal image has {} pixels, the model's is {s} x {s} = {}",
            pixels.len(),
            s * s
        )));
    }
    if let Some(v) = pixels.iter().find(|v| !(0.0..=1.0).contains(*v)) {
        return Err(input(format!("goal pixels must lie in [0, 1], got {v}")));
    }
    Ok(GoalImage { size: s, pixels: pixels.to_vec() })
}

fn observation(features: &[f32]) -> Result<Observation, Failure> {
    if let Some(v) = features.iter().find(|v| !v.is_finite()) {
        return Err(input(format!("observations must be finite, got {v}")));
    }
    let mut f = [0.0; OBS_DIM];
    f.copy_from_slice(features);
    Ok(Observation::from_features(f))
}

/// A new session of `policy`, with an empty context. It shares the policy,
/// which may be freed before it.
///
/// # Safety
/// `policy` is a live policy; `out` is writable.
#[no_mangle]
pub unsafe extern "C" fn icrl_session_new(policy: *const Policy, out: *mut *mut Session) -> i32 {
    guard(|| {
        let policy = handle(policy, "policy")?;
        let inner = icrl_runtime::IcrlPolicy::shared_session(&policy.0);
        give(out, Session { inner, image_size: policy.0.info().image_size })
    })
}

/// Frees a session (null is ignored).
///
/// # Safety
/// `session` is null or a live session, not used again.
#[no_mangle]
pub unsafe extern "C" fn icrl_session_free(session: *mut Session) {
    if !session.is_null() {
        drop(Box::from_raw(session));
    }
}

/// Empties the context: the next episode is zero-shot.
///
/// # Safety
/// `session` is a live session.
#[no_mangle]
pub unsafe extern "C" fn icrl_session_reset(session: *mut Session) -> i32 {
    guard(|| Ok(handle_mut(session, "session")?.inner.reset()?))
}

/// Reads a demonstrated episode into the context in one pass: its goal image
/// (`goal_len` = S * S pixels in [0, 1], row-major), its `n_steps` step
/// observations `o_1..o_H` (`n_steps * 7` floats) and its END token (7 floats).
///
/// # Safety
/// The pointers point to as many readable floats as their lengths say.
#[no_mangle]
pub unsafe extern "C" fn icrl_session_observe_episode(
    session: *mut Session,
    goal_pixels: *const f32,
    goal_len: usize,
    steps: *const f32,
    n_steps: usize,
    end: *const f32,
) -> i32 {
    guard(|| {
        let session = handle_mut(session, "session")?;
        let goal = goal(session, slice(goal_pixels, goal_len, "goal")?)?;
        let len = n_steps.checked_mul(OBS_DIM).ok_or_else(|| {
            Failure::argument(format!("n_steps = {n_steps}: {n_steps} x {OBS_DIM} floats overflow"))
        })?;
        let flat = slice(steps, len, "steps")?;
        let steps: Vec<Observation> =
            flat.chunks(OBS_DIM).map(observation).collect::<Result<_, _>>()?;
        let end = observation(slice(end, OBS_DIM, "end")?)?;
        Ok(session.inner.observe_episode(&goal, &steps, &end)?)
    })
}

/// Starts an episode the policy writes, on this goal image.
///
/// # Safety
/// `goal_pixels` points to `goal_len` readable floats.
#[no_mangle]
pub unsafe extern "C" fn icrl_session_begin_episode(
    session: *mut Session,
    goal_pixels: *const f32,
    goal_len: usize,
) -> i32 {
    guard(|| {
        let session = handle_mut(session, "session")?;
        let goal = goal(session, slice(goal_pixels, goal_len, "goal")?)?;
        Ok(session.inner.begin_episode(&goal)?)
    })
}

/// One step: reads the observation (7 floats: previous action x, y, lift,
/// previous pen x, y, previous reward, (t - 1) / H; all zeros at the first
/// step) and writes the action (x, y, lift: 3 floats).
///
/// # Safety
/// `obs` points to 7 readable floats, `action_out` to 3 writable ones.
#[no_mangle]
pub unsafe extern "C" fn icrl_session_act(
    session: *mut Session,
    obs: *const f32,
    action_out: *mut f32,
) -> i32 {
    guard(|| {
        let session = handle_mut(session, "session")?;
        let obs = observation(slice(obs, OBS_DIM, "obs")?)?;
        let out = slice_mut(action_out, ACTION_DIM, "action_out")?;
        let a: Action = session.inner.act(&obs)?;
        out.copy_from_slice(&a.to_array());
        Ok(())
    })
}

/// Ends the episode with its END token (7 floats: the last action, pen and
/// reward, and time 1), which joins the context.
///
/// # Safety
/// `end` points to 7 readable floats.
#[no_mangle]
pub unsafe extern "C" fn icrl_session_end_episode(session: *mut Session, end: *const f32) -> i32 {
    guard(|| {
        let session = handle_mut(session, "session")?;
        let end = observation(slice(end, OBS_DIM, "end")?)?;
        Ok(session.inner.end_episode(&end)?)
    })
}

/// Tokens in the session's context; 0 for a null session.
///
/// # Safety
/// `session` is null or a live session.
#[no_mangle]
pub unsafe extern "C" fn icrl_session_context_len(session: *const Session) -> usize {
    session.as_ref().map_or(0, |s| s.inner.context_len())
}
