//! The fused kernels (crate `icrl-kernels`) against the plain candle ops, on
//! the networks the trainer builds: the encoder's one-op convolution stack
//! against candle's conv2d layers, and the one-op decoder blocks against the
//! per-op blocks, forward and the gradient of every parameter within 1e-4,
//! with every weight random (the residual branches too, which start at zero).

use candle_core::{Device, Tensor, Var};
use icrl_kernels::testing::{randn, rel, reseed};
use icrl_kernels::trunk::{Channels, Plan};
use icrl_trainer::config::{EncoderConfig, GptConfig};
use icrl_trainer::encoder::ImageEncoder;
use icrl_trainer::model::IcrlModel;
use icrl_trainer::params::Params;
use proptest::prelude::*;

fn channels(cfg: &EncoderConfig) -> Channels {
    Channels {
        stem: cfg.stem_channels,
        stages: cfg
            .stage_channels
            .iter()
            .copied()
            .zip(cfg.blocks_per_stage.iter().copied())
            .collect(),
        coords: cfg.coord_channels,
    }
}

/// The one-op stack and candle's layer-by-layer conv2d compute the same encoder.
fn fused_matches_composite(cfg: &EncoderConfig, n: usize, s: usize, seed: u64) {
    let params = Params::new(seed);
    let enc = ImageEncoder::new(cfg, s, 8, params.var_builder(&Device::Cpu)).unwrap();
    for (_, v) in params.named() {
        v.set(&randn(0.0, 0.3, v.shape())).unwrap();
    }
    let images = randn(0.5, 0.3, (n, 1, s, s));
    let (yf, yc) = (enc.forward_fused(&images).unwrap(), enc.forward_composite(&images).unwrap());
    assert!(rel(&yf, &yc) < 1e-4, "forward differs by {}", rel(&yf, &yc));
    let up = randn(0.0, 1.0, yc.shape());
    let gf = (yf * &up).unwrap().sum_all().unwrap().backward().unwrap();
    let gc = (yc * &up).unwrap().sum_all().unwrap().backward().unwrap();
    for (name, v) in params.named() {
        let (a, b) = (
            gf.get(v.as_tensor()).expect("fused gradient"),
            gc.get(v.as_tensor()).expect("composite gradient"),
        );
        assert!(rel(a, b) < 1e-4, "gradient of {name} differs by {}", rel(a, b));
    }
    let plan = Plan::new(&channels(cfg), n, s).unwrap();
    let packed: usize = params
        .named()
        .iter()
        .filter(|(k, _)| !k.starts_with("proj"))
        .map(|(_, v)| v.elem_count())
        .sum();
    assert_eq!(plan.param_count(), packed);
}

/// The one-op blocks (the teacher-forced pass) and the per-op blocks (the
/// cached pass) compute the same decoder: output, input gradient and every
/// decoder parameter's gradient (all parameters random, layer norms too).
fn one_op_matches_per_op(cfg: &GptConfig, b: usize, t: usize, seed: u64) {
    let params = Params::new(seed);
    let model =
        IcrlModel::new(cfg, &EncoderConfig::tiny(), 8, params.var_builder(&Device::Cpu)).unwrap();
    for (_, v) in params.named() {
        v.set(&randn(0.0, 0.2, v.shape())).unwrap();
    }
    let x = Var::from_tensor(&randn(0.0, 1.0, (b, t, cfg.n_embd))).unwrap();
    let fused: Tensor = model.decode_sequence(&x, true).unwrap();
    let per_op: Tensor = model.decode_head(&x, None, true).unwrap().0;
    assert!(rel(&fused, &per_op) < 1e-4, "forward differs by {}", rel(&fused, &per_op));
    let up = randn(0.0, 1.0, per_op.shape());
    let gf = (fused * &up).unwrap().sum_all().unwrap().backward().unwrap();
    let gp = (per_op * &up).unwrap().sum_all().unwrap().backward().unwrap();
    let mut checked = 0;
    for (name, v) in params.named().into_iter().chain([("x".to_string(), x)]) {
        if let (Some(a), Some(b)) = (gf.get(v.as_tensor()), gp.get(v.as_tensor())) {
            assert!(rel(a, b) < 1e-4, "gradient of {name} differs by {}", rel(a, b));
            checked += 1;
        }
    }
    // x, 12 per block, wpe, ln_f and head (weight, bias).
    assert_eq!(checked, 1 + 12 * cfg.n_layer + 5, "a gradient is missing on one side");
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]

    #[test]
    fn the_fused_stack_matches_candle_conv2d(
        n in 1usize..4, s in 3usize..12, stem in 1usize..5, c1 in 1usize..5, c2 in 1usize..5,
        b1 in 0usize..3, b2 in 0usize..2, coords: bool, seed in 0u64..1000,
    ) {
        reseed(seed);
        let cfg = EncoderConfig { stem_channels: stem, stage_channels: vec![c1, c2], blocks_per_stage: vec![b1, b2], coord_channels: coords, spatial_tokens: false };
        fused_matches_composite(&cfg, n, s, seed);
    }

    #[test]
    fn the_one_op_block_matches_the_per_op_block(
        b in 1usize..4, t in 1usize..70, heads in 1usize..4, hd in 2usize..9, layers in 1usize..3, seed in 0u64..1000,
    ) {
        reseed(seed);
        // Widths of at least 4: a layer norm over 1 or 2 features has an
        // input gradient of zero up to rounding, which no relative check can compare.
        prop_assume!(heads * hd >= 4);
        let cfg = GptConfig { n_layer: layers, n_head: heads, n_embd: heads * hd, block_size: 72, ..GptConfig::tiny() };
        one_op_matches_per_op(&cfg, b, t, seed);
    }
}

#[test]
fn the_tiny_preset_encoder_matches() {
    reseed(7);
    fused_matches_composite(&EncoderConfig::tiny(), 3, 32, 7);
}

#[test]
fn the_tiny_preset_decoder_matches() {
    reseed(3);
    one_op_matches_per_op(&GptConfig::tiny(), 2, 104, 3);
}
