//! A frame's scene: the shapes around the ego vehicle with their materials, a BVH over them,
//! the ground plane, the lighting and the sensor pose. Both sensors cast rays into it.

use vp2p_core::Rigid3;

use crate::bvh::Bvh;
use crate::layout;
use crate::material::{Material, Surface, TexCoord};
use crate::objects::Objects;
use crate::shapes::{Ray, Shape, P3, V3};
use crate::street::{Lighting, Street, FRAME_PERIOD_S};
use crate::SceneOptions;

/// The Velodyne's height above the road when nothing else is said: KITTI's mounting, 1.73 m
/// (`LidarOptions::default`'s).
pub const DEFAULT_LIDAR_HEIGHT_M: f64 = 1.73;

/// Height of the open ground (grass, dirt) beyond the street: just below the road surface.
pub const GROUND_Z: f64 = -0.02;

/// Where a ray meets the scene.
#[derive(Clone, Copy, Debug)]
pub struct Hit {
    pub t: f64,
    pub point: P3,
    /// Unit normal, turned to face the ray's origin.
    pub normal: V3,
    pub surface: Surface,
    /// Index of the shape hit; `None` for the ground plane.
    pub shape: Option<u32>,
}

/// The world around one frame (world frame: z up, metres).
#[derive(Clone, Debug)]
pub struct Scene {
    pub shapes: Vec<Shape>,
    pub materials: Vec<Material>,
    bvh: Bvh,
    pub lighting: Lighting,
    /// Pose of the Velodyne in the world at this frame.
    pub world_from_velo: Rigid3,
}

impl Scene {
    pub fn new(objects: Objects, lighting: Lighting, world_from_velo: Rigid3) -> Scene {
        let (shapes, materials): (Vec<Shape>, Vec<Material>) = objects.into_iter().unzip();
        let bvh = Bvh::build(&shapes);
        Scene { shapes, materials, bvh, lighting, world_from_velo }
    }

    /// The scene of `frame` of a sequence (see [`Street::scene`]).
    pub fn generate(params: &SceneOptions, seed: u64, sequence: &str, frame: usize) -> Scene {
        Street::new(params, seed, sequence, frame + 1).scene(frame)
    }

    /// The nearest hit within `(tmin, tmax)`.
    pub fn intersect(&self, ray: &Ray, tmin: f64, tmax: f64) -> Option<Hit> {
        let t_ground =
            if ray.dir.z < -1e-12 { (GROUND_Z - ray.origin.z) / ray.dir.z } else { f64::INFINITY };
        let limit = if t_ground > tmin { tmax.min(t_ground) } else { tmax };
        if let Some((i, h)) = self.bvh.intersect(&self.shapes, ray, tmin, limit) {
            let point = ray.origin + ray.dir * h.t;
            let shape = &self.shapes[i as usize];
            let half = match *shape {
                Shape::Box { half, .. } => half,
                Shape::Cylinder { length, radius, .. } => V3::new(length, radius, 0.0),
                Shape::Ellipsoid { radii, .. } => radii,
            };
            let tc = TexCoord { world: point, local: h.local, local_normal: h.local_normal, half };
            let surface = self.materials[i as usize].surface(&tc);
            let normal = if h.normal.dot(&ray.dir) > 0.0 { -h.normal } else { h.normal };
            return Some(Hit { t: h.t, point, normal, surface, shape: Some(i) });
        }
        if t_ground > tmin && t_ground < tmax {
            let point = ray.origin + ray.dir * t_ground;
            let tc =
                TexCoord { world: point, local: point, local_normal: V3::z(), half: V3::zeros() };
            let surface = Material::Terrain.surface(&tc);
            return Some(Hit { t: t_ground, point, normal: V3::z(), surface, shape: None });
        }
        None
    }

    /// Whether anything blocks the ray within `(tmin, tmax)` (the ground included).
    pub fn occluded(&self, ray: &Ray, tmin: f64, tmax: f64) -> bool {
        if ray.dir.z < -1e-12 && (GROUND_Z - ray.origin.z) / ray.dir.z < tmax {
            return true;
        }
        self.bvh.occluded(&self.shapes, ray, tmin, tmax)
    }

    /// Distance from `p` to the nearest surface of the scene (shapes and ground), by brute force.
    pub fn surface_distance(&self, p: &P3) -> f64 {
        self.shapes.iter().map(|s| s.surface_distance(p)).fold((p.z - GROUND_Z).abs(), f64::min)
    }
}

impl Street {
    /// The scene of `frame`: the blocks within the scene radius of the ego vehicle and the
    /// traffic at the frame's time, the Velodyne mounted `lidar_height_m` above the road.
    pub fn scene_with_height(&self, frame: usize, lidar_height_m: f64) -> Scene {
        let s = self.ego_s(frame);
        let r = self.params.radius_m;
        let l = self.params.block_m;
        let mut objects = Objects::new();
        let (b0, b1) = (((s - r) / l).floor() as i64, ((s + r) / l).floor() as i64);
        for b in b0..=b1 {
            layout::block(&mut objects, self, b);
        }
        layout::traffic(&mut objects, self, frame as f64 * FRAME_PERIOD_S, s, r);
        Scene::new(objects, self.lighting, self.world_from_velo(frame, lidar_height_m))
    }

    /// The scene of `frame` with the default Velodyne mounting height.
    pub fn scene(&self, frame: usize) -> Scene {
        self.scene_with_height(frame, DEFAULT_LIDAR_HEIGHT_M)
    }
}
