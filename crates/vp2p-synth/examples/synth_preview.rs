//! Renders frame 0 of a synthetic sequence with its LiDAR points projected through the
//! written calibration, coloured by depth: `cargo run --release -p vp2p-synth --example
//! synth_preview -- [OUT.png] [SEED] [FRAME]` (default `docs/synth-frame.png`, seed 1, frame 0).

use image::Rgb;
use nalgebra::Point3;
use vp2p_synth::{generate_frame, Street, SynthOptions};

/// A perceptual-ish colour ramp from near (red) through yellow and green to far (blue).
fn ramp(t: f64) -> [u8; 3] {
    let stops = [
        [220.0, 30.0, 30.0],
        [240.0, 200.0, 40.0],
        [60.0, 200.0, 80.0],
        [40.0, 140.0, 230.0],
        [90.0, 40.0, 200.0],
    ];
    let x = t.clamp(0.0, 1.0) * (stops.len() - 1) as f64;
    let i = (x.floor() as usize).min(stops.len() - 2);
    let f = x - i as f64;
    let mut out = [0u8; 3];
    for c in 0..3 {
        out[c] = (stops[i][c] + (stops[i + 1][c] - stops[i][c]) * f) as u8;
    }
    out
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let out = args.get(1).map(String::as_str).unwrap_or("docs/synth-frame.png");
    let seed: u64 = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(1);
    let params = SynthOptions::default();
    let index: usize = args.get(3).and_then(|s| s.parse().ok()).unwrap_or(0);
    let street = Street::new(&params.scene, seed, "00", index + 1);
    let frame = generate_frame(&street, &params, index);
    let (_, render) = &frame.images[0];
    let mut img = render.image.clone();
    let k = params.rig.intrinsics(2);
    let cam_from_velo = params.rig.cam_from_velo(2);
    let mut shown = 0;
    for p in &frame.cloud.xyz {
        let pc = cam_from_velo * Point3::new(p[0] as f64, p[1] as f64, p[2] as f64);
        let Some(uv) = k.project(&pc) else { continue };
        let Some((u, v)) = k.pixel_of(&uv) else { continue };
        let c = ramp((pc.z / 50.0).sqrt());
        img.put_pixel(u, v, Rgb(c));
        if u + 1 < img.width() {
            img.put_pixel(u + 1, v, Rgb(c));
        }
        shown += 1;
    }
    if let Some(dir) = std::path::Path::new(out).parent() {
        std::fs::create_dir_all(dir).expect("output folder");
    }
    img.save(out).expect("write the picture");
    println!("{out}: {} of {} points in view", shown, frame.cloud.len());
}
