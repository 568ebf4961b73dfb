//! A `sensor_msgs/CameraInfo` as a [`LensCamera`]: `K` checked ([`pinhole_from_k`]), `D` and
//! its model ([`Distortion::from_coefficients`]), the image size when it is given (0 x 0 means
//! unknown). Binning other than 1 (or 0, its default) is refused, as is a region of interest:
//! vp2p takes whole images. `R` and `P` (the rectified stereo camera) are not used: the images
//! are the raw camera's, which `K` and `D` describe.

use super::messages::CameraInfoMsg;
use crate::io::distortion::{pinhole_from_k, Distortion, LensCamera};

pub fn lens_camera(m: &CameraInfoMsg) -> Result<LensCamera, String> {
    let [fx, fy, cx, cy] = pinhole_from_k(&m.k)?;
    if m.binning_x > 1 || m.binning_y > 1 {
        return Err(format!(
            "binning {} x {}: vp2p takes unbinned images",
            m.binning_x, m.binning_y
        ));
    }
    let distortion = Distortion::from_coefficients(&m.distortion_model, &m.d)?;
    let image_size = match (m.width, m.height) {
        (0, 0) => None,
        (0, _) | (_, 0) => return Err(format!("image size {} x {}", m.width, m.height)),
        (w, h) => Some((w, h)),
    };
    Ok(LensCamera { fx, fy, cx, cy, image_size, distortion })
}

#[cfg(test)]
mod tests {
    use super::super::messages::Header;
    use super::*;

    fn info(model: &str, d: Vec<f64>, k: [f64; 9]) -> CameraInfoMsg {
        CameraInfoMsg {
            header: Header { sec: 0, nanosec: 0, frame_id: "cam".into() },
            height: 480,
            width: 640,
            distortion_model: model.into(),
            d,
            k,
            r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            p: [0.0; 12],
            binning_x: 0,
            binning_y: 0,
        }
    }
    const K: [f64; 9] = [500.0, 0.0, 320.0, 0.0, 505.0, 240.0, 0.0, 0.0, 1.0];

    #[test]
    fn reads_plumb_bob_and_equidistant() {
        let c = lens_camera(&info("plumb_bob", vec![-0.2, 0.05, 0.001, 0.002, 0.0], K)).unwrap();
        assert_eq!(
            (c.fx, c.fy, c.cx, c.cy, c.image_size),
            (500.0, 505.0, 320.0, 240.0, Some((640, 480)))
        );
        assert_eq!(
            c.distortion,
            Distortion::PlumbBob { k1: -0.2, k2: 0.05, p1: 0.001, p2: 0.002, k3: 0.0 }
        );
        let c = lens_camera(&info("equidistant", vec![0.1, 0.01, 0.0, 0.0], K)).unwrap();
        assert_eq!(c.distortion.name(), "equidistant");
        let c = lens_camera(&info("", vec![], K)).unwrap();
        assert!(c.distortion.is_none());
    }

    #[test]
    fn refuses_a_k_that_is_no_camera() {
        let mut k = K;
        k[0] = -500.0;
        let e = lens_camera(&info("plumb_bob", vec![], k)).unwrap_err();
        assert!(e.contains("not positive definite"), "{e}");
        assert!(lens_camera(&info("plumb_bob", vec![], [0.0; 9])).is_err());
        let mut m = info("plumb_bob", vec![], K);
        m.binning_x = 2;
        assert!(lens_camera(&m).unwrap_err().contains("binning"));
    }
}
