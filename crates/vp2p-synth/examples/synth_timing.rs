//! Times frame generation (scene, camera 2, LiDAR; files not written): `cargo run --release
//! -p vp2p-synth --example synth_timing -- [FRAMES] [SEED]`. Prints each frame's seconds and
//! the median.

use std::time::Instant;

use vp2p_synth::{
    frame_seed, generate_frame, kitti, render_camera, scan_lidar, Street, SynthOptions,
};

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let frames: usize = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(10);
    let seed: u64 = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(1);
    let params = SynthOptions::default();
    let street = Street::new(&params.scene, seed, "00", frames);
    let mut secs = Vec::new();
    for f in 0..frames {
        let t0 = Instant::now();
        let frame = generate_frame(&street, &params, f);
        let png = kitti::png_bytes(&frame.images[0].1.image, std::path::Path::new("frame.png"))
            .expect("encode");
        let bin = kitti::velodyne_bytes(&frame.cloud);
        let dt = t0.elapsed().as_secs_f64();
        println!(
            "frame {f}: {dt:.3} s, {} points, {} + {} bytes",
            frame.cloud.len(),
            png.len(),
            bin.len()
        );
        secs.push(dt);
    }
    // One frame's stages.
    let t0 = Instant::now();
    let scene = street.scene_with_height(0, params.lidar.mount_height_m);
    let t1 = Instant::now();
    let img =
        render_camera(&scene, &params.rig, 2, &params.camera, frame_seed(&street, 0, "camera 2"));
    let t2 = Instant::now();
    let cloud = scan_lidar(&scene, &params.lidar, frame_seed(&street, 0, "lidar"));
    let t3 = Instant::now();
    let _ = kitti::png_bytes(&img.image, std::path::Path::new("frame.png"));
    let t4 = Instant::now();
    println!(
        "frame 0 stages: scene {:.3} s ({} shapes), camera {:.3} s, lidar {:.3} s ({} points), png {:.3} s",
        (t1 - t0).as_secs_f64(),
        scene.shapes.len(),
        (t2 - t1).as_secs_f64(),
        (t3 - t2).as_secs_f64(),
        cloud.len(),
        (t4 - t3).as_secs_f64()
    );
    secs.sort_by(f64::total_cmp);
    let n = secs.len();
    let median = if n % 2 == 1 { secs[n / 2] } else { (secs[n / 2 - 1] + secs[n / 2]) / 2.0 };
    println!(
        "median {median:.3} s per frame over {n} frames ({} threads)",
        rayon::current_num_threads()
    );
}
