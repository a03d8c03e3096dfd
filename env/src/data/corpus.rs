//! Where drawings come from: Omniglot (split by alphabet) or synthetic glyphs
//! (split by seed range), behind one interface.

use std::path::PathBuf;
use std::sync::Arc;

use rand::seq::SliceRandom;
use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::data::omniglot::{Omniglot, DEFAULT_TEST_ALPHABETS};
use crate::data::synthetic::{SyntheticConfig, TEST_SEED_START};
use crate::error::{Error, Result};
use crate::world::drawing::{Drawing, Resampled};
use crate::world::task::DrawingId;
use crate::world::task::GlyphId;

/// Training or held-out drawings.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Split {
    /// Drawings used for pretraining.
    Train,
    /// Held-out drawings (whole alphabets, or a disjoint seed range).
    Test,
}

impl std::str::FromStr for Split {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "train" => Ok(Split::Train),
            "test" => Ok(Split::Test),
            _ => Err(Error::Config(format!("split must be train or test, got {s:?}"))),
        }
    }
}

impl std::fmt::Display for Split {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Split::Train => "train",
            Split::Test => "test",
        })
    }
}

/// Which data set to draw from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SourceKind {
    /// Seeded synthetic glyphs (no data needed).
    Synthetic,
    /// Omniglot from `OMNIGLOT_DIR` (or `omniglot_dir`).
    Omniglot,
}

impl std::str::FromStr for SourceKind {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "synthetic" => Ok(SourceKind::Synthetic),
            "omniglot" => Ok(SourceKind::Omniglot),
            _ => Err(Error::Config(format!("source must be synthetic or omniglot, got {s:?}"))),
        }
    }
}

/// The data part of a configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DataConfig {
    /// Synthetic glyphs or Omniglot. Default synthetic.
    pub source: SourceKind,
    /// The Omniglot folder; `None` reads the variable `OMNIGLOT_DIR`.
    pub omniglot_dir: Option<PathBuf>,
    /// Alphabets held out for evaluation. Default Korean and Tagalog.
    pub test_alphabets: Vec<String>,
    /// The synthetic glyph generator.
    pub synthetic: SyntheticConfig,
}

impl Default for DataConfig {
    fn default() -> Self {
        Self {
            source: SourceKind::Synthetic,
            omniglot_dir: None,
            test_alphabets: DEFAULT_TEST_ALPHABETS.iter().map(|s| s.to_string()).collect(),
            synthetic: SyntheticConfig::default(),
        }
    }
}

impl DataConfig {
    /// The Omniglot folder: `omniglot_dir`, else `OMNIGLOT_DIR`.
    pub fn omniglot_path(&self) -> Result<PathBuf> {
        match &self.omniglot_dir {
            Some(p) => Ok(p.clone()),
            None => std::env::var_os("OMNIGLOT_DIR").map(PathBuf::from).ok_or_else(|| {
                Error::Config("the Omniglot source needs OMNIGLOT_DIR (or data.omniglot_dir) to name the data folder".into())
            }),
        }
    }
}

/// A source of drawings with a train / test split, resampled to one horizon.
#[derive(Debug, Clone)]
pub struct Corpus {
    horizon: usize,
    kind: Kind,
}

#[derive(Debug, Clone)]
enum Kind {
    Omniglot { data: Arc<Omniglot>, train: Vec<usize>, test: Vec<usize>, resampled: Vec<Resampled> },
    Synthetic(SyntheticConfig),
}

impl Corpus {
    /// Loads the source a configuration names.
    pub fn from_config(cfg: &DataConfig, horizon: usize) -> Result<Corpus> {
        match cfg.source {
            SourceKind::Synthetic => Corpus::synthetic(cfg.synthetic.clone(), horizon),
            #[cfg(feature = "omniglot")]
            SourceKind::Omniglot => {
                let data = Omniglot::load(cfg.omniglot_path()?)?;
                Corpus::omniglot(Arc::new(data), &cfg.test_alphabets, horizon)
            }
            #[cfg(not(feature = "omniglot"))]
            SourceKind::Omniglot => Err(Error::Config(
                "the Omniglot source needs icrl-env built with its `omniglot` feature".into(),
            )),
        }
    }

    /// Synthetic glyphs.
    pub fn synthetic(cfg: SyntheticConfig, horizon: usize) -> Result<Corpus> {
        cfg.validate()?;
        check_horizon(horizon)?;
        Ok(Corpus { horizon, kind: Kind::Synthetic(cfg) })
    }

    /// Omniglot drawings, `test_alphabets` held out.
    pub fn omniglot(
        data: Arc<Omniglot>,
        test_alphabets: &[String],
        horizon: usize,
    ) -> Result<Corpus> {
        check_horizon(horizon)?;
        let (train, test) = data.split(test_alphabets)?;
        if train.is_empty() || test.is_empty() {
            return Err(Error::Config(format!(
                "the split leaves {} training and {} test drawings; both must be non-empty",
                train.len(),
                test.len()
            )));
        }
        let resampled = data
            .drawings
            .iter()
            .map(|d| {
                d.drawing
                    .resample(horizon)
                    .map_err(|e| Error::InvalidDrawing(format!("{}: {e}", d.strokes_at)))
            })
            .collect::<Result<Vec<_>>>()?;
        Ok(Corpus { horizon, kind: Kind::Omniglot { data, train, test, resampled } })
    }

    /// The horizon drawings are resampled to.
    pub fn horizon(&self) -> usize {
        self.horizon
    }

    /// The loaded Omniglot data, if that is the source.
    pub fn omniglot_data(&self) -> Option<&Omniglot> {
        match &self.kind {
            Kind::Omniglot { data, .. } => Some(data),
            Kind::Synthetic(_) => None,
        }
    }

    /// Number of drawings in a split; `None` when unbounded (synthetic).
    pub fn split_size(&self, split: Split) -> Option<usize> {
        match &self.kind {
            Kind::Omniglot { train, test, .. } => {
                Some(if split == Split::Train { train.len() } else { test.len() })
            }
            Kind::Synthetic(_) => None,
        }
    }

    /// The drawings of a split in a seeded random order, `count` of them: distinct
    /// while `count` is at most the split size, then cycling.
    pub fn shuffled_drawings(
        &self,
        split: Split,
        count: usize,
        rng: &mut impl Rng,
    ) -> Vec<DrawingId> {
        match &self.kind {
            Kind::Omniglot { train, test, .. } => {
                let mut order = if split == Split::Train { train.clone() } else { test.clone() };
                order.shuffle(rng);
                (0..count).map(|i| DrawingId::Omniglot(order[i % order.len()])).collect()
            }
            Kind::Synthetic(cfg) => (0..count)
                .map(|_| DrawingId::Synthetic(cfg.random_id(split == Split::Test, rng)))
                .collect(),
        }
    }

    /// The `index`-th drawing of a split: Omniglot in loading order (alphabet,
    /// character, drawer); synthetic the character with seed `split start + index`,
    /// drawer 0.
    pub fn indexed_drawing(&self, split: Split, index: usize) -> Result<DrawingId> {
        match &self.kind {
            Kind::Omniglot { train, test, .. } => {
                let list = if split == Split::Train { train } else { test };
                list.get(index).map(|&i| DrawingId::Omniglot(i)).ok_or_else(|| {
                    Error::Config(format!(
                        "drawing index {index} is out of range: the {split} split has {}",
                        list.len()
                    ))
                })
            }
            Kind::Synthetic(_) => {
                let start = if split == Split::Train { 0 } else { TEST_SEED_START };
                let limit = TEST_SEED_START;
                if index as u64 >= limit {
                    return Err(Error::Config(format!(
                        "synthetic index {index} is out of range (< {limit})"
                    )));
                }
                Ok(DrawingId::Synthetic(GlyphId { seed: start + index as u64, drawer: 0 }))
            }
        }
    }

    /// A uniformly random drawing of a split.
    pub fn random_drawing(&self, split: Split, rng: &mut impl Rng) -> DrawingId {
        match &self.kind {
            Kind::Omniglot { train, test, .. } => {
                let list = if split == Split::Train { train } else { test };
                DrawingId::Omniglot(list[rng.gen_range(0..list.len())])
            }
            Kind::Synthetic(cfg) => DrawingId::Synthetic(cfg.random_id(split == Split::Test, rng)),
        }
    }

    /// A random drawing of `split` of another character than `id`'s (the
    /// `transfer` pairing). `None` when no other character shows up in 256
    /// draws (a split of one character).
    pub fn drawing_of_another_character(
        &self,
        split: Split,
        id: DrawingId,
        rng: &mut impl Rng,
    ) -> Option<DrawingId> {
        let same = self.sibling_drawings(id);
        (0..256).map(|_| self.random_drawing(split, rng)).find(|d| !same.contains(d))
    }

    /// Another drawer's drawing of the same character (the `cross` pairing). The
    /// drawing itself when the character has a single drawing.
    pub fn other_drawing(&self, id: DrawingId, rng: &mut impl Rng) -> DrawingId {
        match (&self.kind, id) {
            (Kind::Omniglot { data, .. }, DrawingId::Omniglot(i)) => {
                let siblings = &data.characters[data.drawings[i].character].drawings;
                let others: Vec<usize> = siblings.iter().copied().filter(|&j| j != i).collect();
                others.choose(rng).map_or(id, |&j| DrawingId::Omniglot(j))
            }
            (Kind::Synthetic(cfg), DrawingId::Synthetic(g)) if cfg.drawers > 1 => {
                let mut d = rng.gen_range(0..cfg.drawers - 1);
                if d >= g.drawer {
                    d += 1;
                }
                DrawingId::Synthetic(GlyphId { seed: g.seed, drawer: d })
            }
            _ => id,
        }
    }

    /// All drawings of the same character as `id` (itself included), in the order
    /// F-PS enumerates cross-pairing hypotheses. Synthetic: every drawer.
    pub fn sibling_drawings(&self, id: DrawingId) -> Vec<DrawingId> {
        match (&self.kind, id) {
            (Kind::Omniglot { data, .. }, DrawingId::Omniglot(i)) => data.characters
                [data.drawings[i].character]
                .drawings
                .iter()
                .map(|&j| DrawingId::Omniglot(j))
                .collect(),
            (Kind::Synthetic(cfg), DrawingId::Synthetic(g)) => (0..cfg.drawers)
                .map(|drawer| DrawingId::Synthetic(GlyphId { seed: g.seed, drawer }))
                .collect(),
            _ => vec![id],
        }
    }

    /// The raw drawing (strokes) behind an id.
    pub fn drawing(&self, id: DrawingId) -> Result<Drawing> {
        match (&self.kind, id) {
            (Kind::Omniglot { data, .. }, DrawingId::Omniglot(i)) => data
                .drawings
                .get(i)
                .map(|d| d.drawing.clone())
                .ok_or_else(|| Error::Config(format!("no Omniglot drawing {i}"))),
            (Kind::Synthetic(cfg), DrawingId::Synthetic(g)) => Ok(cfg.glyph(g)),
            _ => Err(Error::Config(format!("{id:?} does not belong to this data source"))),
        }
    }

    /// The drawing behind an id, resampled to the horizon.
    pub fn resampled(&self, id: DrawingId) -> Result<Resampled> {
        match (&self.kind, id) {
            (Kind::Omniglot { resampled, .. }, DrawingId::Omniglot(i)) => resampled
                .get(i)
                .cloned()
                .ok_or_else(|| Error::Config(format!("no Omniglot drawing {i}"))),
            _ => self.drawing(id)?.resample(self.horizon),
        }
    }

    /// A human-readable name for a drawing.
    pub fn describe(&self, id: DrawingId) -> String {
        match (&self.kind, id) {
            (Kind::Omniglot { data, .. }, DrawingId::Omniglot(i)) if i < data.drawings.len() => {
                let d = &data.drawings[i];
                let c = &data.characters[d.character];
                format!("{}/{} (id {}) drawer {}", c.alphabet, c.name, c.id, d.drawer)
            }
            (_, DrawingId::Synthetic(g)) => {
                let split = if g.seed >= TEST_SEED_START { "test" } else { "train" };
                format!("synthetic {split} glyph seed {} drawer {}", g.seed, g.drawer)
            }
            (_, id) => format!("{id:?}"),
        }
    }
}

fn check_horizon(h: usize) -> Result<()> {
    if h == 0 || h > 1000 {
        return Err(Error::Config(format!("horizon must be in 1..=1000, got {h}")));
    }
    Ok(())
}
