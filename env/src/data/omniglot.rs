//! The Omniglot data set as loaded: characters, drawings, where each came
//! from, and the split by alphabet. Loading it from the official archives is
//! [`crate::data::omniglot_archives`]'s (feature `omniglot`).
//!
//! The folder holds `strokes_*.zip` and `images_*.zip` (or the same archives
//! unzipped into folders whose names start with `strokes_` / `images_`). Inside,
//! files live at `<split>/<Alphabet>/characterNN/<id>_<drawer>.{txt,png}`.
//! macOS junk (`__MACOSX/`, `.DS_Store`, `._*`) is skipped, and characters present
//! in two archives (Greek and Latin) are merged by the id in their file names.

use std::path::PathBuf;

use crate::error::{Error, Result};
use crate::world::drawing::Drawing;

/// The alphabets held out for evaluation by default (DESIGN section 2).
pub const DEFAULT_TEST_ALPHABETS: [&str; 2] = ["Korean", "Tagalog"];

/// The side of an Omniglot image.
pub const IMAGE_PIXELS: usize = 105;

/// Where a file lives: inside an archive, or on disk.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Location {
    /// An entry of a zip archive.
    Zip {
        /// The archive.
        archive: PathBuf,
        /// The entry's name inside it.
        entry: String,
    },
    /// A plain file.
    File(PathBuf),
}

impl std::fmt::Display for Location {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Location::Zip { archive, entry } => write!(f, "{}!{}", archive.display(), entry),
            Location::File(p) => write!(f, "{}", p.display()),
        }
    }
}

/// One character (of one alphabet).
#[derive(Debug, Clone, PartialEq)]
pub struct Character {
    /// Alphabet name, e.g. `Korean`.
    pub alphabet: String,
    /// Folder name, e.g. `character07`.
    pub name: String,
    /// Id from the file names, e.g. `0108`; unique across the data set.
    pub id: String,
    /// Indices into [`Omniglot::drawings`], ordered by drawer.
    pub drawings: Vec<usize>,
}

/// One drawing of a character by one drawer.
#[derive(Debug, Clone, PartialEq)]
pub struct OmniglotDrawing {
    /// Index into [`Omniglot::characters`].
    pub character: usize,
    /// The drawer number from the file name (1..=20).
    pub drawer: u32,
    /// The strokes in canvas coordinates.
    pub drawing: Drawing,
    /// The stroke file it came from.
    pub strokes_at: Location,
    /// The matching PNG, when image archives are present.
    pub image_at: Option<Location>,
}

/// The whole data set found in a folder.
#[derive(Debug, Clone)]
pub struct Omniglot {
    /// The folder it was loaded from.
    pub root: PathBuf,
    /// Characters sorted by alphabet then folder name.
    pub characters: Vec<Character>,
    /// Drawings grouped by character, then by drawer.
    pub drawings: Vec<OmniglotDrawing>,
}

/// Per-split counts, as printed by `icrl-env stats`.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub struct SplitStats {
    /// Alphabet names.
    pub alphabets: Vec<String>,
    /// Number of characters.
    pub characters: usize,
    /// Number of drawings.
    pub drawings: usize,
}

impl Omniglot {
    /// Alphabet names, sorted.
    pub fn alphabets(&self) -> Vec<String> {
        let mut a: Vec<String> = self.characters.iter().map(|c| c.alphabet.clone()).collect();
        a.dedup();
        a
    }

    /// Drawing indices of the training and test splits: test = the drawings of
    /// `test_alphabets`, train = the rest. Unknown alphabet names are an error.
    pub fn split(&self, test_alphabets: &[String]) -> Result<(Vec<usize>, Vec<usize>)> {
        let known = self.alphabets();
        for a in test_alphabets {
            if !known.contains(a) {
                return Err(Error::Config(format!(
                    "unknown test alphabet {a:?}; known: {known:?}"
                )));
            }
        }
        let (test, train): (Vec<usize>, Vec<usize>) = (0..self.drawings.len()).partition(|&i| {
            test_alphabets.contains(&self.characters[self.drawings[i].character].alphabet)
        });
        Ok((train, test))
    }

    /// Counts for a set of drawing indices.
    pub fn stats(&self, drawings: &[usize]) -> SplitStats {
        let mut alphabets: Vec<String> = Vec::new();
        let mut chars = std::collections::BTreeSet::new();
        for &i in drawings {
            let c = self.drawings[i].character;
            chars.insert(c);
            let a = &self.characters[c].alphabet;
            if !alphabets.contains(a) {
                alphabets.push(a.clone());
            }
        }
        alphabets.sort();
        SplitStats { alphabets, characters: chars.len(), drawings: drawings.len() }
    }
}
