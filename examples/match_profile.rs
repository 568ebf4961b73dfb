//! Times the matcher's arg-max on random unit descriptors at the published caps (2,800 pixels x
//! 8,500 points x 64 channels): the AMX path (where the CPU has one) and the GEMM path,
//! interleaved, medians of REPEATS, and whether both give the same arg-max.
//! Run: `cargo run --release --example match_profile [-- REPEATS]`.
use std::time::Instant;
use vp2p_core::matcher::{amx_available, argmax_dot_amx, argmax_dot_gemm};
use vp2p_core::rng::Rng;

fn unit_rows(rng: &mut Rng, n: usize, c: usize) -> Vec<f32> {
    let mut v: Vec<f32> = (0..n * c).map(|_| rng.normal() as f32).collect();
    for row in v.chunks_exact_mut(c) {
        let s = row.iter().map(|x| x * x).sum::<f32>().sqrt();
        row.iter_mut().for_each(|x| *x /= s);
    }
    v
}

fn main() {
    let repeats: usize = std::env::args().nth(1).and_then(|a| a.parse().ok()).unwrap_or(10);
    let (t, n, c) = (2800, 8500, 64);
    let mut rng = Rng::new(42);
    let (a, b) = (unit_rows(&mut rng, t, c), unit_rows(&mut rng, n, c));
    let (mut ta, mut tg) = (Vec::new(), Vec::new());
    let (mut amx, mut gemm) = (None, None);
    for _ in 0..repeats {
        let s = Instant::now();
        amx = argmax_dot_amx(&a, &b, c);
        ta.push(s.elapsed().as_secs_f64() * 1e3);
        let s = Instant::now();
        gemm = Some(argmax_dot_gemm(&a, &b, c));
        tg.push(s.elapsed().as_secs_f64() * 1e3);
    }
    let median = |v: &mut Vec<f64>| {
        v.sort_by(|x, y| x.total_cmp(y));
        v[v.len() / 2]
    };
    let gemm = gemm.unwrap();
    match amx {
        Some(amx) => {
            let same = amx.0.iter().zip(&gemm.0).filter(|(x, y)| x == y).count();
            println!("amx  {:.2} ms (median of {repeats})", median(&mut ta));
            println!("gemm {:.2} ms; same arg-max on {same} of {t} rows", median(&mut tg));
        }
        None => println!(
            "no AMX tile unit (available: {}); gemm {:.2} ms",
            amx_available(),
            median(&mut tg)
        ),
    }
}
