//! Writes the fuzz targets' seed corpora, generated: small valid files of every format each
//! target reads (and a few near misses), into `DIR/<target>/`.
//!
//! `cargo run --example seeds --no-default-features -- DIR` (what `make fuzz` runs).

use std::collections::BTreeMap;
use std::io::Cursor;
use std::path::Path;

use vp2p_core::benchmark::csv;
use vp2p_core::network::contract::{plan_input_specs, DType, Dim, TensorInfo};
use vp2p_core::options::pair_options_to_json;
use vp2p_core::pairs::PairOptions;
use vp2p_core::plan::{PlanOptions, PLAN_VERSION};
use vp2p_core::settings::InferenceSettings;
use vp2p_fuzz::{signature, tree};

/// A small street-like cloud: x forward, y left, z up, intensity in [0, 1].
fn points() -> Vec<[f32; 4]> {
    (0..12)
        .map(|i| {
            [
                2.0 + i as f32 * 0.75,
                (i % 3) as f32 - 1.0,
                -1.73 + (i % 4) as f32 * 0.1,
                (i % 5) as f32 / 4.0,
            ]
        })
        .collect()
}

fn kitti_bin() -> Vec<u8> {
    points().iter().flatten().flat_map(|v| v.to_le_bytes()).collect()
}

fn nuscenes_bin() -> Vec<u8> {
    points()
        .iter()
        .flat_map(|p| p.iter().chain(&[7.0]).flat_map(|v| v.to_le_bytes()).collect::<Vec<_>>())
        .collect()
}

fn pcd_header(fields: &str, size: &str, ty: &str, count: &str, n: usize, data: &str) -> String {
    format!("# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\nFIELDS {fields}\nSIZE {size}\nTYPE {ty}\nCOUNT {count}\nWIDTH {n}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {n}\nDATA {data}\n")
}

/// PCD files in the three DATA forms, PCL's way: x y z intensity, and x y z rgb ring
/// timestamp intensity normal[3].
fn pcds() -> Vec<(String, Vec<u8>)> {
    let pts = points();
    let n = pts.len();
    let mut out = Vec::new();
    let simple = ("x y z intensity", "4 4 4 4", "F F F F", "1 1 1 1");
    let rich = (
        "x y z rgb ring timestamp intensity normal",
        "4 4 4 4 2 8 4 4",
        "F F F F U F F F",
        "1 1 1 1 1 1 1 3",
    );
    for (tag, (fields, size, ty, count)) in [("simple", simple), ("rich", rich)] {
        let record = |p: &[f32; 4], i: usize| -> (String, Vec<Vec<u8>>) {
            if tag == "simple" {
                return (
                    format!("{} {} {} {}", p[0], p[1], p[2], p[3]),
                    p.iter().map(|v| v.to_le_bytes().to_vec()).collect(),
                );
            }
            let rgb = f32::from_bits(0x00ff_8000 | i as u32);
            let ts = 1.6e9 + i as f64 * 1e-4;
            let text =
                format!("{} {} {} {rgb:?} {} {ts:?} {} 0 0 1", p[0], p[1], p[2], i % 64, p[3]);
            let mut fields: Vec<Vec<u8>> =
                [p[0], p[1], p[2], rgb].iter().map(|v| v.to_le_bytes().to_vec()).collect();
            fields.push(((i % 64) as u16).to_le_bytes().to_vec());
            fields.push(ts.to_le_bytes().to_vec());
            fields.push(p[3].to_le_bytes().to_vec());
            fields.push([0.0f32, 0.0, 1.0].iter().flat_map(|v| v.to_le_bytes()).collect());
            (text, fields)
        };
        let records: Vec<(String, Vec<Vec<u8>>)> =
            pts.iter().enumerate().map(|(i, p)| record(p, i)).collect();
        let mut ascii = pcd_header(fields, size, ty, count, n, "ascii").into_bytes();
        let mut binary = pcd_header(fields, size, ty, count, n, "binary").into_bytes();
        for (text, fields) in &records {
            ascii.extend(text.bytes().chain(*b"\n"));
            binary.extend(fields.concat());
        }
        let fields_n = records[0].1.len();
        let soa: Vec<u8> = (0..fields_n)
            .flat_map(|k| records.iter().flat_map(move |(_, f)| f[k].clone()))
            .collect();
        let mut packed = vec![0u8; lzf_rust::max_compressed_size(soa.len())];
        let len = lzf_rust::compress(&soa, &mut packed).expect("LZF compresses a small block");
        packed.truncate(len);
        let mut compressed =
            pcd_header(fields, size, ty, count, n, "binary_compressed").into_bytes();
        compressed.extend((packed.len() as u32).to_le_bytes());
        compressed.extend((soa.len() as u32).to_le_bytes());
        compressed.extend(packed);
        out.push((format!("{tag}-ascii.pcd"), ascii));
        out.push((format!("{tag}-binary.pcd"), binary));
        out.push((format!("{tag}-compressed.pcd"), compressed));
    }
    out
}

/// PLY files: ascii and both byte orders, float and double coordinates, CloudCompare's
/// scalar_Intensity, Open3D's normals, colours and faces.
fn plys() -> Vec<(String, Vec<u8>)> {
    let pts = points();
    let mut out = Vec::new();
    for (format, double) in [
        ("ascii", false),
        ("binary_little_endian", false),
        ("binary_big_endian", true),
        ("binary_little_endian", true),
    ] {
        let ty = if double { "double" } else { "float" };
        let mut b = format!(
            "ply\nformat {format} 1.0\ncomment generated seed\nelement vertex {}\nproperty {ty} x\nproperty {ty} y\nproperty {ty} z\n\
             property uchar red\nproperty uchar green\nproperty uchar blue\nproperty float scalar_Intensity\n\
             element face 1\nproperty list uchar int vertex_indices\nend_header\n",
            pts.len()
        )
        .into_bytes();
        let big = format == "binary_big_endian";
        for p in &pts {
            if format == "ascii" {
                b.extend(format!("{} {} {} 10 20 30 {}\n", p[0], p[1], p[2], p[3]).bytes());
                continue;
            }
            for v in &p[..3] {
                match (double, big) {
                    (true, true) => b.extend((*v as f64).to_be_bytes()),
                    (true, false) => b.extend((*v as f64).to_le_bytes()),
                    (false, true) => b.extend(v.to_be_bytes()),
                    (false, false) => b.extend(v.to_le_bytes()),
                }
            }
            b.extend([10, 20, 30]);
            b.extend(if big { p[3].to_be_bytes() } else { p[3].to_le_bytes() });
        }
        if format == "ascii" {
            b.extend(b"3 0 1 2\n");
        } else {
            b.push(3);
            for i in 0i32..3 {
                b.extend(if big { i.to_be_bytes() } else { i.to_le_bytes() });
            }
        }
        out.push((format!("{format}-{ty}.ply"), b));
    }
    out
}

/// Numbers as a KITTI calibration line prints them.
fn row(values: &[f64]) -> String {
    values.iter().map(|v| format!("{v:.6e}")).collect::<Vec<_>>().join(" ")
}

/// KITTI's camera matrices P0..P3 (rectified, the stereo baseline in the last column).
fn kitti_projections() -> Vec<[f64; 12]> {
    [0.0, -386.1448, 45.38225, -337.2877]
        .iter()
        .map(|&tx| [718.856, 0.0, 607.1928, tx, 0.0, 718.856, 185.2157, 0.0, 0.0, 0.0, 1.0, 0.0])
        .collect()
}

/// The LiDAR-to-camera axis change with a small lever arm: `[R t]` row-major.
const VELO_TO_CAM: [f64; 12] =
    [0.0, -1.0, 0.0, -0.004, 0.0, 0.0, -1.0, -0.076, 1.0, 0.0, 0.0, -0.27];

fn odometry_calib() -> String {
    let mut s: String = kitti_projections()
        .iter()
        .enumerate()
        .map(|(i, p)| format!("P{i}: {}\n", row(p)))
        .collect();
    s.push_str(&format!("Tr: {}\n", row(&VELO_TO_CAM)));
    s
}

fn object_calib() -> String {
    let mut s: String = kitti_projections()
        .iter()
        .enumerate()
        .map(|(i, p)| format!("P{i}: {}\n", row(p)))
        .collect();
    s.push_str(&format!("R0_rect: {}\n", row(&[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0])));
    s.push_str(&format!(
        "Tr_velo_to_cam: {}\nTr_imu_to_velo: {}\n",
        row(&VELO_TO_CAM),
        row(&[1.0, 0.0, 0.0, -0.8, 0.0, 1.0, 0.0, 0.3, 0.0, 0.0, 1.0, -0.9])
    ));
    s
}

fn plain_calib() -> String {
    format!("fx: 718.856\nfy: 718.856\ncx: 607.1928\ncy: 185.2157\nwidth: 1242\nheight: 375\ncam_from_lidar: {}\n", row(&VELO_TO_CAM))
}

fn raw_calib() -> (String, String) {
    let mut cam = String::from("calib_time: 09-Jan-2012 13:57:47\ncorner_dist: 9.950000e-02\n");
    let identity = row(&[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]);
    for (i, p) in kitti_projections().iter().enumerate() {
        cam.push_str(&format!(
            "S_0{i}: 1.392000e+03 5.120000e+02\nK_0{i}: {}\nD_0{i}: 0 0 0 0 0\n",
            row(&[p[0], 0.0, p[2], 0.0, p[5], p[6], 0.0, 0.0, 1.0])
        ));
        cam.push_str(&format!("R_0{i}: {identity}\nT_0{i}: 0 0 0\nS_rect_0{i}: 1.242000e+03 3.750000e+02\nR_rect_0{i}: {identity}\nP_rect_0{i}: {}\n", row(p)));
    }
    let r = [
        VELO_TO_CAM[0],
        VELO_TO_CAM[1],
        VELO_TO_CAM[2],
        VELO_TO_CAM[4],
        VELO_TO_CAM[5],
        VELO_TO_CAM[6],
        VELO_TO_CAM[8],
        VELO_TO_CAM[9],
        VELO_TO_CAM[10],
    ];
    let velo = format!(
        "calib_time: 15-Mar-2012 11:37:16\nR: {}\nT: {}\ndelta_f: 0 0\ndelta_c: 0 0\n",
        row(&r),
        row(&[VELO_TO_CAM[3], VELO_TO_CAM[7], VELO_TO_CAM[11]])
    );
    (cam, velo)
}

fn nuscenes_calib() -> String {
    let m = &VELO_TO_CAM;
    let lidar2cam = format!(
        "[[{}, {}, {}, {}], [{}, {}, {}, {}], [{}, {}, {}, {}], [0, 0, 0, 1]]",
        m[0], m[1], m[2], m[3], m[4], m[5], m[6], m[7], m[8], m[9], m[10], m[11]
    );
    let cam = |name: &str| {
        format!("\"{name}\": {{\"img_path\": \"samples/{name}/0001.jpg\", \"cam2img\": [[1266.4, 0.0, 816.3], [0.0, 1266.4, 491.5], [0.0, 0.0, 1.0]], \"lidar2cam\": {lidar2cam}}}")
    };
    format!(
        "{{\"lidar_path\": \"samples/LIDAR_TOP/0001.pcd.bin\", \"cameras\": {{{}, {}}}}}",
        cam("CAM_FRONT"),
        cam("CAM_BACK")
    )
}

/// PNG and JPEG images: RGB, grey, 16-bit, and one whose header announces far more pixels
/// than it holds.
fn images() -> Vec<(String, Vec<u8>)> {
    let rgb =
        image::RgbImage::from_fn(12, 8, |x, y| image::Rgb([(x * 20) as u8, (y * 30) as u8, 128]));
    let encode = |img: image::DynamicImage, format| {
        let mut out = Cursor::new(Vec::new());
        img.write_to(&mut out, format).expect("a small image encodes");
        out.into_inner()
    };
    let rgb = image::DynamicImage::ImageRgb8(rgb);
    vec![
        ("rgb.png".into(), encode(rgb.clone(), image::ImageFormat::Png)),
        (
            "grey.png".into(),
            encode(image::DynamicImage::ImageLuma8(rgb.to_luma8()), image::ImageFormat::Png),
        ),
        (
            "rgb16.png".into(),
            encode(image::DynamicImage::ImageRgb16(rgb.to_rgb16()), image::ImageFormat::Png),
        ),
        ("rgb.jpg".into(), encode(rgb.clone(), image::ImageFormat::Jpeg)),
        (
            "grey.jpg".into(),
            encode(image::DynamicImage::ImageLuma8(rgb.to_luma8()), image::ImageFormat::Jpeg),
        ),
        ("announcing.png".into(), vp2p_core::io::image::png_announcing(20_000, 20_000)),
    ]
}

fn small_png() -> Vec<u8> {
    images().remove(0).1
}

/// Dataset folders of every layout, each with one frame of small files.
fn datasets() -> Vec<(String, Vec<u8>)> {
    let (png, bin, odometry, object) = (small_png(), kitti_bin(), odometry_calib(), object_calib());
    let (cam, velo) = raw_calib();
    let nuscenes = nuscenes_calib();
    let nu_bin = nuscenes_bin();
    let drive = "2011_09_26_drive_0001_sync";
    let layouts: Vec<(&str, Vec<(String, &[u8])>)> = vec![
        (
            "odometry",
            vec![
                ("sequences/00/calib.txt".into(), odometry.as_bytes()),
                ("sequences/00/image_2/000000.png".into(), &png),
                ("sequences/00/velodyne/000000.bin".into(), &bin),
            ],
        ),
        (
            "raw",
            vec![
                ("calib_cam_to_cam.txt".into(), cam.as_bytes()),
                ("calib_velo_to_cam.txt".into(), velo.as_bytes()),
                (format!("{drive}/image_02/data/0000000000.png"), &png),
                (format!("{drive}/velodyne_points/data/0000000000.bin"), &bin),
            ],
        ),
        (
            "object",
            vec![
                ("training/calib/000000.txt".into(), object.as_bytes()),
                ("training/image_2/000000.png".into(), &png),
                ("training/velodyne/000000.bin".into(), &bin),
            ],
        ),
        (
            "nuscenes",
            vec![
                ("calib.json".into(), nuscenes.as_bytes()),
                ("samples/CAM_FRONT/0001.jpg".into(), &png),
                ("samples/LIDAR_TOP/0001.pcd.bin".into(), &nu_bin),
            ],
        ),
    ];
    layouts
        .into_iter()
        .map(|(name, files)| {
            let entries: Vec<(&str, &[u8])> = files.iter().map(|(p, c)| (p.as_str(), *c)).collect();
            (format!("{name}.tree"), tree::encode(&entries))
        })
        .collect()
}

/// A signature and metadata that fit the contract for the default pair and plan settings, in
/// `vp2p_fuzz::signature` form; and the same with a few keys dropped.
fn contracts() -> Vec<(String, Vec<u8>)> {
    let (pair, plan) = (PairOptions::default(), PlanOptions::default());
    let named =
        |name: &str, dtype: DType, shape: Vec<Dim>| TensorInfo { name: name.into(), dtype, shape };
    let n = || Dim::Symbolic("num_points".into());
    let mut inputs = vec![
        named(
            "image",
            DType::F32,
            vec![
                Dim::Fixed(1),
                Dim::Fixed(3),
                Dim::Fixed(pair.crop_height as u64),
                Dim::Fixed(pair.crop_width as u64),
            ],
        ),
        named("point_features", DType::F32, vec![n(), Dim::Fixed(7)]),
    ];
    for s in plan_input_specs(&plan) {
        inputs.push(named(
            &s.name,
            s.dtype.clone(),
            s.dims.iter().map(|d| d.map_or(Dim::Symbolic("m".into()), Dim::Fixed)).collect(),
        ));
    }
    let cells = (pair.crop_width / pair.grid_stride * (pair.crop_height / pair.grid_stride)) as u64;
    let outputs = vec![
        named("pixel_descriptors", DType::F32, vec![Dim::Fixed(cells), Dim::Fixed(32)]),
        named("pixel_scores", DType::F32, vec![Dim::Fixed(cells)]),
        named("point_descriptors", DType::F32, vec![n(), Dim::Symbolic(String::new())]),
        named("point_scores", DType::F32, vec![n()]),
    ];
    let metadata: BTreeMap<String, String> = [
        ("vp2p.plan_version", PLAN_VERSION.to_string()),
        ("vp2p.pair_options", pair_options_to_json(&pair).to_string()),
        ("vp2p.plan_options", serde_json::to_string(&plan).unwrap_or_default()),
        ("vp2p.descriptor_dim", "32".into()),
        ("vp2p.inference", InferenceSettings::default().to_json().to_string()),
        ("vp2p.ground_plane", "0.0,0.99,0.1,1.65".into()),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_string(), v))
    .collect();
    let good = (inputs, outputs, metadata);
    let mut partial = good.clone();
    partial.2.retain(|k, _| !k.contains("ground") && !k.contains("max_"));
    partial.0.truncate(3);
    vec![
        ("fitting.sig".into(), signature::encode(&good).into_bytes()),
        ("partial.sig".into(), signature::encode(&partial).into_bytes()),
    ]
}

/// A bench's pairs.csv: the header, records of each status, a quoted message, a torn tail.
fn pairs_csv() -> Vec<(String, Vec<u8>)> {
    let header = csv::header();
    let row = |model: &str, frame: &str, tail: &str| format!("{model},00,{frame},2,{tail}\n");
    let posed =
        row("default", "000000", "posed,0.41,1.2,1.1,120,800,3.1,20.5,4.2,110.0,5.1,22.0,0,162.9,");
    let nopose = row("default", "000001", "no_pose,,,,0,40,3.0,20.1,4.0,109.0,5.0,0,0,138.1,");
    let error = row(
        "oracle",
        "000002",
        "error,,,,0,0,0,0,0,0,0,0,0,0,\"cannot read: \"\"x.bin\"\", no such file\"",
    );
    vec![
        ("full.csv".into(), format!("{header}{posed}{nopose}{error}").into_bytes()),
        ("torn.csv".into(), format!("{header}{posed}default,00,000003,2,pos").into_bytes()),
        ("header.csv".into(), header.into_bytes()),
    ]
}

/// `plan_cost` inputs: every shape, a street-like spread of values, 20,000 points.
fn plan_clouds() -> Vec<(String, Vec<u8>)> {
    let values: Vec<u8> = (0..300)
        .flat_map(|i| [(i % 40) as f32 - 20.0, 1.7 - (i % 7) as f32 * 0.3, (i % 50) as f32])
        .flat_map(f32::to_le_bytes)
        .collect();
    (0u8..5)
        .map(|shape| {
            (
                format!("shape-{shape}.bin"),
                [&[shape][..], &20_000u16.to_le_bytes(), &values].concat(),
            )
        })
        .collect()
}

/// Recordings: the sample one in each chunk compression, and its messages alone (CDR).
fn recordings() -> Vec<(String, Vec<u8>)> {
    use vp2p_core::io::bag::write::{sample_recording, ChunkCompression};
    [
        ("zstd", ChunkCompression::Zstd),
        ("lz4", ChunkCompression::Lz4),
        ("none", ChunkCompression::None),
    ]
    .iter()
    .map(|(n, c)| (format!("{n}.mcap"), sample_recording(*c)))
    .collect()
}

fn cdr_messages() -> Vec<(String, Vec<u8>)> {
    use vp2p_core::io::bag::write::{sample_recording, ChunkCompression};
    let bytes = sample_recording(ChunkCompression::None);
    let bag = vp2p_core::io::bag::Bag::from_bytes(Path::new("sample.mcap"), bytes)
        .expect("the sample reads");
    let all: Vec<usize> = (0..bag.messages.len()).collect();
    let payloads = bag.payloads(&all).expect("the sample reads");
    payloads.into_iter().map(|(i, d)| (format!("message{i}.cdr"), d)).collect()
}

fn main() {
    let out = std::env::args().nth(1).unwrap_or_else(|| "target/fuzz/seeds".into());
    let (cam, velo) = raw_calib();
    let corpora: Vec<(&str, Vec<(String, Vec<u8>)>)> = vec![
        (
            "cloud_bin",
            vec![("kitti.bin".into(), kitti_bin()), ("nuscenes.pcd.bin".into(), nuscenes_bin())],
        ),
        ("cloud_pcd", pcds()),
        ("cloud_ply", plys()),
        (
            "calib_text",
            vec![
                ("odometry.txt".into(), odometry_calib().into_bytes()),
                ("object.txt".into(), object_calib().into_bytes()),
                ("plain.txt".into(), plain_calib().into_bytes()),
            ],
        ),
        (
            "calib_kitti_raw",
            vec![("raw.txt".into(), [cam.as_bytes(), b"\0", velo.as_bytes()].concat())],
        ),
        ("calib_nuscenes", vec![("calib.json".into(), nuscenes_calib().into_bytes())]),
        ("image", images()),
        ("dataset", datasets()),
        ("contract", contracts()),
        ("resume", pairs_csv()),
        ("plan_cost", plan_clouds()),
        ("bag", recordings()),
        ("cdr", cdr_messages()),
    ];
    for (target, seeds) in corpora {
        let dir = Path::new(&out).join(target);
        std::fs::create_dir_all(&dir).unwrap_or_else(|e| panic!("{}: {e}", dir.display()));
        for (name, bytes) in &seeds {
            std::fs::write(dir.join(name), bytes)
                .unwrap_or_else(|e| panic!("{}: {e}", dir.join(name).display()));
        }
        println!("{target}: {} seeds in {}", seeds.len(), dir.display());
    }
}
