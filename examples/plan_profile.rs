//! Times the pair protocol and each stage of the GeometryPlan on frame 0 of the shared KITTI
//! raw drive (or a generated cloud when `../shared/data` is absent).
//! Run: `cargo run --release --example plan_profile [-- REPEATS]`.
use std::time::Instant;
use vp2p_core::plan::{build_plan_timed, ArrayData, PlanOptions};
use vp2p_core::rng::Rng;

fn main() {
    vp2p_core::memory::retain_freed_memory();
    let repeats: usize = std::env::args().nth(1).and_then(|a| a.parse().ok()).unwrap_or(5);
    let root = std::path::Path::new("../shared/data/kitti-raw/2011_09_26");
    let pts: Vec<[f32; 3]> = if root.is_dir() {
        let ds = vp2p_core::io::Dataset::open(root).unwrap();
        let f = &ds.frames()[0];
        let frame = ds.load(f, "2").unwrap();
        let key = vp2p_core::pairs::PairKey {
            seed: 0,
            sequence: &f.sequence,
            frame: &f.name,
            camera: "2",
        };
        let t = Instant::now();
        let pair = vp2p_core::pairs::make_pair(
            &frame,
            &key,
            &Default::default(),
            vp2p_core::pairs::PairMode::Eval,
        )
        .unwrap();
        println!("pair protocol {:.1} ms", t.elapsed().as_secs_f64() * 1e3);
        pair.points
    } else {
        println!("../shared/data is absent: a generated cloud");
        let mut rng = Rng::new(0);
        (0..40_960)
            .map(|_| {
                [
                    rng.uniform_in(-40.0, 40.0) as f32,
                    rng.uniform_in(-3.0, 1.8) as f32,
                    rng.uniform_in(-40.0, 40.0) as f32,
                ]
            })
            .collect()
    };
    let o = PlanOptions::default();
    // A digest of every array, to check that a faster plan is still the same plan.
    let plan = vp2p_core::plan::build_plan(&pts, &o).unwrap();
    let mut digest = 0xcbf2_9ce4_8422_2325u64;
    for a in plan.arrays() {
        let bytes: Vec<u8> = match &a.data {
            ArrayData::I64(d) => d.iter().flat_map(|x| x.to_le_bytes()).collect(),
            ArrayData::F32(d) => d.iter().flat_map(|x| x.to_le_bytes()).collect(),
        };
        for b in a.name.bytes().chain(bytes) {
            digest = (digest ^ b as u64).wrapping_mul(0x100_0000_01b3);
        }
    }
    println!("plan digest {digest:016x}");
    let mut totals = Vec::with_capacity(repeats);
    for _ in 0..repeats {
        let (plan, t) = build_plan_timed(&pts, &o).unwrap();
        totals.push(t.total);
        println!(
            "plan {:.1} ms: voxel levels {:.1}, trilinear {:.1} | fps {:.1}, groups {:.1}, 3-NN {:.1}  ({} voxels at level 0)",
            t.total,
            t.voxel_levels,
            t.trilinear,
            t.fps,
            t.groups,
            t.three_nn,
            plan.levels[0].len()
        );
    }
    totals.sort_by(f64::total_cmp);
    if let Some(m) = totals.get(totals.len() / 2) {
        println!("median plan {m:.1} ms over {repeats} runs");
    }
}
