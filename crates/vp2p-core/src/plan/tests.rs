//! Invariants of the whole plan on generated clouds.

use super::*;
use crate::rng::Rng;

/// A street-like cloud: a ground plane, two walls and scattered clutter, `n` points.
fn street(n: usize, seed: u64) -> Vec<[f32; 3]> {
    let mut rng = Rng::new(seed);
    let mut u = |lo: f64, hi: f64| rng.uniform_in(lo, hi) as f32;
    (0..n)
        .map(|i| match i % 4 {
            0 | 1 => [u(-20.0, 20.0), 1.7 + u(-0.02, 0.02), u(0.0, 40.0)],
            2 => [if i % 8 == 2 { -8.0 } else { 8.0 } + u(-0.03, 0.03), u(-6.0, 1.7), u(0.0, 40.0)],
            _ => [u(-20.0, 20.0), u(-3.0, 1.7), u(0.0, 40.0)],
        })
        .collect()
}

fn small_opts() -> PlanOptions {
    PlanOptions {
        sa1_centers: 128,
        sa1_neighbors: 16,
        sa2_centers: 32,
        sa2_neighbors: 8,
        attention_neighbors: 4,
        ..Default::default()
    }
}

#[test]
fn every_index_in_range_and_shapes_as_specified() {
    let pts = street(5000, 1);
    let opts = small_opts();
    let plan = build_plan(&pts, &opts).unwrap();
    let arrays = plan.arrays();
    let names: Vec<String> = arrays.iter().map(|a| a.name.clone()).collect();
    assert_eq!(names, GeometryPlan::array_names(&opts));
    let v: Vec<usize> = plan.levels.iter().map(|l| l.len()).collect();
    assert!(v.windows(2).all(|w| w[1] <= w[0] && w[1] > 0), "{v:?}");
    let (n, m1, m2) = (pts.len(), 128usize, 32usize);
    for a in &arrays {
        let len: usize = a.shape.iter().product();
        let bound = |name: &str| -> usize {
            // The largest index (inclusive) each array may hold.
            let lvl = |s: &str| s[1..].split('_').next().unwrap().parse::<usize>().unwrap();
            if name.ends_with("_point_index")
                || name.ends_with("_neighbors")
                || name.ends_with("_trilinear_index")
            {
                v[lvl(name)]
            } else if name.ends_with("_point_order") {
                n - 1
            } else if name.ends_with("_segment_offsets") {
                n
            } else if name.ends_with("_kmap_in") || name.ends_with("_kmap_out") {
                v[lvl(name)] - 1
            } else if name.ends_with("_kmap_offsets") {
                v[lvl(name)] * 27
            } else if let Some(rest) = name.strip_prefix("down") {
                let l: usize = rest.split('_').next().unwrap().parse().unwrap();
                if name.ends_with("_parent") {
                    v[l + 1] - 1
                } else if name.ends_with("_slot") {
                    7
                } else {
                    v[l]
                }
            } else if name == "sa1_centers" || name == "sa1_groups" {
                n - 1
            } else if name == "attn1_knn"
                || name == "sa2_centers"
                || name == "sa2_groups"
                || name == "fp1_index"
            {
                m1 - 1
            } else {
                m2 - 1
            }
        };
        match &a.data {
            ArrayData::I64(d) => {
                assert_eq!(d.len(), len, "{}", a.name);
                let b = bound(&a.name) as i64;
                assert!(d.iter().all(|&i| (0..=b).contains(&i)), "{} out of [0, {b}]", a.name);
            }
            ArrayData::F32(d) => {
                assert_eq!(d.len(), len, "{}", a.name);
                assert!(d.iter().all(|w| (0.0..=1.0 + 1e-6).contains(w)), "{}", a.name);
            }
        }
    }
}

#[test]
fn neighbor_tables_symmetric_and_kernel_maps_match() {
    // Enough points for several of build_level's parallel chunks at level 0.
    let plan = build_plan(&street(9000, 2), &small_opts()).unwrap();
    for lvl in &plan.levels {
        let v = lvl.len() as i64;
        for o in 0..lvl.len() {
            assert_eq!(
                lvl.neighbors[o * 27 + 13],
                o as i64,
                "the centre offset is the voxel itself"
            );
            for k in 0..27 {
                let i = lvl.neighbors[o * 27 + k];
                if i != v {
                    assert_eq!(lvl.neighbors[i as usize * 27 + 26 - k], o as i64);
                    let d = neighbor_offset(k);
                    let (a, b) = (lvl.coords[o], lvl.coords[i as usize]);
                    assert_eq!([b[0] - a[0], b[1] - a[1], b[2] - a[2]], d);
                }
            }
        }
        // Complete: every occupied neighbour is found (the table against a map of the voxels).
        let at: std::collections::HashMap<[i32; 3], i64> =
            lvl.coords.iter().enumerate().map(|(i, &c)| (c, i as i64)).collect();
        for (o, c) in lvl.coords.iter().enumerate() {
            for k in 0..27 {
                let d = neighbor_offset(k);
                let want = at.get(&[c[0] + d[0], c[1] + d[1], c[2] + d[2]]).copied().unwrap_or(v);
                assert_eq!(lvl.neighbors[o * 27 + k], want, "voxel {o}, offset {k}");
            }
        }
        for k in 0..27 {
            let outs =
                &lvl.kmap_out[lvl.kmap_offsets[k] as usize..lvl.kmap_offsets[k + 1] as usize];
            assert!(
                outs.windows(2).all(|w| w[0] < w[1]),
                "offset {k}: pairs sorted by output voxel"
            );
        }
        // Kernel maps list exactly the existing pairs, grouped by offset.
        let existing = lvl.neighbors.iter().filter(|&&i| i != v).count();
        assert_eq!(lvl.kmap_offsets[27] as usize, existing);
        for k in 0..27 {
            for p in lvl.kmap_offsets[k] as usize..lvl.kmap_offsets[k + 1] as usize {
                assert_eq!(lvl.neighbors[lvl.kmap_out[p] as usize * 27 + k], lvl.kmap_in[p]);
            }
        }
    }
}

#[test]
fn coarsening_consistent_across_levels() {
    let pts = street(4000, 3);
    let plan = build_plan(&pts, &small_opts()).unwrap();
    for (l, d) in plan.down.iter().enumerate() {
        let (fine, coarse) = (&plan.levels[l], &plan.levels[l + 1]);
        for (f, c) in fine.coords.iter().enumerate() {
            let p = d.parent[f] as usize;
            assert_eq!(
                coarse.coords[p],
                [c[0].div_euclid(2), c[1].div_euclid(2), c[2].div_euclid(2)]
            );
            assert_eq!(d.children[p * 8 + d.slot[f] as usize], f as i64);
        }
        let filled = d.children.iter().filter(|&&c| c != fine.len() as i64).count();
        assert_eq!(filled, fine.len(), "every fine voxel is exactly one child");
        assert!((coarse.voxel_size_m - 2.0 * fine.voxel_size_m).abs() < 1e-7);
        // Point assignment follows the parents.
        for (i, p) in pts.iter().enumerate() {
            let pv = plan.point_voxels[l + 1].point_index[i] as usize;
            assert_eq!(pv as i64, d.parent[plan.point_voxels[l].point_index[i] as usize]);
            let s = coarse.voxel_size_m;
            let key =
                [(p[0] / s).floor() as i32, (p[1] / s).floor() as i32, (p[2] / s).floor() as i32];
            assert_eq!(coarse.coords[pv], key);
        }
    }
}

#[test]
fn scatter_mean_by_segments_equals_a_direct_mean() {
    let pts = street(3000, 4);
    let plan = build_plan(&pts, &small_opts()).unwrap();
    for (l, pv) in plan.point_voxels.iter().enumerate() {
        let v = plan.levels[l].len();
        // Feature: the x coordinate. Direct mean per voxel vs the cumulative-sum segments.
        let mut sum = vec![0f64; v];
        let mut cnt = vec![0f64; v];
        for (i, &vi) in pv.point_index.iter().enumerate() {
            sum[vi as usize] += pts[i][0] as f64;
            cnt[vi as usize] += 1.0;
        }
        let mut cumsum = vec![0f64; pts.len() + 1];
        for (j, &i) in pv.point_order.iter().enumerate() {
            cumsum[j + 1] = cumsum[j] + pts[i as usize][0] as f64;
        }
        for vi in 0..v {
            let (a, b) = (pv.segment_offsets[vi] as usize, pv.segment_offsets[vi + 1] as usize);
            assert!(b > a, "every voxel holds a point");
            let seg = (cumsum[b] - cumsum[a]) / (b - a) as f64;
            assert!((seg - sum[vi] / cnt[vi]).abs() < 1e-6);
            assert!(pv.point_order[a..b].iter().all(|&i| pv.point_index[i as usize] == vi as i64));
        }
    }
}

#[test]
fn trilinear_reproduces_linear_fields_and_handles_missing_corners() {
    // A dense block of voxels: interior points have all 8 corners.
    let mut pts = Vec::new();
    let mut rng = Rng::new(6);
    for _ in 0..4000 {
        pts.push([
            rng.uniform_in(0.0, 0.5) as f32,
            rng.uniform_in(0.0, 0.5) as f32,
            rng.uniform_in(0.0, 0.5) as f32,
        ]);
    }
    pts.push([5.0, 5.0, 5.0]); // isolated: only its own voxel
    let opts = PlanOptions { levels: 2, trilinear_levels: vec![0, 1], ..small_opts() };
    let plan = build_plan(&pts, &opts).unwrap();
    for t in &plan.trilinear {
        let lvl = &plan.levels[t.level];
        let s = lvl.voxel_size_m as f64;
        let field = |c: &[i32; 3]| {
            2.0 * (c[0] as f64 + 0.5) * s - 3.0 * (c[1] as f64 + 0.5) * s
                + 0.5 * (c[2] as f64 + 0.5) * s
                + 1.0
        };
        let mut full = 0;
        for (i, p) in pts.iter().enumerate() {
            let idx = &t.index[i * 8..i * 8 + 8];
            let w = &t.weight[i * 8..i * 8 + 8];
            assert!((w.iter().sum::<f32>() - 1.0).abs() < 1e-5);
            for j in 0..8 {
                if idx[j] == lvl.len() as i64 {
                    assert_eq!(w[j], 0.0);
                }
            }
            if idx.iter().all(|&c| c < lvl.len() as i64) {
                full += 1;
                let interp: f64 =
                    (0..8).map(|j| w[j] as f64 * field(&lvl.coords[idx[j] as usize])).sum();
                let exact = 2.0 * p[0] as f64 - 3.0 * p[1] as f64 + 0.5 * p[2] as f64 + 1.0;
                assert!((interp - exact).abs() < 1e-4, "{interp} vs {exact}");
            }
        }
        assert!(full > 1000, "level {}: {full} points with all corners", t.level);
        let iso = pts.len() - 1;
        let own = plan.point_voxels[t.level].point_index[iso];
        let wi = &t.weight[iso * 8..iso * 8 + 8];
        let ii = &t.index[iso * 8..iso * 8 + 8];
        let j = ii.iter().position(|&c| c == own).unwrap();
        assert!((wi[j] - 1.0).abs() < 1e-6, "an isolated point takes its own voxel's feature");
    }
}

#[test]
fn same_input_gives_an_identical_plan_and_bad_input_an_error() {
    let pts = street(3000, 7);
    let a = build_plan(&pts, &small_opts()).unwrap();
    let b = build_plan(&pts, &small_opts()).unwrap();
    assert_eq!(a, b);
    let bytes = |p: &GeometryPlan| -> Vec<u8> {
        p.arrays()
            .iter()
            .flat_map(|a| match &a.data {
                ArrayData::I64(d) => d.iter().flat_map(|v| v.to_le_bytes()).collect::<Vec<_>>(),
                ArrayData::F32(d) => d.iter().flat_map(|v| v.to_le_bytes()).collect::<Vec<_>>(),
            })
            .collect()
    };
    assert_eq!(bytes(&a), bytes(&b));
    assert!(build_plan(&[], &small_opts()).is_err());
    assert!(build_plan(&[[0.0, f32::NAN, 0.0]], &small_opts()).is_err());
    assert!(build_plan(&[[1e6, 0.0, 0.0]], &small_opts()).is_err());
    assert!(build_plan(&pts, &PlanOptions { trilinear_levels: vec![9], ..small_opts() }).is_err());
    // Fewer points than centres still gives full-size arrays.
    let tiny = build_plan(&pts[..10], &small_opts()).unwrap();
    assert_eq!(tiny.sa1_centers.len(), 128);
}

/// 114,000 points on one line from x = 2 m to 9,990 m once hung the plan (its neighbour grid
/// had millions of empty cells and scanned rows outside itself); the same line from 2 to 50 m
/// took seconds. Every degenerate shape must build a plan in a time of the order of a street's
/// (milliseconds in release; the bound is generous so that a loaded machine does not fail it).
#[test]
fn degenerate_clouds_plan_quickly() {
    let n = 114_000;
    let t = |i: usize| i as f32 / (n - 1) as f32;
    let clouds: Vec<(&str, Vec<[f32; 3]>)> = vec![
        ("collinear 2..9990 m", (0..n).map(|i| [2.0 + 9988.0 * t(i), 0.0, 0.0]).collect()),
        ("collinear 2..50 m", (0..n).map(|i| [2.0 + 48.0 * t(i), 0.0, 0.0]).collect()),
        ("collinear along z", (0..n).map(|i| [0.0, 1.0, 2.0 + 9988.0 * t(i)]).collect()),
        ("vertical", (0..n).map(|i| [1.0, -100.0 * t(i), 5.0]).collect()),
        (
            "one voxel",
            (0..n)
                .map(|i| {
                    [1.0 + 0.04 * t(i), 1.0 + 0.04 * t((i * 31) % n), 1.0 + 0.04 * t((i * 97) % n)]
                })
                .collect(),
        ),
        (
            "coplanar wall",
            (0..n).map(|i| [3.0, -20.0 * t((i * 53) % n), 2.0 + 60.0 * t(i)]).collect(),
        ),
        // All in a 70 micrometre spot, and all exactly one point (a scan of one return,
        // duplicated by the pair protocol's sampling): every neighbour ties.
        (
            "one spot",
            (0..n).map(|i| [1.0 + 7e-5 * t(i), 1.0 + 7e-5 * t((i * 31) % n), 1.0]).collect(),
        ),
        ("one point", vec![[1.0, 2.0, 0.5]; n]),
        // A few hundred distinct points in that spot, each repeated (what the fuzzer found).
        (
            "repeated points in one spot",
            (0..n)
                .map(|i| {
                    [
                        1.0 + 1e-6 * ((i * 7) % 70) as f32,
                        1.0 + 1e-6 * ((i * 13) % 70) as f32,
                        1.0 + 1e-6 * ((i * 3) % 70) as f32,
                    ]
                })
                .collect(),
        ),
    ];
    let street_ms = {
        let pts = street(n, 3);
        let start = std::time::Instant::now();
        build_plan(&pts, &PlanOptions::default()).unwrap();
        start.elapsed().as_secs_f64() * 1e3
    };
    for (name, pts) in clouds {
        let start = std::time::Instant::now();
        let plan = build_plan(&pts, &PlanOptions::default()).unwrap();
        let ms = start.elapsed().as_secs_f64() * 1e3;
        eprintln!("{name}: {ms:.0} ms (a street: {street_ms:.0} ms)");
        assert_eq!(plan.sa1_groups.len(), 1024 * 64, "{name}");
        assert!(
            ms < 10_000.0_f64.max(20.0 * street_ms),
            "{name}: plan took {ms:.0} ms (a street: {street_ms:.0} ms)"
        );
    }
}
