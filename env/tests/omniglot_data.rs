//! Tests on the real Omniglot archives. They read OMNIGLOT_DIR and skip, with a
//! printed notice, when it is unset (and fail under CI, which sets it).

use icrl_env::world::render::{
    ink_mask, iou, render_segments, DEFAULT_PEN_WIDTH, OMNIGLOT_PIXEL_CENTRE_OFFSET,
};
use icrl_env::{Corpus, Omniglot, Split};

fn data() -> Option<Omniglot> {
    let dir = icrl_test_support::test_input::omniglot_dir("the Omniglot data test")?;
    Some(Omniglot::load(dir).expect("OMNIGLOT_DIR should hold the Omniglot archives"))
}

#[test]
fn counts_match_the_published_archives() {
    let Some(o) = data() else { return };
    assert_eq!(o.alphabets().len(), 8);
    assert_eq!(o.characters.len(), 242);
    assert_eq!(o.drawings.len(), 4840);
    let (train, test) = o.split(&["Korean".to_string(), "Tagalog".to_string()]).unwrap();
    let (tr, te) = (o.stats(&train), o.stats(&test));
    assert_eq!((te.characters, te.drawings), (57, 1140));
    assert_eq!((tr.characters, tr.drawings, tr.alphabets.len()), (185, 3700, 6));
    assert!(o.characters.iter().all(|c| c.drawings.len() == 20), "20 drawers per character");
    // Every drawing resamples, and the corpus splits like the data.
    let corpus =
        Corpus::omniglot(std::sync::Arc::new(o), &["Korean".into(), "Tagalog".into()], 50).unwrap();
    assert_eq!(corpus.split_size(Split::Test), Some(1140));
}

/// Mean ink IoU of the goal renderer (H = 50 resampled drawing, default pen,
/// 105 x 105) against the official PNGs over all 4840 drawings. Measured 0.910
/// (`cargo run -p icrl-env --example iou_sweep`); the floor leaves room for
/// harmless renderer changes, not for a broken one (a one-pixel misalignment
/// gives 0.84, half the pen width 0.40).
#[test]
fn rendered_ink_agrees_with_the_official_images() {
    let Some(o) = data() else { return };
    let masks = o.load_ink_masks().unwrap();
    let o_ = OMNIGLOT_PIXEL_CENTRE_OFFSET;
    let mut total = 0.0;
    let mut worst = 1.0f64;
    for (d, m) in o.drawings.iter().zip(&masks) {
        let r = d.drawing.resample(50).unwrap();
        let img = render_segments(
            r.segments().map(|(a, b)| ([a[0] + o_, a[1] + o_], [b[0] + o_, b[1] + o_])),
            105,
            DEFAULT_PEN_WIDTH,
        );
        let v = iou(&ink_mask(&img), m);
        worst = worst.min(v);
        total += v;
    }
    let mean = total / masks.len() as f64;
    eprintln!("mean ink IoU over {} drawings: {mean:.4} (worst {worst:.4})", masks.len());
    assert!(mean > 0.88, "mean IoU {mean}");
}
