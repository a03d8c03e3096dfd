/*
 * icrl.h: the ICRL runtime from C and C++ (libicrl.so / libicrl.a, built by
 * `cargo build -p icrl-ffi`; the crate is ffi/).
 *
 * Every function that can fail returns a status code: ICRL_OK (0) or one of
 * the ICRL_ERR_* codes below, with a message for icrl_last_error(). No panic
 * crosses the boundary. Handles are freed by their _free functions (null is
 * ignored); strings the library returns by icrl_string_free. A handle is used
 * by one thread at a time; distinct handles may be used from distinct threads.
 *
 * Kept in step with ffi/src by ffi/tests/header.rs.
 */
#ifndef ICRL_H
#define ICRL_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

/* Status codes. */
#define ICRL_OK 0
/* A null pointer, a wrong length or a string that is not UTF-8. */
#define ICRL_ERR_ARGUMENT 1
/* A file that cannot be read. */
#define ICRL_ERR_IO 2
/* A model refused: damaged, unsealed where the seal is required, foreign. */
#define ICRL_ERR_MODEL 3
/* Bad input: a demo that does not validate, a non-finite observation, a goal
 * image of the wrong size, a demo whose horizon is not the model's. */
#define ICRL_ERR_INPUT 4
/* Inference failed inside tract. */
#define ICRL_ERR_RUNTIME 5
/* An internal panic, caught before it could cross the boundary (a bug). */
#define ICRL_ERR_PANIC 6

/* Floats of an observation: previous action x, y, lift, previous pen x, y,
 * previous reward, (t - 1) / H (all zeros at the first step). */
#define ICRL_OBS_DIM 7
/* Floats of an action: x, y, lift (the pen lifts where lift >= 0.5). */
#define ICRL_ACTION_DIM 3

typedef struct icrl_policy icrl_policy;
typedef struct icrl_session icrl_session;
typedef struct icrl_demo icrl_demo;

/* The message of this thread's last failure ("" after a success). Valid until
 * the thread's next call into the library; never null. */
const char *icrl_last_error(void);

/* Policies. With require_seal non-zero an unsealed file is refused (as with
 * ICRL_REQUIRE_SEAL=1 in the environment); a damaged sealed file always is. */
int icrl_policy_load(const char *path, int32_t require_seal, icrl_policy **out);
int icrl_policy_from_bytes(const uint8_t *bytes, size_t len, int32_t require_seal,
                           icrl_policy **out);
/* The shipped default model (models/tiny-synthetic), built in. */
int icrl_policy_default(icrl_policy **out);
/* Horizon H and goal-image side S; 0 for a null policy. */
size_t icrl_policy_horizon(const icrl_policy *policy);
size_t icrl_policy_image_size(const icrl_policy *policy);
/* Sessions share the policy: freeing it leaves them working. */
void icrl_policy_free(icrl_policy *policy);

/* One-shot ICRL on a demo file's text (docs/demo-format.md), as `icrl-run
 * --demo` runs it; *result_json receives the same JSON. Free it with
 * icrl_string_free. */
int icrl_run_demo(const icrl_policy *policy, const char *demo_json, char **result_json);
void icrl_string_free(char *s);

/* A stepwise session: the caller's loop hands over goal images (S * S floats
 * in [0, 1], row-major) and observations, and reads back actions. */
int icrl_session_new(const icrl_policy *policy, icrl_session **out);
void icrl_session_free(icrl_session *session);
/* Empties the context: the next episode is zero-shot. */
int icrl_session_reset(icrl_session *session);
/* A demonstrated episode into the context: goal, n_steps * 7 step floats
 * (o_1..o_H) and the END token (7 floats); an n_steps whose float count
 * overflows size_t is ICRL_ERR_ARGUMENT. */
int icrl_session_observe_episode(icrl_session *session, const float *goal_pixels,
                                 size_t goal_len, const float *steps, size_t n_steps,
                                 const float *end);
int icrl_session_begin_episode(icrl_session *session, const float *goal_pixels,
                               size_t goal_len);
/* obs: ICRL_OBS_DIM floats in; action_out: ICRL_ACTION_DIM floats out.
 * Between icrl_session_begin_episode and icrl_session_end_episode only, and
 * within the model's block size: else ICRL_ERR_INPUT. */
int icrl_session_act(icrl_session *session, const float *obs, float *action_out);
/* The END token (the last action, pen and reward, time 1) closes the episode. */
int icrl_session_end_episode(icrl_session *session, const float *end);
size_t icrl_session_context_len(const icrl_session *session);

/* Demo files: the demonstration as a session reads it, the query as a world
 * (its hidden dynamics move the pen, as `icrl-run --demo` executes them). */
int icrl_demo_parse(const char *json, icrl_demo **out);
void icrl_demo_free(icrl_demo *demo);
size_t icrl_demo_horizon(const icrl_demo *demo);
size_t icrl_demo_image_size(const icrl_demo *demo);
/* goal_len = S * S, steps_len = H * 7, end_out: 7 floats. */
int icrl_demo_demonstration(const icrl_demo *demo, float *goal_out, size_t goal_len,
                            float *steps_out, size_t steps_len, float *end_out);
int icrl_demo_query_goal(const icrl_demo *demo, float *goal_out, size_t goal_len);
int icrl_demo_query_reset(icrl_demo *demo);
/* action: 3 floats in; obs_out: the next observation, 7 floats out. An
 * action that is not finite, or so far out that its pen position or reward
 * is not, is ICRL_ERR_INPUT and the world does not move. */
int icrl_demo_query_step(icrl_demo *demo, const float *action, float *obs_out);

#ifdef __cplusplus
}
#endif

#endif /* ICRL_H */
