//! The native side of web/bench.sh: times [`icrl_web::write`] (the page's
//! work: the demo from the drawing, the one-shot and zero-shot rollouts, the
//! shipped attempts model's attempts) on
//! the request the page wrote, with the runtime built as `icrl-run` is.
//! Prints `{"write_ms": [...], "write_ms_median": m}`.
//! Run: cargo run -p icrl-web --example native_write -- bench-page.json [writes]

use std::time::Instant;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let page: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(args.next().ok_or("the page's JSON")?)?)?;
    let writes: usize = args.next().map_or(Ok(15), |n| n.parse())?;
    let request: icrl_web::WriteRequest = serde_json::from_value(page["request"].clone())?;
    let policy = icrl_runtime::default_policy()?;
    let attempts = icrl_runtime::attempts_policy()?;
    icrl_web::write(&policy, &attempts, &request)?; // warm-up, as the page's first press
    let mut ms: Vec<f64> = (0..writes)
        .map(|_| {
            let t = Instant::now();
            icrl_web::write(&policy, &attempts, &request).map(|_| t.elapsed().as_secs_f64() * 1e3)
        })
        .collect::<Result<_, _>>()?;
    ms.sort_by(f64::total_cmp);
    let median = ms[ms.len() / 2];
    println!("{}", serde_json::json!({ "write_ms": ms, "write_ms_median": median }));
    Ok(())
}
