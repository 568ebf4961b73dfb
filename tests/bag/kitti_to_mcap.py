"""Writes a KITTI raw drive as a ROS 2 recording (MCAP) with the mcap-ros2-support writer.

    kitti_to_mcap.py DATE_FOLDER DRIVE_FOLDER OUT.mcap

Topics (what kitti2bag-style converters write):
  /kitti/camera_color_left/image_raw             sensor_msgs/msg/Image, rgb8 (image_02 decoded)
  /kitti/camera_color_left/image_raw/compressed  sensor_msgs/msg/CompressedImage, the PNG as is
  /kitti/camera_color_left/camera_info           sensor_msgs/msg/CameraInfo, K from P_rect_02
  /kitti/velo/pointcloud                         sensor_msgs/msg/PointCloud2, float32 x y z intensity
  /tf_static                                     tf2_msgs/msg/TFMessage, camera <- velodyne

The drive has no time stamps here, so they are made: frame k at 10 Hz, the scan 1 to 9 ms after
its image (varying), logged 2 ms after its stamp; one extra image 1 s before the first scan
(a copy of frame 0's) has no scan within any usual tolerance.
"""

import sys
from pathlib import Path

import numpy as np
from PIL import Image
from mcap.writer import CompressionType
from mcap_ros2.writer import Writer

SEP = "=" * 80 + "\n"
TIME = "MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n"
HEADER = "MSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n"
DEFS = {
    "sensor_msgs/msg/Image": "std_msgs/Header header\nuint32 height\nuint32 width\nstring encoding\n"
    "uint8 is_bigendian\nuint32 step\nuint8[] data\n" + SEP + HEADER + SEP + TIME,
    "sensor_msgs/msg/CompressedImage": "std_msgs/Header header\nstring format\nuint8[] data\n"
    + SEP + HEADER + SEP + TIME,
    "sensor_msgs/msg/PointCloud2": "std_msgs/Header header\nuint32 height\nuint32 width\n"
    "PointField[] fields\nbool is_bigendian\nuint32 point_step\nuint32 row_step\nuint8[] data\n"
    "bool is_dense\n" + SEP + HEADER + SEP + TIME + SEP
    + "MSG: sensor_msgs/PointField\nuint8 INT8=1\nuint8 UINT8=2\nuint8 INT16=3\nuint8 UINT16=4\n"
    "uint8 INT32=5\nuint8 UINT32=6\nuint8 FLOAT32=7\nuint8 FLOAT64=8\nstring name\nuint32 offset\n"
    "uint8 datatype\nuint32 count\n",
    "sensor_msgs/msg/CameraInfo": "std_msgs/Header header\nuint32 height\nuint32 width\n"
    "string distortion_model\nfloat64[] d\nfloat64[9] k\nfloat64[9] r\nfloat64[12] p\n"
    "uint32 binning_x\nuint32 binning_y\nRegionOfInterest roi\n" + SEP + HEADER + SEP + TIME + SEP
    + "MSG: sensor_msgs/RegionOfInterest\nuint32 x_offset\nuint32 y_offset\nuint32 height\n"
    "uint32 width\nbool do_rectify\n",
    "tf2_msgs/msg/TFMessage": "geometry_msgs/TransformStamped[] transforms\n" + SEP
    + "MSG: geometry_msgs/TransformStamped\nstd_msgs/Header header\nstring child_frame_id\n"
    "Transform transform\n" + SEP + HEADER + SEP + TIME + SEP
    + "MSG: geometry_msgs/Transform\nVector3 translation\nQuaternion rotation\n" + SEP
    + "MSG: geometry_msgs/Vector3\nfloat64 x\nfloat64 y\nfloat64 z\n" + SEP
    + "MSG: geometry_msgs/Quaternion\nfloat64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n",
}
T0 = 1_317_000_000 * 10**9
CAM = "camera_color_left"
VELO = "velo_link"


def read_calib(path):
    out = {}
    for line in Path(path).read_text().splitlines():
        key, _, value = line.partition(":")
        try:
            out[key.strip()] = np.array([float(x) for x in value.split()])
        except ValueError:
            pass
    return out


def header(t, frame):
    return {"stamp": {"sec": t // 10**9, "nanosec": t % 10**9}, "frame_id": frame}


def quaternion_xyzw(r):
    """The unit quaternion of rotation matrix r (Shepperd's method)."""
    t = np.trace(r)
    if t > 0:
        s = np.sqrt(t + 1.0) * 2
        return [(r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s, 0.25 * s]
    i = int(np.argmax(np.diag(r)))
    j, k = (i + 1) % 3, (i + 2) % 3
    s = np.sqrt(1.0 + r[i, i] - r[j, j] - r[k, k]) * 2
    q = [0.0, 0.0, 0.0, 0.0]
    q[i] = 0.25 * s
    q[j] = (r[j, i] + r[i, j]) / s
    q[k] = (r[k, i] + r[i, k]) / s
    q[3] = (r[k, j] - r[j, k]) / s
    return q


def main(date_dir, drive_dir, out):
    date_dir, drive_dir = Path(date_dir), Path(drive_dir)
    c2c = read_calib(date_dir / "calib_cam_to_cam.txt")
    v2c = read_calib(date_dir / "calib_velo_to_cam.txt")
    p = c2c["P_rect_02"].reshape(3, 4)
    k = p[:, :3]
    w, h = (int(x) for x in c2c["S_rect_02"])
    # cam_from_velo = T(K^-1 P[:,3]) * R_rect_00 * [R T], as the KITTI raw layout composes it.
    rect = np.eye(4)
    rect[:3, :3] = c2c["R_rect_00"].reshape(3, 3)
    velo = np.eye(4)
    velo[:3, :3] = v2c["R"].reshape(3, 3)
    velo[:3, 3] = v2c["T"]
    base = np.eye(4)
    base[:3, 3] = np.linalg.solve(k, p[:, 3])
    m = base @ rect @ velo
    u, _, vt = np.linalg.svd(m[:3, :3])
    rot = u @ vt

    images = sorted((drive_dir / "image_02" / "data").glob("*.png"))
    scans = sorted((drive_dir / "velodyne_points" / "data").glob("*.bin"))
    assert images and len(images) == len(scans), (len(images), len(scans))
    writer = Writer(open(out, "wb"), compression=CompressionType.ZSTD)
    schemas = {name: writer.register_msgdef(name, text) for name, text in DEFS.items()}

    info = {
        "header": header(T0, CAM), "height": h, "width": w, "distortion_model": "plumb_bob",
        "d": [0.0] * 5, "k": k.flatten().tolist(), "r": np.eye(3).flatten().tolist(),
        "p": p.flatten().tolist(), "binning_x": 0, "binning_y": 0,
        "roi": {"x_offset": 0, "y_offset": 0, "height": 0, "width": 0, "do_rectify": False},
    }
    writer.write_message("/kitti/camera_color_left/camera_info", schemas["sensor_msgs/msg/CameraInfo"], info, log_time=T0)
    x, y, z = m[:3, 3]
    qx, qy, qz, qw = quaternion_xyzw(rot)
    tf = {"transforms": [{
        "header": header(T0, CAM), "child_frame_id": VELO,
        "transform": {"translation": {"x": x, "y": y, "z": z}, "rotation": {"x": qx, "y": qy, "z": qz, "w": qw}},
    }]}
    writer.write_message("/tf_static", schemas["tf2_msgs/msg/TFMessage"], tf, log_time=T0)

    def write_image(t, png):
        rgb = np.asarray(Image.open(png).convert("RGB"))
        msg = {"header": header(t, CAM), "height": rgb.shape[0], "width": rgb.shape[1], "encoding": "rgb8",
               "is_bigendian": 0, "step": rgb.shape[1] * 3, "data": rgb.tobytes()}
        writer.write_message("/kitti/camera_color_left/image_raw", schemas["sensor_msgs/msg/Image"], msg, log_time=t + 2_000_000)
        msg = {"header": header(t, CAM), "format": "png", "data": png.read_bytes()}
        writer.write_message("/kitti/camera_color_left/image_raw/compressed", schemas["sensor_msgs/msg/CompressedImage"], msg,
                             log_time=t + 2_000_000)

    write_image(T0 - 1_000_000_000, images[0])
    fields = [{"name": n, "offset": 4 * i, "datatype": 7, "count": 1} for i, n in enumerate("xyz")]
    fields.append({"name": "intensity", "offset": 12, "datatype": 7, "count": 1})
    for i, (png, scan) in enumerate(zip(images, scans)):
        t = T0 + i * 100_000_000
        write_image(t, png)
        data = scan.read_bytes()
        n = len(data) // 16
        ts = t + (1 + (i * 7) % 9) * 1_000_000
        msg = {"header": header(ts, VELO), "height": 1, "width": n, "fields": fields, "is_bigendian": False,
               "point_step": 16, "row_step": 16 * n, "data": data, "is_dense": True}
        writer.write_message("/kitti/velo/pointcloud", schemas["sensor_msgs/msg/PointCloud2"], msg, log_time=ts + 2_000_000)
    writer.finish()


if __name__ == "__main__":
    main(*sys.argv[1:4])
