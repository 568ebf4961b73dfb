"""Decodes every message of a ROS 2 recording (MCAP) with mcap-ros2-support, independently of
vp2p, and writes what each holds as JSON lines (one a message, in file order):

    decode_mcap.py IN.mcap OUT.jsonl

Floating-point fields are written as their bit patterns. Pixels and points are summarised by
CRC-32s of their bytes: an Image's data as stored; a CompressedImage's data and its pixels
decoded to 8-bit RGB (Pillow); a PointCloud2's x, y, z and intensity read with NumPy through
the message's own field list (any type, byte order, point_step and row_step), points with a
non-finite coordinate dropped and counted, the rest as little-endian float32, x y z
interleaved.
"""

import io
import json
import struct
import sys
import zlib

import numpy as np
from PIL import Image
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

TYPES = {1: "i1", 2: "u1", 3: "i2", 4: "u2", 5: "i4", 6: "u4", 7: "f4", 8: "f8"}


def bits(values):
    """float64 values as their IEEE 754 bit patterns (exact in JSON, unlike decimals)."""
    return [struct.unpack("<Q", struct.pack("<d", v))[0] for v in values]


def crc(b):
    return zlib.crc32(bytes(b)) & 0xFFFFFFFF


def stamp(h):
    return h.stamp.sec * 10**9 + h.stamp.nanosec


def cloud(m):
    order = ">" if m.is_bigendian else "<"
    fields = {f.name: f for f in m.fields}
    names = [n for n in ("x", "y", "z") if n in fields]
    inten = "intensity" if "intensity" in fields else ("reflectivity" if "reflectivity" in fields else None)
    dtype = np.dtype({
        "names": names + ([inten] if inten else []),
        "formats": [order + TYPES[fields[n].datatype] for n in names + ([inten] if inten else [])],
        "offsets": [fields[n].offset for n in names + ([inten] if inten else [])],
        "itemsize": m.point_step,
    })
    data = bytes(m.data)
    rows = [np.frombuffer(data, dtype=dtype, count=m.width, offset=r * m.row_step) for r in range(m.height)]
    pts = np.concatenate(rows) if rows else np.zeros(0, dtype)
    xyz = np.stack([pts[n].astype(np.float32) for n in ("x", "y", "z")], axis=1)
    keep = np.isfinite(xyz).all(axis=1)
    i = pts[inten].astype(np.float32) if inten else np.zeros(len(pts), np.float32)
    i = np.where(np.isfinite(i), i, 0).astype("<f4")
    return {
        "points": int(keep.sum()), "dropped": int((~keep).sum()),
        "xyz_crc": crc(xyz[keep].astype("<f4").tobytes()), "intensity_crc": crc(i[keep].tobytes()),
        "frame_id": m.header.frame_id,
    }


def main(src, out):
    with open(src, "rb") as f, open(out, "w") as o:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for schema, channel, message, m in reader.iter_decoded_messages(log_time_order=False):
            rec = {"topic": channel.topic, "schema": schema.name, "log_time": message.log_time}
            if schema.name == "sensor_msgs/msg/Image":
                rec.update(stamp=stamp(m.header), width=m.width, height=m.height, encoding=m.encoding,
                           step=m.step, data_crc=crc(m.data))
            elif schema.name == "sensor_msgs/msg/CompressedImage":
                rgb = np.asarray(Image.open(io.BytesIO(bytes(m.data))).convert("RGB"))
                rec.update(stamp=stamp(m.header), format=m.format, data_crc=crc(m.data),
                           width=rgb.shape[1], height=rgb.shape[0], rgb_crc=crc(rgb.tobytes()))
            elif schema.name == "sensor_msgs/msg/PointCloud2":
                rec.update(stamp=stamp(m.header), **cloud(m))
            elif schema.name == "sensor_msgs/msg/CameraInfo":
                rec.update(stamp=stamp(m.header), width=m.width, height=m.height, model=m.distortion_model,
                           d=bits(m.d), k=bits(m.k))
            elif schema.name == "tf2_msgs/msg/TFMessage":
                rec.update(transforms=[{
                    "parent": t.header.frame_id, "child": t.child_frame_id,
                    "t": bits([t.transform.translation.x, t.transform.translation.y, t.transform.translation.z]),
                    "q": bits([t.transform.rotation.x, t.transform.rotation.y, t.transform.rotation.z, t.transform.rotation.w]),
                } for t in m.transforms])
            o.write(json.dumps(rec) + "\n")


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
