//! Times frame generation (scene, camera 2, LiDAR; files not written): `cargo run --release
//! -p vp2p-synth --example synth_timing -- [FRAMES] [SEED]`. Prints each frame's seconds and
//! the median.

use std::time::Instant;

use vp2p_synth::{generate_frame, kitti, Street, SynthParams};

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let frames: usize = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(10);
    let seed: u64 = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(1);
    let params = SynthParams::default();
    let street = Street::new(&params.scene, seed, "00", frames);
    let mut secs = Vec::new();
    for f in 0..frames {
        let t0 = Instant::now();
        let frame = generate_frame(&street, &params, f);
        let png = kitti::png_bytes(&frame.images[0].1.image, std::path::Path::new("frame.png")).expect("encode");
        let bin = kitti::velodyne_bytes(&frame.cloud);
        let dt = t0.elapsed().as_secs_f64();
        println!("frame {f}: {dt:.3} s, {} points, {} + {} bytes", frame.cloud.len(), png.len(), bin.len());
        secs.push(dt);
    }
    secs.sort_by(f64::total_cmp);
    let n = secs.len();
    let median = if n % 2 == 1 { secs[n / 2] } else { (secs[n / 2 - 1] + secs[n / 2]) / 2.0 };
    println!("median {median:.3} s per frame over {n} frames ({} threads)", rayon::current_num_threads());
}
