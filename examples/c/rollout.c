/*
 * rollout.c: the ICRL runtime from C. Loads a sealed policy, then writes the
 * query of a demo file twice:
 *   1. whole: icrl_run_demo, JSON in and JSON out (as `icrl-run --demo`);
 *   2. step by step: the demonstration into a session's context, then this
 *      program's own loop, which hands the policy each observation and
 *      executes its action in the demo's query world.
 * Prints one line per step and rollout, "whole|step t x y lift", and the
 * one-shot distance of the stepwise rollout when the demo knows its target.
 *
 * Build (after `cargo build -p icrl-ffi`):
 *   cc examples/c/rollout.c -Iffi/include target/debug/libicrl.a -lm -lpthread -ldl -o rollout
 * Run:
 *   ./rollout models/tiny-synthetic/model.onnx examples/demo.json
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "icrl.h"

static int fail(const char *what) {
    fprintf(stderr, "rollout: %s: %s\n", what, icrl_last_error());
    return 1;
}

static char *read_text(const char *path) {
    FILE *f = fopen(path, "rb");
    if (!f) return NULL;
    fseek(f, 0, SEEK_END);
    long n = ftell(f);
    fseek(f, 0, SEEK_SET);
    char *text = malloc((size_t)n + 1);
    if (text && fread(text, 1, (size_t)n, f) != (size_t)n) {
        free(text);
        text = NULL;
    }
    if (text) text[n] = '\0';
    fclose(f);
    return text;
}

/* Prints the actions of the whole rollout's JSON: the "actions" list of
 * [x, y, lift] triples. */
static void print_whole(const char *json) {
    const char *p = strstr(json, "\"actions\"");
    if (!p) return;
    p = strchr(p, '[') + 1;
    for (int t = 0;; t++) {
        float x, y, lift;
        p = strchr(p, '[');
        if (!p || sscanf(p, "[ %f , %f , %f ]", &x, &y, &lift) != 3) break;
        printf("whole %d %.9g %.9g %.9g\n", t, x, y, lift);
        p = strchr(p, ']') + 1;
        while (*p == ' ' || *p == '\n' || *p == ',') p++;
        if (*p == ']') break;
    }
}

int main(int argc, char **argv) {
    if (argc != 3) {
        fprintf(stderr, "usage: %s MODEL.onnx DEMO.json\n", argv[0]);
        return 2;
    }
    char *demo_json = read_text(argv[2]);
    if (!demo_json) {
        fprintf(stderr, "rollout: cannot read %s\n", argv[2]);
        return 2;
    }
    icrl_policy *policy = NULL;
    if (icrl_policy_load(argv[1], 1, &policy) != ICRL_OK) return fail("loading the model");

    /* 1. Whole: JSON in, JSON out. */
    char *result = NULL;
    if (icrl_run_demo(policy, demo_json, &result) != ICRL_OK) return fail("icrl_run_demo");
    print_whole(result);
    icrl_string_free(result);

    /* 2. Step by step, in this program's loop. */
    icrl_demo *demo = NULL;
    if (icrl_demo_parse(demo_json, &demo) != ICRL_OK) return fail("parsing the demo");
    size_t h = icrl_demo_horizon(demo), s = icrl_demo_image_size(demo);
    float *goal = malloc(s * s * sizeof(float));
    float *steps = malloc(h * ICRL_OBS_DIM * sizeof(float));
    float end[ICRL_OBS_DIM];
    if (icrl_demo_demonstration(demo, goal, s * s, steps, h * ICRL_OBS_DIM, end) != ICRL_OK)
        return fail("reading the demonstration");

    icrl_session *session = NULL;
    if (icrl_session_new(policy, &session) != ICRL_OK) return fail("icrl_session_new");
    if (icrl_session_observe_episode(session, goal, s * s, steps, h, end) != ICRL_OK)
        return fail("observing the demonstration");
    if (icrl_demo_query_goal(demo, goal, s * s) != ICRL_OK) return fail("the query goal");
    if (icrl_session_begin_episode(session, goal, s * s) != ICRL_OK) return fail("begin");

    float obs[ICRL_OBS_DIM] = {0};
    float action[ICRL_ACTION_DIM];
    double distance = 0.0;
    for (size_t t = 0; t < h; t++) {
        if (icrl_session_act(session, obs, action) != ICRL_OK) return fail("icrl_session_act");
        printf("step %zu %.9g %.9g %.9g\n", t, action[0], action[1], action[2]);
        if (icrl_demo_query_step(demo, action, obs) != ICRL_OK) return fail("the query step");
        distance -= obs[5];
    }
    if (icrl_session_end_episode(session, obs) != ICRL_OK) return fail("end");
    printf("distance %.6f after %zu context tokens\n", distance / (double)h,
           icrl_session_context_len(session));

    icrl_session_free(session);
    icrl_demo_free(demo);
    icrl_policy_free(policy);
    free(goal);
    free(steps);
    free(demo_json);
    return 0;
}
