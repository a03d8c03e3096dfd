//! Prints the mean ink IoU between the renderer (at 105 x 105) and the official
//! Omniglot PNGs over all drawings, for several pen widths and for the resampled
//! (H = 50) and raw strokes: the data behind `DEFAULT_PEN_WIDTH` (best: 0.05,
//! IoU about 0.91). Takes about a minute on 2 cores.
//! Run: OMNIGLOT_DIR=../shared/omniglot cargo run -p icrl-env --example iou_sweep
use icrl_env::world::render::{ink_mask, iou, render_segments, OMNIGLOT_PIXEL_CENTRE_OFFSET};
use icrl_env::{Drawing, Omniglot, Point};

type Segment = (Point, Point);

fn raw_segments(d: &Drawing) -> Vec<Segment> {
    d.strokes
        .iter()
        .flat_map(|s| {
            s.windows(2).map(|w| (w[0], w[1])).chain((s.len() == 1).then(|| (s[0], s[0])))
        })
        .collect()
}

fn on_png_grid((a, b): Segment) -> Segment {
    let o = OMNIGLOT_PIXEL_CENTRE_OFFSET;
    ([a[0] + o, a[1] + o], [b[0] + o, b[1] + o])
}

fn main() -> anyhow::Result<()> {
    let dir = std::env::var("OMNIGLOT_DIR")
        .map_err(|_| anyhow::anyhow!("set OMNIGLOT_DIR to the Omniglot folder"))?;
    let data = Omniglot::load(dir)?;
    let masks = data.load_ink_masks()?;
    for width in [0.03f32, 0.04, 0.045, 0.05, 0.055, 0.06] {
        let (mut resampled, mut raw) = (0.0, 0.0);
        for (d, m) in data.drawings.iter().zip(&masks) {
            let r = d.drawing.resample(50)?;
            resampled +=
                iou(&ink_mask(&render_segments(r.segments().map(on_png_grid), 105, width)), m);
            raw += iou(
                &ink_mask(&render_segments(
                    raw_segments(&d.drawing).into_iter().map(on_png_grid),
                    105,
                    width,
                )),
                m,
            );
        }
        let n = masks.len() as f64;
        println!("pen width {width:.3}: mean IoU resampled (H=50) {:.4}, raw strokes {:.4} over {} drawings", resampled / n, raw / n, masks.len());
    }
    Ok(())
}
