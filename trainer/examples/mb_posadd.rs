use candle_core::{Device, Tensor, Var};
use std::time::Instant;
fn time(name: &str, f: impl Fn() -> Tensor) {
    let mut v = vec![];
    for _ in 0..21 {
        let l = f();
        let t = Instant::now();
        let _g = l.backward().unwrap();
        v.push(t.elapsed().as_secs_f64() * 1e3);
    }
    v.sort_by(f64::total_cmp);
    println!("{name}: {:.2} ms", v[10]);
}
fn main() {
    let dev = Device::Cpu;
    let x = Var::from_tensor(&Tensor::randn(0f32, 1.0, (32, 104, 64), &dev).unwrap()).unwrap();
    let x2 = Var::from_tensor(&Tensor::randn(0f32, 1.0, (32, 104, 64), &dev).unwrap()).unwrap();
    let p = Var::from_tensor(&Tensor::randn(0f32, 1.0, (104, 64), &dev).unwrap()).unwrap();
    for _ in 0..2 {
        time("same-shape add", || (x.as_tensor() + x2.as_tensor()).unwrap().sum_all().unwrap());
        time("broadcast add (positions)", || x.as_tensor().broadcast_add(p.as_tensor()).unwrap().sum_all().unwrap());
    }
}
