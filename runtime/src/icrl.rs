//! An exported ICRL policy run by tract: the image encoder once per episode, the
//! decoder token by token with cached keys and values (O(context) per step),
//! and a one-pass prefill of demonstrated episodes. The decoder runs as the
//! runtime's own code ([`crate::native_decoder`]) where the file's decoder
//! is the exported GPT-2 one, held to tract's actions on a probe at load;
//! tract runs it otherwise, or when `ICRL_DECODER=tract`.

use std::path::Path;
use std::sync::Arc;

use icrl_env::{Action, GoalImage, Observation, ACTION_DIM, DYNAMICS_DIM, OBS_DIM};
use icrl_model_file::contract::{
    self, DYNAMICS, IMAGE, IMAGE_EMBEDDING, TOKEN_FEATURES, TOKEN_IMAGE_EMBEDDING, TOKEN_IS_IMAGE,
};
use tract_onnx::prelude::*;

use crate::error::{Error, Result};
use crate::info::ModelInfo;
use crate::native_decoder::{NativeCache, NativeDecoder};
use crate::seal_rule::SealRule;
use crate::tract_plan::{
    check_seal, input_names, parse_model, plan, read_file, read_proto, run, zeros, Plan,
};

/// A loaded policy: metadata plus two tract plans. Cheap to share; make a
/// [`Session`] per rollout.
pub struct IcrlPolicy {
    info: ModelInfo,
    /// The file's name, for errors.
    file: String,
    encoder: Plan,
    decoder: Plan,
    /// What each graph input is, in graph order (resolved once at load).
    slots: Vec<Slot>,
    dec_outputs: Vec<String>,
    /// The runtime's own decoder, where it gave tract's actions on the probe.
    native: Option<NativeDecoder>,
    /// Which decoder runs, and why (see [`IcrlPolicy::decoder_in_use`]).
    decoder_note: String,
}

/// The environment variable that picks the decoder: `tract` keeps tract's
/// plan for every token; unset or `auto`, the runtime's own decoder runs
/// wherever it agrees with tract at load.
pub const DECODER_VAR: &str = "ICRL_DECODER";

/// The largest difference from tract's actions the runtime's own decoder may
/// show on the load-time probe, relative to the action's size where it is
/// above 1.
pub const NATIVE_TOLERANCE: f32 = 1e-5;

/// One graph input of an ICRL file.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Slot {
    Image,
    /// The true dynamics (ceiling models only).
    Dynamics,
    TokenFeatures,
    TokenIsImage,
    TokenImageEmbedding,
    /// A cached key or value: its index in the decoder's outputs
    /// (`actions`, then `present.{i}.key`, `present.{i}.value` per layer).
    Past(usize),
}

impl IcrlPolicy {
    /// Loads and validates an exported policy file, under the seal rule of
    /// the environment ([`SealRule::from_env`]).
    pub fn load(path: impl AsRef<Path>) -> Result<IcrlPolicy> {
        IcrlPolicy::load_with(path, SealRule::from_env()?)
    }

    /// [`IcrlPolicy::load`] under an explicit seal rule.
    pub fn load_with(path: impl AsRef<Path>, rule: SealRule) -> Result<IcrlPolicy> {
        let (bytes, name) = read_file(path.as_ref())?;
        IcrlPolicy::from_bytes_with(&bytes, &name, rule)
    }

    /// Loads a policy from the bytes of an ONNX file; `name` labels errors.
    /// A sealed file must match its digest; an unsealed one loads with
    /// `info().digest == None` unless the environment requires the seal
    /// ([`SealRule::from_env`]).
    pub fn from_bytes(bytes: &[u8], name: &str) -> Result<IcrlPolicy> {
        IcrlPolicy::from_bytes_with(bytes, name, SealRule::from_env()?)
    }

    /// [`IcrlPolicy::from_bytes`] under an explicit seal rule.
    pub fn from_bytes_with(bytes: &[u8], name: &str, rule: SealRule) -> Result<IcrlPolicy> {
        let digest = check_seal(bytes, name, rule)?;
        let (proto, metadata) = read_proto(bytes, name)?;
        let info = ModelInfo::from_metadata(name, metadata)?.with_digest(digest);
        if info.kind != contract::ICRL_KIND {
            return Err(Error::Foreign {
                path: name.to_string(),
                reason: format!(
                    "a {} file, not an ICRL transformer: run it with `icrl-run maml`",
                    info.kind
                ),
            });
        }
        let inputs = input_names(&proto);
        let mut wanted: Vec<String> =
            [IMAGE, TOKEN_FEATURES, TOKEN_IS_IMAGE, TOKEN_IMAGE_EMBEDDING]
                .map(String::from)
                .to_vec();
        for i in 0..info.n_layer {
            wanted.push(contract::past_key(i));
            wanted.push(contract::past_value(i));
        }
        if let Some(missing) = wanted.iter().find(|w| !inputs.contains(w)) {
            return Err(Error::Foreign {
                path: name.to_string(),
                reason: format!("the graph has no input {missing:?}"),
            });
        }
        let slots = inputs
            .iter()
            .map(|n| {
                Ok(match n.as_str() {
                    IMAGE => Slot::Image,
                    DYNAMICS => Slot::Dynamics,
                    TOKEN_FEATURES => Slot::TokenFeatures,
                    TOKEN_IS_IMAGE => Slot::TokenIsImage,
                    TOKEN_IMAGE_EMBEDDING => Slot::TokenImageEmbedding,
                    other => match (0..info.n_layer).find_map(|i| {
                        if other == contract::past_key(i) {
                            Some(1 + 2 * i)
                        } else if other == contract::past_value(i) {
                            Some(2 + 2 * i)
                        } else {
                            None
                        }
                    }) {
                        Some(k) => Slot::Past(k),
                        None => {
                            return Err(Error::Foreign {
                                path: name.to_string(),
                                reason: format!("unexpected graph input {other:?}"),
                            })
                        }
                    },
                })
            })
            .collect::<Result<Vec<_>>>()?;
        if slots.contains(&Slot::Dynamics) != info.reads_dynamics() {
            let why = if info.reads_dynamics() {
                "its metadata says it reads the true dynamics, but the graph has no input \"dynamics\""
            } else {
                "the graph has an input \"dynamics\" that its metadata does not declare (dynamics_input)"
            };
            return Err(Error::Foreign { path: name.to_string(), reason: why.into() });
        }
        let mut dec_outputs = vec![contract::ACTIONS.to_string()];
        for i in 0..info.n_layer {
            dec_outputs.push(contract::present_key(i));
            dec_outputs.push(contract::present_value(i));
        }
        let contract_outputs: Vec<String> = std::iter::once(IMAGE_EMBEDDING.to_string())
            .chain(dec_outputs.iter().cloned())
            .collect();
        crate::graph_contract::check_graph(&proto, &contract_outputs, name)?;
        let model = parse_model(&proto, name)?;
        let (s, c, h, hd) = (info.image_size, info.n_embd, info.n_head, info.head_dim());

        // The encoder plan: image (1, 1, S, S) -> image_embedding; decoder inputs empty.
        let t0 = 0usize.to_dim();
        let encoder = plan(
            &model,
            &inputs,
            |n| match n {
                IMAGE => vec![1.into(), 1.into(), s.into(), s.into()],
                DYNAMICS => vec![1.into(), DYNAMICS_DIM.into()],
                TOKEN_FEATURES => vec![1.into(), t0.clone(), OBS_DIM.into()],
                TOKEN_IS_IMAGE => vec![1.into(), t0.clone(), 1.into()],
                TOKEN_IMAGE_EMBEDDING => vec![1.into(), t0.clone(), c.into()],
                _ => vec![1.into(), h.into(), 0.into(), hd.into()],
            },
            &[IMAGE_EMBEDDING.to_string()],
            name,
        )?;

        // The decoder plan: T new tokens after P cached ones, both symbolic.
        let tt = model.sym("T");
        let pp = model.sym("P");
        let decoder = plan(
            &model,
            &inputs,
            |n| match n {
                IMAGE => vec![0.into(), 1.into(), s.into(), s.into()],
                DYNAMICS => vec![0.into(), DYNAMICS_DIM.into()],
                TOKEN_FEATURES => vec![1.into(), tt.clone().into(), OBS_DIM.into()],
                TOKEN_IS_IMAGE => vec![1.into(), tt.clone().into(), 1.into()],
                TOKEN_IMAGE_EMBEDDING => vec![1.into(), tt.clone().into(), c.into()],
                _ => vec![1.into(), h.into(), pp.clone().into(), hd.into()],
            },
            &dec_outputs,
            name,
        )?;
        crate::graph_contract::check_plan(&encoder, info.block_size, "encoder", name)?;
        crate::graph_contract::check_plan(&decoder, info.block_size, "decoder", name)?;
        let mut policy = IcrlPolicy {
            info,
            file: name.to_string(),
            encoder,
            decoder,
            slots,
            dec_outputs,
            native: None,
            decoder_note: String::new(),
        };
        policy.decoder_note = policy.choose_decoder(&proto)?;
        Ok(policy)
    }

    /// Sets the runtime's own decoder where `ICRL_DECODER` allows it and it
    /// gives tract's actions on the probe; returns what runs and why.
    fn choose_decoder(&mut self, proto: &tract_onnx::pb::ModelProto) -> Result<String> {
        let wanted = std::env::var(DECODER_VAR).unwrap_or_default();
        match wanted.trim() {
            "tract" => return Ok(format!("tract ({DECODER_VAR}=tract)")),
            "" | "auto" => {}
            other => {
                return Err(Error::BadInput(format!(
                    "{DECODER_VAR}={other:?} is not one of auto, tract"
                )))
            }
        }
        let native = match NativeDecoder::from_proto(proto, &self.info) {
            Ok(n) => n,
            Err(why) => {
                return Ok(format!(
                    "tract (the runtime's own decoder does not read this file: {why})"
                ))
            }
        };
        self.native = Some(native);
        let gap = self.probe_gap()?;
        if gap <= NATIVE_TOLERANCE {
            let isa = crate::native_decoder::products_in_use();
            Ok(format!("native ({isa}; {gap:.1e} from tract's actions on the load-time probe)"))
        } else {
            self.native = None;
            Ok(format!(
                "tract (the runtime's own decoder is {gap:.1e} from tract's actions on the probe)"
            ))
        }
    }

    /// Which decoder this policy's sessions run: `native (...)`, the
    /// runtime's own, or `tract (why)`.
    pub fn decoder_in_use(&self) -> &str {
        &self.decoder_note
    }

    /// The largest difference between `native`'s actions and tract's on a
    /// probe context of the whole block size (image and step tokens of
    /// fixed pseudo-random values): read in one pass but its last three
    /// tokens (every position's action compared), then those three one at a
    /// time, and the first image tokens and two steps one at a time from an
    /// empty cache (the single-token graph at its first positions; few, as
    /// each is a whole call of tract's plan, slow in WebAssembly). Infinite
    /// where either gives a non-finite value.
    fn probe_gap(&self) -> Result<f32> {
        let c = self.info.n_embd;
        let n = self.info.block_size;
        let every = self.info.horizon + 1 + self.info.image_tokens;
        let mut seed = 0x9e37_79b9_u32;
        let mut next = move || {
            seed ^= seed << 13;
            seed ^= seed >> 17;
            seed ^= seed << 5;
            seed as f32 / u32::MAX as f32 * 2.0 - 1.0
        };
        let images: Vec<Vec<f32>> =
            (0..n).map(|_| (0..c).map(|_| 2.0 * next()).collect()).collect();
        let tokens: Vec<Token> = (0..n)
            .map(|i| {
                if i % every < self.info.image_tokens {
                    Token::Image(&images[i])
                } else {
                    let mut f = [0f32; OBS_DIM];
                    f.iter_mut().for_each(|v| *v = next());
                    Token::Step(f)
                }
            })
            .collect();
        let gap = |a: &[Action], b: &[Action]| -> f32 {
            a.iter().zip(b).flat_map(|(p, q)| [(p.x, q.x), (p.y, q.y), (p.lift, q.lift)]).fold(
                0f32,
                |m, (p, q)| {
                    let d = if p.is_finite() && q.is_finite() {
                        (p - q).abs() / q.abs().max(1.0)
                    } else {
                        f32::INFINITY
                    };
                    if d > m {
                        d
                    } else {
                        m
                    }
                },
            )
        };
        let split = n.saturating_sub(3).max(1);
        let mut worst = 0f32;
        let mut compare =
            |ours: &mut Session, theirs: &mut Session, part: &[Token]| -> Result<()> {
                worst = worst.max(gap(&ours.feed_cached(part)?, &theirs.feed_cached(part)?));
                Ok(())
            };
        let (mut ours, mut theirs) = (self.session(), self.session_on_tract());
        compare(&mut ours, &mut theirs, &tokens[..split])?;
        for one in tokens[split..].chunks(1) {
            compare(&mut ours, &mut theirs, one)?;
        }
        let (mut ours, mut theirs) = (self.session(), self.session_on_tract());
        for one in tokens[..n.min(self.info.image_tokens + 2)].chunks(1) {
            compare(&mut ours, &mut theirs, one)?;
        }
        Ok(worst)
    }

    /// The model's metadata.
    pub fn info(&self) -> &ModelInfo {
        &self.info
    }

    /// A fresh rollout state (empty context).
    pub fn session(&self) -> Session<'_> {
        self.session_of(PolicyRef::Borrowed(self))
    }

    /// A fresh rollout state that shares ownership of the policy, for callers
    /// that cannot hold a borrow (an object handed to Python, a struct field).
    pub fn shared_session(policy: &Arc<IcrlPolicy>) -> Session<'static> {
        policy.session_of(PolicyRef::Shared(policy.clone()))
    }

    /// A session that decodes through tract's plan whatever
    /// [`Self::decoder_in_use`] says: the reference the runtime's own decoder
    /// is held to, for checks and benchmarks.
    pub fn session_on_tract(&self) -> Session<'_> {
        let mut s = self.session();
        s.native = None;
        s
    }

    fn session_of<'p>(&self, policy: PolicyRef<'p>) -> Session<'p> {
        Session {
            native: self.native.as_ref().map(NativeDecoder::cache),
            policy,
            cache: None,
            past: 0,
            name: self.info.metadata.get("name").cloned().unwrap_or_else(|| "icrl".into()),
            recompute: None,
            dynamics: None,
            in_episode: false,
        }
    }

    /// A session without the KV cache: every call re-runs the decoder over the
    /// whole context (O(context^2) per rollout step). For benchmarks and checks.
    pub fn session_without_cache(&self) -> Session<'_> {
        let mut s = self.session();
        s.recompute = Some(Vec::new());
        s
    }

    /// Runs the encoder on one goal image: `(S * S) -> (P * C)`, the
    /// embeddings of the episode's `P` image tokens ([`ModelInfo::image_tokens`]).
    pub fn encode(&self, goal: &GoalImage) -> Result<Vec<f32>> {
        self.encode_with(goal, None)
    }

    /// As [`Self::encode`], with the task's true dynamics
    /// ([`icrl_env::Dynamics::features`]) for a model that reads them
    /// ([`ModelInfo::reads_dynamics`]; required there, ignored elsewhere).
    pub fn encode_with(
        &self,
        goal: &GoalImage,
        dynamics: Option<&[f32; DYNAMICS_DIM]>,
    ) -> Result<Vec<f32>> {
        let s = self.info.image_size;
        self.info.check_goal(goal)?;
        let dynamics = match (self.info.reads_dynamics(), dynamics) {
            (false, _) => None,
            (true, Some(d)) if d.iter().all(|v| v.is_finite()) => Some(d),
            (true, Some(d)) => return Err(Error::BadInput(format!("dynamics {d:?} have a non-finite value"))),
            (true, None) => {
                return Err(Error::BadInput(format!(
                    "{} reads the true dynamics of its task (a ceiling reference, model.dynamics_input): it runs only in evaluation, where the task is known",
                    self.file
                )))
            }
        };
        let (c, h, hd) = (self.info.n_embd, self.info.n_head, self.info.head_dim());
        let inputs: TVec<TValue> = self
            .slots
            .iter()
            .map(|slot| -> Result<TValue> {
                Ok(match slot {
                    Slot::Image => Tensor::from_shape(&[1, 1, s, s], &goal.pixels)?.into_tvalue(),
                    Slot::Dynamics => Tensor::from_shape(
                        &[1, DYNAMICS_DIM],
                        dynamics.map_or(&[0.0; DYNAMICS_DIM][..], |d| &d[..]),
                    )?
                    .into_tvalue(),
                    Slot::TokenFeatures => zeros(&[1, 0, OBS_DIM]),
                    Slot::TokenIsImage => zeros(&[1, 0, 1]),
                    Slot::TokenImageEmbedding => zeros(&[1, 0, c]),
                    Slot::Past(_) => zeros(&[1, h, 0, hd]),
                })
            })
            .collect::<Result<_>>()?;
        let out = run(&self.encoder, inputs, &self.file)?;
        let emb: Vec<f32> = out[0].to_plain_array_view::<f32>()?.iter().copied().collect();
        if emb.len() != self.info.image_tokens * c {
            return Err(Error::Foreign {
                path: self.file.clone(),
                reason: format!(
                    "the encoder gave {} values, not image_tokens x n_embd = {} x {c}",
                    emb.len(),
                    self.info.image_tokens
                ),
            });
        }
        Ok(emb)
    }
}

/// One token for the decoder.
#[derive(Clone)]
enum Token<'a> {
    Image(&'a [f32]),
    Step([f32; OBS_DIM]),
}

/// An owned token, kept by sessions without a cache.
#[derive(Clone)]
enum OwnedToken {
    Image(Vec<f32>),
    Step([f32; OBS_DIM]),
}

/// How a session holds its policy: borrowed, or shared through an `Arc`.
enum PolicyRef<'p> {
    Borrowed(&'p IcrlPolicy),
    Shared(Arc<IcrlPolicy>),
}

impl std::ops::Deref for PolicyRef<'_> {
    type Target = IcrlPolicy;
    fn deref(&self) -> &IcrlPolicy {
        match self {
            PolicyRef::Borrowed(p) => p,
            PolicyRef::Shared(p) => p,
        }
    }
}

/// A rollout's state: the KV cache of the context so far. Implements
/// [`icrl_env::Policy`], so the environment's evaluation drives it.
pub struct Session<'p> {
    policy: PolicyRef<'p>,
    /// tract's cache: its last call's outputs.
    cache: Option<TVec<TValue>>,
    /// The runtime's own decoder's cache, where the policy decodes natively
    /// (then `cache` stays empty).
    native: Option<NativeCache>,
    past: usize,
    name: String,
    /// Without a cache: every token so far.
    recompute: Option<Vec<OwnedToken>>,
    /// The current task's dynamics (`observe_task`), for a model that reads them.
    dynamics: Option<[f32; DYNAMICS_DIM]>,
    /// Whether an episode the policy writes has begun and not ended: an
    /// action is asked only there (a step token outside it would be read
    /// without its episode's image before it).
    in_episode: bool,
}

impl<'p> Session<'p> {
    fn require_episode(&self, call: &str) -> icrl_env::Result<()> {
        if self.in_episode {
            Ok(())
        } else {
            Err(icrl_env::Error::BadCall(format!(
                "{call} outside an episode: call begin_episode with the episode's goal image first"
            )))
        }
    }

    /// The policy this session runs.
    pub fn policy(&self) -> &IcrlPolicy {
        &self.policy
    }

    /// Tokens in the context so far.
    pub fn context_len(&self) -> usize {
        match &self.recompute {
            Some(h) => h.len(),
            None => self.past,
        }
    }

    /// Empties the context.
    fn forget(&mut self) {
        self.cache = None;
        self.past = 0;
        if let Some(n) = self.native.as_mut() {
            n.clear();
        }
    }

    /// Feeds tokens; returns the action predicted at each.
    fn feed(&mut self, tokens: &[Token]) -> Result<Vec<Action>> {
        if let Some(history) = self.recompute.as_mut() {
            history.extend(tokens.iter().map(|t| match t {
                Token::Image(e) => OwnedToken::Image(e.to_vec()),
                Token::Step(f) => OwnedToken::Step(*f),
            }));
            let all: Vec<OwnedToken> = history.clone();
            let borrowed: Vec<Token> = all
                .iter()
                .map(|t| match t {
                    OwnedToken::Image(e) => Token::Image(e),
                    OwnedToken::Step(f) => Token::Step(*f),
                })
                .collect();
            self.forget();
            let acts = self.feed_cached(&borrowed)?;
            self.forget();
            return Ok(acts[acts.len() - tokens.len()..].to_vec());
        }
        self.feed_cached(tokens)
    }

    fn feed_cached(&mut self, tokens: &[Token]) -> Result<Vec<Action>> {
        let info = &self.policy.info;
        let t = tokens.len();
        if self.past + t > info.block_size {
            return Err(Error::BadInput(format!(
                "context of {} tokens exceeds the model's block_size {}",
                self.past + t,
                info.block_size
            )));
        }
        let (c, h, hd, s) = (info.n_embd, info.n_head, info.head_dim(), info.image_size);
        let mut feats = vec![0f32; t * OBS_DIM];
        let mut is_img = vec![0f32; t];
        let mut img = vec![0f32; t * c];
        for (i, tok) in tokens.iter().enumerate() {
            match tok {
                Token::Image(e) => {
                    is_img[i] = 1.0;
                    img[i * c..(i + 1) * c].copy_from_slice(e);
                }
                Token::Step(f) => {
                    if f.iter().any(|v| !v.is_finite()) {
                        return Err(Error::BadInput(format!(
                            "observation {f:?} has a non-finite value"
                        )));
                    }
                    feats[i * OBS_DIM..(i + 1) * OBS_DIM].copy_from_slice(f);
                }
            }
        }
        if let (Some(cache), Some(native)) = (self.native.as_mut(), self.policy.native.as_ref()) {
            debug_assert_eq!(cache.len(), self.past);
            let mut emb = vec![0f32; t * c];
            for ((tok, e), f) in
                tokens.iter().zip(emb.chunks_exact_mut(c)).zip(feats.chunks_exact(OBS_DIM))
            {
                match tok {
                    Token::Image(img) => e.copy_from_slice(img),
                    Token::Step(_) => native.embed_step(f.try_into().expect("OBS_DIM values"), e),
                }
            }
            let acts = native.run(cache, &emb);
            self.past += t;
            return Ok(acts
                .chunks(ACTION_DIM)
                .map(|a| Action { x: a[0], y: a[1], lift: a[2] })
                .collect());
        }
        let cache = self.cache.take();
        let inputs: TVec<TValue> = self
            .policy
            .slots
            .iter()
            .map(|slot| -> Result<TValue> {
                Ok(match *slot {
                    Slot::Image => zeros(&[0, 1, s, s]),
                    Slot::Dynamics => zeros(&[0, DYNAMICS_DIM]),
                    Slot::TokenFeatures => {
                        Tensor::from_shape(&[1, t, OBS_DIM], &feats)?.into_tvalue()
                    }
                    Slot::TokenIsImage => Tensor::from_shape(&[1, t, 1], &is_img)?.into_tvalue(),
                    Slot::TokenImageEmbedding => {
                        Tensor::from_shape(&[1, t, c], &img)?.into_tvalue()
                    }
                    Slot::Past(k) => match cache.as_ref() {
                        Some(cv) => cv[k].clone(),
                        None => zeros(&[1, h, 0, hd]),
                    },
                })
            })
            .collect::<Result<_>>()?;
        let out = run(&self.policy.decoder, inputs, &self.policy.file)?;
        let acts = out[0].to_plain_array_view::<f32>()?;
        let acts: Vec<f32> = acts.iter().copied().collect();
        // A graph within the contract's operators can still compute another
        // shape (a re-sealed mutant's Slice): one action per token, or no answer.
        if acts.len() != t * ACTION_DIM {
            return Err(Error::Foreign {
                path: self.policy.file.clone(),
                reason: format!(
                    "the decoder gave {} action values for {t} tokens, not the contract's (1, T, 3)",
                    acts.len()
                ),
            });
        }
        debug_assert_eq!(self.policy.dec_outputs.len(), out.len());
        self.cache = Some(out);
        self.past += t;
        Ok(acts.chunks(ACTION_DIM).map(|a| Action { x: a[0], y: a[1], lift: a[2] }).collect())
    }
}

fn env_err(e: Error) -> icrl_env::Error {
    match e {
        Error::Env(e) => e,
        // The caller's doing (a context past the block size): input, not a failure of the model.
        Error::BadInput(m) => icrl_env::Error::BadCall(m),
        other => icrl_env::Error::Policy(other.to_string()),
    }
}

impl icrl_env::Policy for Session<'_> {
    fn name(&self) -> String {
        self.name.clone()
    }

    fn reset(&mut self) -> icrl_env::Result<()> {
        self.forget();
        self.in_episode = false;
        if let Some(h) = self.recompute.as_mut() {
            h.clear();
        }
        self.dynamics = None;
        Ok(())
    }

    fn observe_task(&mut self, task: &icrl_env::Task) {
        if self.policy.info.reads_dynamics() {
            self.dynamics = Some(task.dynamics.features());
        }
    }

    fn begin_episode(&mut self, goal: &GoalImage) -> icrl_env::Result<()> {
        let e = self.policy.encode_with(goal, self.dynamics.as_ref()).map_err(env_err)?;
        let toks: Vec<Token> = e.chunks(self.policy.info.n_embd).map(Token::Image).collect();
        self.feed(&toks).map(|_| ()).map_err(env_err)?;
        self.in_episode = true;
        Ok(())
    }

    fn act(&mut self, obs: &Observation) -> icrl_env::Result<Action> {
        self.require_episode("act")?;
        let a = self.feed(&[Token::Step(obs.to_features())]).map_err(env_err)?;
        Ok(a[0])
    }

    fn end_episode(&mut self, last: &Observation) -> icrl_env::Result<()> {
        self.require_episode("end_episode")?;
        self.feed(&[Token::Step(last.to_features())]).map(|_| ()).map_err(env_err)?;
        self.in_episode = false;
        Ok(())
    }

    /// Prefill: the whole demonstrated episode in one decoder call.
    fn observe_episode(
        &mut self,
        goal: &GoalImage,
        steps: &[Observation],
        end: &Observation,
    ) -> icrl_env::Result<()> {
        let e = self.policy.encode_with(goal, self.dynamics.as_ref()).map_err(env_err)?;
        let mut toks: Vec<Token> = e.chunks(self.policy.info.n_embd).map(Token::Image).collect();
        toks.extend(steps.iter().map(|o| Token::Step(o.to_features())));
        toks.push(Token::Step(end.to_features()));
        self.feed(&toks).map(|_| ()).map_err(env_err)
    }
}
