//! End-to-end checks of the simulator: geometry of the scan, agreement of the two sensors
//! through the written calibration, determinism and variety.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use nalgebra::{Matrix3x4, Point3, Vector4};
use vp2p_synth::{
    generate_frame, scan_lidar, with_threads, write_sequence, LidarOptions, SceneOptions, Street,
    SynthOptions,
};

fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("vp2p-synth-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// All files under `dir` with their bytes, keyed by relative path.
fn files(dir: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    let mut out = BTreeMap::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.insert(p.strip_prefix(dir).unwrap().to_path_buf(), std::fs::read(&p).unwrap());
            }
        }
    }
    out
}

/// `name: 12 numbers` lines of a KITTI calib.txt, parsed independently of the library.
fn calib_matrix(text: &str, name: &str) -> Matrix3x4<f64> {
    let line = text
        .lines()
        .find(|l| l.starts_with(&format!("{name}:")))
        .unwrap_or_else(|| panic!("no {name} line"));
    let v: Vec<f64> = line.split_whitespace().skip(1).map(|s| s.parse().unwrap()).collect();
    assert_eq!(v.len(), 12);
    Matrix3x4::from_row_slice(&v)
}

fn read_bin(path: &Path) -> Vec<[f32; 4]> {
    let b = std::fs::read(path).unwrap();
    assert_eq!(b.len() % 16, 0);
    b.chunks_exact(16)
        .map(|c| {
            std::array::from_fn(|k| f32::from_le_bytes(c[k * 4..k * 4 + 4].try_into().unwrap()))
        })
        .collect()
}

#[test]
fn every_lidar_point_lies_on_a_scene_surface() {
    for seed in [3u64, 8] {
        let params = SynthOptions::default();
        let street = Street::new(&params.scene, seed, "00", 1);
        let scene = street.scene(0);
        let cloud = scan_lidar(&scene, &LidarOptions::exact(), 17);
        assert!(cloud.len() > 60_000, "a full sweep of a street scene: {} points", cloud.len());
        let mut worst: f64 = 0.0;
        for p in cloud.xyz.iter().step_by(37) {
            let w = scene.world_from_velo * Point3::new(p[0] as f64, p[1] as f64, p[2] as f64);
            worst = worst.max(scene.surface_distance(&w));
        }
        assert!(worst < 2e-3, "seed {seed}: a point lies {worst} m from every surface");
        // Ranges stay within the sensor's limits.
        for p in &cloud.xyz {
            let r = (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt();
            assert!((1.0..=120.0 + 1e-3).contains(&r), "range {r}");
        }
    }
}

#[test]
fn projected_points_land_on_pixels_rendered_from_the_same_surface() {
    let dir = temp_dir("depth");
    let seed = 5;
    write_sequence(&dir, "03", 1, seed, |_| {}).unwrap();
    let seq = dir.join("sequences/03");
    let calib = std::fs::read_to_string(seq.join("calib.txt")).unwrap();
    let (p2, tr) = (calib_matrix(&calib, "P2"), calib_matrix(&calib, "Tr"));
    let points = read_bin(&seq.join("velodyne/000000.bin"));
    // The written image is the rendered one.
    let params = SynthOptions::default();
    let street = Street::new(&params.scene, seed, "03", 1);
    let frame = generate_frame(&street, &params, 0);
    let render = &frame.images[0].1;
    let png = image::open(seq.join("image_2/000000.png")).unwrap().to_rgb8();
    assert_eq!(png, render.image);
    let (w, h) = (render.image.width() as f64, render.image.height() as f64);
    let (mut inside, mut close, mut rel_sum) = (0usize, 0usize, 0.0);
    for p in &points {
        let p0 = tr * Vector4::new(p[0] as f64, p[1] as f64, p[2] as f64, 1.0);
        let uvw = p2 * Vector4::new(p0.x, p0.y, p0.z, 1.0);
        if uvw.z <= 0.5 {
            continue;
        }
        let (u, v) = (uvw.x / uvw.z, uvw.y / uvw.z);
        if u < 0.0 || v < 0.0 || u >= w || v >= h {
            continue;
        }
        inside += 1;
        let d = render.depth_at(u as u32, v as u32) as f64;
        let rel = if d > 0.0 { (uvw.z - d).abs() / d } else { 1.0 };
        rel_sum += rel.min(1.0);
        if rel < 0.02 {
            close += 1;
        }
    }
    assert!(inside > 8_000, "{inside} points in view");
    let share = close as f64 / inside as f64;
    assert!(
        share > 0.93,
        "only {:.1}% of {inside} projected points match the rendered depth",
        100.0 * share
    );
    assert!(rel_sum / (inside as f64) < 0.03);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn same_seed_gives_byte_identical_files_on_any_thread_count() {
    let (a, b, c) = (temp_dir("det-a"), temp_dir("det-b"), temp_dir("det-c"));
    with_threads(Some(1), || write_sequence(&a, "00", 2, 9, |_| {})).unwrap().unwrap();
    with_threads(Some(2), || write_sequence(&b, "00", 2, 9, |_| {})).unwrap().unwrap();
    write_sequence(&c, "00", 2, 10, |_| {}).unwrap();
    let (fa, fb, fc) = (files(&a), files(&b), files(&c));
    let names: Vec<_> = fa.keys().map(|p| p.to_string_lossy().into_owned()).collect();
    for want in [
        "sequences/00/calib.txt",
        "sequences/00/times.txt",
        "poses/00.txt",
        "sequences/00/image_2/000001.png",
        "sequences/00/velodyne/000001.bin",
    ] {
        assert!(names.iter().any(|n| n == want), "{want} missing from {names:?}");
    }
    assert_eq!(fa.len(), 7);
    for (k, v) in &fa {
        assert!(fb[k] == *v, "{} differs between runs", k.display());
    }
    assert_ne!(
        fa[Path::new("sequences/00/image_2/000000.png")],
        fc[Path::new("sequences/00/image_2/000000.png")]
    );
    // Consecutive frames drive forward: the cam0 z axis is the direction of travel.
    let poses = String::from_utf8(fa[Path::new("poses/00.txt")].clone()).unwrap();
    let rows: Vec<Vec<f64>> =
        poses.lines().map(|l| l.split_whitespace().map(|s| s.parse().unwrap()).collect()).collect();
    assert_eq!(rows.len(), 2);
    assert!(rows[0][3].abs() < 1e-9 && rows[0][11].abs() < 1e-9 && (rows[0][0] - 1.0).abs() < 1e-9);
    assert!(rows[1][11] > 0.3 && rows[1][11] < 1.3, "a 10 Hz step at 5-12 m/s: {:?}", rows[1]);
    let times = String::from_utf8(fa[Path::new("sequences/00/times.txt")].clone()).unwrap();
    assert_eq!(times, "0.000000e+00\n1.000000e-01\n");
    for d in [a, b, c] {
        let _ = std::fs::remove_dir_all(d);
    }
}

#[test]
fn scenes_of_different_seeds_differ() {
    let p = SceneOptions::default();
    let scenes: Vec<_> = (0..6u64).map(|s| Street::new(&p, s, "00", 1)).collect();
    // Street layouts differ: cross-sections and the course of long streets...
    let long: Vec<_> = (0..6u64).map(|s| Street::new(&p, s, "00", 2000)).collect();
    let differ = |a: &Street, b: &Street| {
        (0..a.length().min(b.length()) as usize)
            .step_by(10)
            .any(|s| a.at(s as f64) != b.at(s as f64))
    };
    for i in 0..scenes.len() {
        for j in 0..i {
            assert_ne!(scenes[i].cross, scenes[j].cross);
            assert!(differ(&long[i], &long[j]), "seeds {i} and {j} give the same street");
        }
    }
    // ... and so do the objects around frame 0 and the images.
    let counts: Vec<usize> = scenes.iter().map(|s| s.scene(0).shapes.len()).collect();
    assert!(counts.iter().any(|&c| c != counts[0]), "{counts:?}");
    let params = SynthOptions::default();
    let a = generate_frame(&scenes[0], &params, 0);
    let b = generate_frame(&scenes[1], &params, 0);
    let diff: f64 = a.images[0]
        .1
        .image
        .as_raw()
        .iter()
        .zip(b.images[0].1.image.as_raw())
        .map(|(x, y)| (*x as f64 - *y as f64).abs())
        .sum::<f64>()
        / a.images[0].1.image.as_raw().len() as f64;
    assert!(diff > 10.0, "mean absolute difference {diff}");
    // Sequences of one seed differ too.
    let c = Street::new(&p, 0, "01", 2000);
    assert!(differ(&c, &long[0]));
    assert_ne!(c.cross, scenes[0].cross);
}

#[test]
fn bad_arguments_are_typed_errors() {
    let dir = temp_dir("bad");
    assert!(matches!(
        write_sequence(&dir, "00", 0, 1, |_| {}),
        Err(vp2p_synth::SynthError::InvalidOptions { .. })
    ));
    assert!(matches!(
        write_sequence(&dir, "../x", 1, 1, |_| {}),
        Err(vp2p_synth::SynthError::InvalidOptions { .. })
    ));
    // A file where a folder must go.
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("sequences"), b"x").unwrap();
    let err = write_sequence(&dir, "00", 1, 1, |_| {}).unwrap_err();
    assert!(err.to_string().contains("sequences"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_data_layer_reads_the_written_sequence_back_with_the_written_calibration() {
    use vp2p_core::io::{Dataset, DatasetKind};
    let dir = temp_dir("readback");
    let params = SynthOptions { image_3: true, ..Default::default() };
    vp2p_synth::write_sequence_with(&params, &dir, "05", 2, 4, |_| {}).unwrap();
    let ds = Dataset::open(&dir).unwrap();
    assert_eq!(ds.kind, DatasetKind::KittiOdometry);
    let frames = ds.frames();
    assert_eq!(frames.len(), 2);
    assert_eq!((frames[1].sequence.as_str(), frames[1].name.as_str()), ("05", "000001"));
    let street = Street::new(&params.scene, 4, "05", 2);
    let truth = generate_frame(&street, &params, 1);
    for (cam, name) in [(2usize, "2"), (3, "3")] {
        let f = ds.load(&frames[1], name).unwrap();
        let render = &truth.images.iter().find(|(c, _)| *c == cam).unwrap().1;
        assert!(f.image == render.image, "camera {cam}: the image read back differs");
        assert_eq!(f.cloud, truth.cloud);
        assert_eq!(f.intrinsics, params.rig.intrinsics(cam));
        let t = f.cam_from_lidar.expect("odometry calibration carries the extrinsic");
        let err = (t.to_homogeneous() - params.rig.cam_from_velo(cam).to_homogeneous()).abs().max();
        assert!(err < 1e-9, "camera {cam}: cam_from_lidar off by {err}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}
