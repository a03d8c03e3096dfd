//! Loading Omniglot straight from the official archives (feature `omniglot`):
//! zip archives or unzipped folders of stroke files, and the PNGs beside them.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::Read;
use std::path::{Path, PathBuf};

use crate::data::omniglot::{Character, Location, Omniglot, OmniglotDrawing, IMAGE_PIXELS};
use crate::data::stroke_file;
use crate::error::{Error, Result};
use crate::world::drawing::Drawing;

impl Omniglot {
    /// Loads every stroke file under `root` (archives or folders) and indexes the
    /// images beside them. Errors name the archive, file and line at fault.
    pub fn load(root: impl AsRef<Path>) -> Result<Omniglot> {
        let root = root.as_ref().to_path_buf();
        let data_err = |reason: String| Error::Data { path: root.clone(), reason };
        let listing = std::fs::read_dir(&root)
            .map_err(|e| data_err(format!("cannot read the folder: {e}")))?;
        let mut stroke_sources = Vec::new();
        let mut image_sources = Vec::new();
        for item in listing {
            let item = item.map_err(|e| data_err(e.to_string()))?;
            let name = item.file_name().to_string_lossy().to_string();
            if name.starts_with("strokes_") {
                stroke_sources.push(item.path());
            } else if name.starts_with("images_") {
                image_sources.push(item.path());
            }
        }
        stroke_sources.sort();
        image_sources.sort();
        if stroke_sources.is_empty() {
            return Err(data_err(
                "no strokes_* archive or folder found (is OMNIGLOT_DIR right?)".into(),
            ));
        }

        // (id, drawer) -> (entry, text location, strokes)
        let mut found: BTreeMap<(String, u32), (Entry, Location, Drawing)> = BTreeMap::new();
        for src in &stroke_sources {
            for_each_file(src, "txt", |entry, loc, bytes| {
                let text = std::str::from_utf8(bytes).map_err(|_| Error::BadStrokeFile {
                    path: loc.to_string(),
                    line: 1,
                    reason: "not UTF-8 text".into(),
                })?;
                let strokes = stroke_file::parse(text, &loc.to_string())?;
                let drawing = stroke_file::to_drawing(&strokes);
                // Duplicates across archives (Greek, Latin) are the same file: keep the first.
                found.entry((entry.id.clone(), entry.drawer)).or_insert((entry, loc, drawing));
                Ok(())
            })?;
        }
        let mut images: BTreeMap<(String, u32), Location> = BTreeMap::new();
        for src in &image_sources {
            for_each_file_location(src, "png", |entry, loc| {
                images.entry((entry.id, entry.drawer)).or_insert(loc);
                Ok(())
            })?;
        }

        // Group by (alphabet, character folder).
        let mut by_char: BTreeMap<(String, String), Vec<(String, u32, Location, Drawing)>> =
            BTreeMap::new();
        for ((id, drawer), (entry, loc, drawing)) in found {
            by_char
                .entry((entry.alphabet, entry.character))
                .or_default()
                .push((id, drawer, loc, drawing));
        }
        let mut characters = Vec::new();
        let mut drawings = Vec::new();
        for ((alphabet, name), mut items) in by_char {
            items.sort_by_key(|i| i.1);
            let ids: std::collections::BTreeSet<&String> = items.iter().map(|i| &i.0).collect();
            if ids.len() != 1 {
                return Err(data_err(format!("{alphabet}/{name} mixes character ids {ids:?}")));
            }
            let id = items[0].0.clone();
            let char_index = characters.len();
            let mut indices = Vec::new();
            for (id, drawer, loc, drawing) in items {
                let image_at = images.get(&(id.clone(), drawer)).cloned();
                if image_at.is_none() && !image_sources.is_empty() {
                    return Err(Error::Data {
                        path: root.clone(),
                        reason: format!("no image {id}_{drawer:02}.png for stroke file {loc}"),
                    });
                }
                indices.push(drawings.len());
                drawings.push(OmniglotDrawing {
                    character: char_index,
                    drawer,
                    drawing,
                    strokes_at: loc,
                    image_at,
                });
            }
            characters.push(Character { alphabet, name, id, drawings: indices });
        }
        Ok(Omniglot { root, characters, drawings })
    }

    /// The ink masks of the official PNGs (`true` = ink), 105 x 105 row-major, for
    /// every drawing in order. Reads each archive once.
    pub fn load_ink_masks(&self) -> Result<Vec<Vec<bool>>> {
        let mut wanted: BTreeMap<String, usize> = BTreeMap::new();
        for (i, d) in self.drawings.iter().enumerate() {
            let loc = d.image_at.as_ref().ok_or_else(|| Error::Data {
                path: self.root.clone(),
                reason: "no images_* archive or folder found".into(),
            })?;
            wanted.insert(loc.to_string(), i);
        }
        let mut masks: Vec<Option<Vec<bool>>> = vec![None; self.drawings.len()];
        let mut sources: Vec<PathBuf> = std::fs::read_dir(&self.root)
            .map_err(|e| Error::io(&self.root, e))?
            .filter_map(|e| e.ok())
            .filter(|e| e.file_name().to_string_lossy().starts_with("images_"))
            .map(|e| e.path())
            .collect();
        sources.sort();
        for src in &sources {
            for_each_file(src, "png", |_, loc, bytes| {
                if let Some(&i) = wanted.get(&loc.to_string()) {
                    masks[i] = Some(decode_ink(bytes, &loc.to_string())?);
                }
                Ok(())
            })?;
        }
        masks
            .into_iter()
            .enumerate()
            .map(|(i, m)| {
                m.ok_or_else(|| Error::Data {
                    path: self.root.clone(),
                    reason: format!("image of drawing {i} not found"),
                })
            })
            .collect()
    }
}

/// Decodes an Omniglot PNG into an ink mask (dark pixels are ink).
pub fn decode_ink(bytes: &[u8], path: &str) -> Result<Vec<bool>> {
    let img = image::load_from_memory_with_format(bytes, image::ImageFormat::Png)
        .map_err(|e| Error::BadImage { path: path.to_string(), reason: e.to_string() })?
        .to_luma8();
    if img.width() as usize != IMAGE_PIXELS || img.height() as usize != IMAGE_PIXELS {
        return Err(Error::BadImage {
            path: path.to_string(),
            reason: format!(
                "expected {IMAGE_PIXELS}x{IMAGE_PIXELS}, got {}x{}",
                img.width(),
                img.height()
            ),
        });
    }
    Ok(img.as_raw().iter().map(|&v| v < 128).collect())
}

fn is_junk(path: &str) -> bool {
    path.split(['/', '\\']).any(|c| c == "__MACOSX" || c.starts_with("._") || c == ".DS_Store")
}

/// Parses `<...>/<Alphabet>/<character>/<id>_<drawer>.<ext>`; `None` for other files.
fn parse_entry(path: &str, ext: &str) -> Option<Entry> {
    if is_junk(path) {
        return None;
    }
    let parts: Vec<&str> = path.split(['/', '\\']).filter(|p| !p.is_empty()).collect();
    if parts.len() < 3 {
        return None;
    }
    let file = parts[parts.len() - 1];
    let stem = file.strip_suffix(&format!(".{ext}"))?;
    let (id, drawer) = stem.split_once('_')?;
    let drawer = drawer.parse().ok()?;
    Some(Entry {
        alphabet: parts[parts.len() - 3].to_string(),
        character: parts[parts.len() - 2].to_string(),
        id: id.to_string(),
        drawer,
    })
}

/// Calls `f` with the location of every `*.ext` file of a source (archive or folder).
fn for_each_file_location(
    src: &Path,
    ext: &str,
    mut f: impl FnMut(Entry, Location) -> Result<()>,
) -> Result<()> {
    if src.is_dir() {
        for path in walk(src)? {
            let rel = path.strip_prefix(src).unwrap_or(&path).to_string_lossy().to_string();
            if let Some(e) = parse_entry(&rel, ext) {
                f(e, Location::File(path))?;
            }
        }
        return Ok(());
    }
    let archive = open_zip(src)?;
    let names: Vec<String> = archive.file_names().map(String::from).collect();
    for name in names {
        if let Some(e) = parse_entry(&name, ext) {
            f(e, Location::Zip { archive: src.to_path_buf(), entry: name })?;
        }
    }
    Ok(())
}

/// Calls `f` with the contents of every `*.ext` file of a source.
fn for_each_file(
    src: &Path,
    ext: &str,
    mut f: impl FnMut(Entry, Location, &[u8]) -> Result<()>,
) -> Result<()> {
    if src.is_dir() {
        return for_each_file_location(src, ext, |e, loc| {
            let Location::File(p) = &loc else { unreachable!("folders yield file locations") };
            let bytes = std::fs::read(p).map_err(|err| Error::io(p, err))?;
            f(e, loc, &bytes)
        });
    }
    let mut archive = open_zip(src)?;
    let mut buf = Vec::new();
    for i in 0..archive.len() {
        let mut file = archive
            .by_index(i)
            .map_err(|source| Error::Archive { path: src.to_path_buf(), source })?;
        let name = file.name().to_string();
        let Some(entry) = parse_entry(&name, ext) else { continue };
        buf.clear();
        file.read_to_end(&mut buf).map_err(|e| Error::Data {
            path: src.to_path_buf(),
            reason: format!("cannot read {name}: {e}"),
        })?;
        f(entry, Location::Zip { archive: src.to_path_buf(), entry: name }, &buf)?;
    }
    Ok(())
}

fn open_zip(path: &Path) -> Result<zip::ZipArchive<File>> {
    let file = File::open(path).map_err(|e| Error::io(path, e))?;
    zip::ZipArchive::new(file).map_err(|source| Error::Archive { path: path.to_path_buf(), source })
}

fn walk(dir: &Path) -> Result<Vec<PathBuf>> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for item in std::fs::read_dir(&d).map_err(|e| Error::io(&d, e))? {
            let item = item.map_err(|e| Error::io(&d, e))?;
            let p = item.path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.push(p);
            }
        }
    }
    out.sort();
    Ok(out)
}

/// A parsed file path `<...>/<Alphabet>/<character>/<id>_<drawer>.<ext>`.
struct Entry {
    alphabet: String,
    character: String,
    id: String,
    drawer: u32,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn junk_and_foreign_paths_are_skipped() {
        assert!(parse_entry("__MACOSX/s/Greek/character01/._0394_01.txt", "txt").is_none());
        assert!(parse_entry("s/Greek/.DS_Store", "txt").is_none());
        assert!(parse_entry("s/Greek/character01/readme.md", "txt").is_none());
        let e =
            parse_entry("strokes_background_small1/Greek/character01/0394_07.txt", "txt").unwrap();
        assert_eq!(
            (e.alphabet.as_str(), e.character.as_str(), e.id.as_str(), e.drawer),
            ("Greek", "character01", "0394", 7)
        );
    }

    fn write_zip(path: &Path, files: &[(&str, &[u8])]) {
        let mut z = zip::ZipWriter::new(File::create(path).unwrap());
        for (name, data) in files {
            z.start_file(*name, zip::write::SimpleFileOptions::default()).unwrap();
            std::io::Write::write_all(&mut z, data).unwrap();
        }
        z.finish().unwrap();
    }

    #[test]
    fn loads_archives_merges_duplicates_and_names_bad_files() {
        let dir = tempfile::tempdir().unwrap();
        let good = b"START\n10,-10,0\n20,-20,5\nBREAK\n";
        write_zip(
            &dir.path().join("strokes_a.zip"),
            &[
                ("strokes_a/Greek/character01/0001_01.txt", good),
                ("strokes_a/Greek/character01/0001_02.txt", good),
                ("__MACOSX/strokes_a/Greek/character01/._0001_01.txt", b"junk"),
            ],
        );
        write_zip(
            &dir.path().join("strokes_b.zip"),
            &[
                ("strokes_b/Greek/character01/0001_01.txt", good),
                ("strokes_b/Korean/character01/0002_01.txt", good),
            ],
        );
        let o = Omniglot::load(dir.path()).unwrap();
        assert_eq!(o.characters.len(), 2);
        assert_eq!(o.drawings.len(), 3);
        assert_eq!(o.alphabets(), vec!["Greek".to_string(), "Korean".to_string()]);
        let (train, test) = o.split(&["Korean".to_string()]).unwrap();
        assert_eq!((train.len(), test.len()), (2, 1));
        assert!(o.split(&["Klingon".to_string()]).is_err());

        // A bad line names the archive entry and the line.
        write_zip(
            &dir.path().join("strokes_c.zip"),
            &[("strokes_c/Latin/character01/0003_01.txt", b"START\n1,2,x\nBREAK\n")],
        );
        let err = Omniglot::load(dir.path()).unwrap_err().to_string();
        assert!(
            err.contains("strokes_c.zip!strokes_c/Latin/character01/0003_01.txt")
                && err.contains("line 2"),
            "{err}"
        );

        // A corrupt archive names the archive.
        std::fs::write(dir.path().join("strokes_c.zip"), b"PK\x03\x04 truncated").unwrap();
        let err = Omniglot::load(dir.path()).unwrap_err().to_string();
        assert!(err.contains("strokes_c.zip"), "{err}");
    }

    #[test]
    fn missing_folder_and_missing_image_are_errors() {
        let err = Omniglot::load("/nonexistent/omniglot").unwrap_err().to_string();
        assert!(err.contains("/nonexistent/omniglot"), "{err}");
        let dir = tempfile::tempdir().unwrap();
        let s = dir.path().join("strokes_x/Greek/character01");
        std::fs::create_dir_all(&s).unwrap();
        std::fs::write(s.join("0001_01.txt"), "START\n1,-1,0\nBREAK\n").unwrap();
        std::fs::create_dir_all(dir.path().join("images_x/Greek/character01")).unwrap();
        let err = Omniglot::load(dir.path()).unwrap_err().to_string();
        assert!(err.contains("0001_01.png"), "{err}");
    }
}
