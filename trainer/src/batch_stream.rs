//! Batches generated on a background thread, so the training step never waits
//! for the environment.

use std::sync::mpsc::{sync_channel, Receiver};
use std::thread::JoinHandle;

use candle_core::{Device, Tensor};
use icrl_env::{Batch, SequenceBuilder};

use crate::error::{Error, Result};

/// A stream of batches from a seeded builder on its own thread.
pub struct BatchStream {
    rx: Receiver<icrl_env::Result<Batch>>,
    _worker: JoinHandle<()>,
}

impl BatchStream {
    /// Starts the worker: `prefetch` batches of `batch_size` sequences are kept
    /// ready. The stream is the one a run of seed `seed` draws
    /// ([`icrl_env::pretraining::data_section::DataSection::training_stream`],
    /// as `icrl.data` draws it), after the number of batches `skip`ped first
    /// (so a resumed run sees the data it would have seen).
    pub fn start(
        builder: SequenceBuilder,
        batch_size: usize,
        prefetch: usize,
        seed: u64,
        skip: usize,
    ) -> BatchStream {
        let (tx, rx) = sync_channel(prefetch.max(1));
        let worker = std::thread::spawn(move || {
            let mut rng = icrl_env::pretraining::data_section::DataSection::training_stream(seed);
            // Skipping re-derives the stream position by generating (cheap: ~30 us a sequence).
            let mut scratch = Batch::default();
            for _ in 0..skip {
                if let Err(e) = builder.fill(&mut scratch, batch_size, &mut rng) {
                    let _ = tx.send(Err(e));
                    return;
                }
            }
            loop {
                let b = builder.build(batch_size, &mut rng);
                if tx.send(b).is_err() {
                    return; // the trainer is gone
                }
            }
        });
        BatchStream { rx, _worker: worker }
    }

    /// The next batch.
    pub fn next_batch(&self) -> Result<Batch> {
        match self.rx.recv() {
            Ok(b) => b.map_err(Error::from),
            Err(_) => Err(Error::Config("the data thread stopped".into())),
        }
    }
}

/// The batch as tensors: images `(B, K, S, S)`, steps `(B, K, H + 1, 7)`,
/// targets `(B, K, H, 3)`, mask `(B, K, H)`.
pub fn batch_tensors(b: &Batch, dev: &Device) -> Result<(Tensor, Tensor, Tensor, Tensor)> {
    let (n, k, h, s) = (b.batch, b.episodes, b.horizon, b.image_size);
    Ok((
        Tensor::from_slice(&b.images, (n, k, s, s), dev)?,
        Tensor::from_slice(&b.steps, (n, k, h + 1, icrl_env::OBS_DIM), dev)?,
        Tensor::from_slice(&b.targets, (n, k, h, icrl_env::ACTION_DIM), dev)?,
        Tensor::from_slice(&b.mask, (n, k, h), dev)?,
    ))
}

/// Each episode's true dynamics `(B, K, DYNAMICS_DIM)` (for models that read them).
pub fn dynamics_tensor(b: &Batch, dev: &Device) -> Result<Tensor> {
    Ok(Tensor::from_slice(&b.dynamics, (b.batch, b.episodes, icrl_env::DYNAMICS_DIM), dev)?)
}

/// The SHA-256 (hex) of each array of a batch, its float32 values as
/// little-endian bytes: how `icrl-train --data-digest` shows the stream, and
/// how a test holds another reader of it (`icrl.data`) to the same bytes.
pub fn batch_digest(b: &Batch) -> serde_json::Value {
    let sha = |v: &[f32]| -> String {
        let bytes: Vec<u8> = v.iter().flat_map(|x| x.to_le_bytes()).collect();
        hmac_sha256::Hash::hash(&bytes).iter().map(|b| format!("{b:02x}")).collect()
    };
    serde_json::json!({
        "images": sha(&b.images),
        "steps": sha(&b.steps),
        "targets": sha(&b.targets),
        "mask": sha(&b.mask),
        "dynamics": sha(&b.dynamics),
    })
}
