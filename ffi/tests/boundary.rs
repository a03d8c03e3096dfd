//! Every failure comes back as a code with a message, never a panic or a
//! crash: null pointers, damaged and unsealed models, bad demos, goal images
//! of the wrong size, non-finite observations.

use std::ffi::{CStr, CString};
use std::ptr::{null, null_mut};

use icrl::demo_handle::*;
use icrl::policy_handle::*;
use icrl::session_handle::*;
use icrl::status::*;

const MODEL: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../models/tiny-synthetic/model.onnx");
const DEMO: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../examples/demo.json");

fn last_error() -> String {
    unsafe { CStr::from_ptr(icrl_last_error()) }.to_str().unwrap().to_string()
}

fn load(bytes: &[u8], require_seal: i32) -> (i32, *mut Policy) {
    let mut p = null_mut();
    let code = unsafe { icrl_policy_from_bytes(bytes.as_ptr(), bytes.len(), require_seal, &mut p) };
    (code, p)
}

#[test]
fn null_pointers_are_argument_errors() {
    unsafe {
        let mut p = null_mut();
        assert_eq!(icrl_policy_load(null(), 0, &mut p), ICRL_ERR_ARGUMENT);
        assert!(last_error().contains("path is null"), "{}", last_error());
        assert!(p.is_null());
        let path = CString::new(MODEL).unwrap();
        assert_eq!(icrl_policy_load(path.as_ptr(), 0, null_mut()), ICRL_ERR_ARGUMENT);
        let mut s = null_mut();
        assert_eq!(icrl_session_new(null(), &mut s), ICRL_ERR_ARGUMENT);
        assert_eq!(icrl_session_act(null_mut(), null(), null_mut()), ICRL_ERR_ARGUMENT);
        let mut out = null_mut();
        assert_eq!(icrl_run_demo(null(), null(), &mut out), ICRL_ERR_ARGUMENT);
        assert_eq!(icrl_policy_horizon(null()), 0);
        // Freeing null is a no-op.
        icrl_policy_free(null_mut());
        icrl_session_free(null_mut());
        icrl_demo_free(null_mut());
        icrl_string_free(null_mut());
    }
}

#[test]
fn damaged_and_unsealed_models_are_refused_with_a_message() {
    let bytes = std::fs::read(MODEL).unwrap();
    let (code, p) = load(&bytes, 1);
    assert_eq!(code, ICRL_OK, "{}", last_error());
    assert_eq!(last_error(), "");
    unsafe { icrl_policy_free(p) };

    let mut damaged = bytes.clone();
    let i = damaged.len() / 2;
    damaged[i] ^= 0x40;
    let (code, p) = load(&damaged, 0);
    assert_eq!(code, ICRL_ERR_MODEL);
    assert!(p.is_null());
    assert!(last_error().contains("refused"), "{}", last_error());

    let (code, _) = load(b"not a model at all", 0);
    assert_eq!(code, ICRL_ERR_MODEL, "{}", last_error());

    let path = CString::new("/nonexistent/model.onnx").unwrap();
    let mut p = null_mut();
    assert_eq!(unsafe { icrl_policy_load(path.as_ptr(), 0, &mut p) }, ICRL_ERR_IO);
    assert!(last_error().contains("/nonexistent/model.onnx"), "{}", last_error());
}

#[test]
fn an_unsealed_model_is_refused_where_the_seal_is_required() {
    let bytes = std::fs::read(MODEL).unwrap();
    let unsealed =
        icrl_model_file::integrity::unsealed_body(&bytes).expect("the shipped model is sealed");
    let (code, p) = load(unsealed, 1);
    assert_eq!(code, ICRL_ERR_MODEL);
    assert!(p.is_null());
    assert!(last_error().contains("no integrity seal"), "{}", last_error());
}

#[test]
fn bad_inputs_are_input_errors_and_the_session_survives_them() {
    let (code, policy) = load(&std::fs::read(MODEL).unwrap(), 1);
    assert_eq!(code, ICRL_OK);
    unsafe {
        let bad = CString::new(r#"{"format": "icrl-demo", "version": 2}"#).unwrap();
        let mut out = null_mut();
        assert_eq!(icrl_run_demo(policy, bad.as_ptr(), &mut out), ICRL_ERR_INPUT);
        assert!(out.is_null());
        assert!(!last_error().is_empty());
        let mut demo = null_mut();
        assert_eq!(icrl_demo_parse(bad.as_ptr(), &mut demo), ICRL_ERR_INPUT);

        let mut s = null_mut();
        assert_eq!(icrl_session_new(policy, &mut s), ICRL_OK);
        icrl_policy_free(policy); // the session shares it
        let side = 32;
        let goal = vec![0.0f32; side * side];
        // An action asked before an episode began is the caller's error.
        let (zero, mut action) = ([0.0f32; 7], [0.0f32; 3]);
        assert_eq!(icrl_session_act(s, zero.as_ptr(), action.as_mut_ptr()), ICRL_ERR_INPUT);
        assert!(last_error().contains("begin_episode"), "{}", last_error());
        // A step count whose float count overflows: an argument error, no panic.
        let code = icrl_session_observe_episode(
            s,
            goal.as_ptr(),
            goal.len(),
            zero.as_ptr(),
            usize::MAX / 7 + 1,
            zero.as_ptr(),
        );
        assert_eq!(code, ICRL_ERR_ARGUMENT, "{}", last_error());
        assert!(last_error().contains("overflow"), "{}", last_error());
        assert_eq!(icrl_session_begin_episode(s, goal.as_ptr(), 10), ICRL_ERR_INPUT);
        assert!(last_error().contains("pixels"), "{}", last_error());
        let mut over = goal.clone();
        over[3] = 2.0;
        assert_eq!(icrl_session_begin_episode(s, over.as_ptr(), over.len()), ICRL_ERR_INPUT);
        assert_eq!(icrl_session_begin_episode(s, goal.as_ptr(), goal.len()), ICRL_OK);
        let nan = [f32::NAN, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
        assert_eq!(icrl_session_act(s, nan.as_ptr(), action.as_mut_ptr()), ICRL_ERR_INPUT);
        assert!(last_error().contains("finite"), "{}", last_error());
        assert_eq!(icrl_session_act(s, zero.as_ptr(), action.as_mut_ptr()), ICRL_OK);
        assert!(action.iter().all(|v| v.is_finite()), "{action:?}");
        assert!(icrl_session_context_len(s) > 0);
        // Writing past the block size: the caller's input, not a runtime failure.
        let mut code = ICRL_OK;
        for _ in 0..200 {
            code = icrl_session_act(s, zero.as_ptr(), action.as_mut_ptr());
            if code != ICRL_OK {
                break;
            }
        }
        assert_eq!(code, ICRL_ERR_INPUT, "{}", last_error());
        assert!(last_error().contains("block_size"), "{}", last_error());
        icrl_session_free(s);
    }
}

#[test]
fn the_query_world_ends_at_its_horizon() {
    let json = CString::new(std::fs::read_to_string(DEMO).unwrap()).unwrap();
    unsafe {
        let mut demo = null_mut();
        assert_eq!(icrl_demo_parse(json.as_ptr(), &mut demo), ICRL_OK, "{}", last_error());
        let h = icrl_demo_horizon(demo);
        let mut obs = [0.0f32; 7];
        let a = [0.5f32, 0.5, 0.0];
        for _ in 0..h {
            assert_eq!(icrl_demo_query_step(demo, a.as_ptr(), obs.as_mut_ptr()), ICRL_OK);
        }
        assert_eq!(obs[6], 1.0, "the END token's time");
        assert_eq!(icrl_demo_query_step(demo, a.as_ptr(), obs.as_mut_ptr()), ICRL_ERR_INPUT);
        assert_eq!(icrl_demo_query_reset(demo), ICRL_OK);
        assert_eq!(icrl_demo_query_step(demo, a.as_ptr(), obs.as_mut_ptr()), ICRL_OK);
        // Finite but so far out that its distance overflows: refused, not a reward of -inf.
        let far = [1e30f32, 1e30, 0.0];
        assert_eq!(icrl_demo_query_step(demo, far.as_ptr(), obs.as_mut_ptr()), ICRL_ERR_INPUT);
        assert!(obs.iter().all(|v| v.is_finite()), "{obs:?}");
        let mut small = [0.0f32; 4];
        let mut steps = vec![0.0f32; h * 7];
        let mut end = [0.0f32; 7];
        let code = icrl_demo_demonstration(
            demo,
            small.as_mut_ptr(),
            small.len(),
            steps.as_mut_ptr(),
            steps.len(),
            end.as_mut_ptr(),
        );
        assert_eq!(code, ICRL_ERR_ARGUMENT);
        assert!(last_error().contains("goal_out"), "{}", last_error());
        icrl_demo_free(demo);
    }
}
