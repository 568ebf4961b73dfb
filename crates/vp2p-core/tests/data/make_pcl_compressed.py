"""Writes pcl_compressed.pcd (DATA binary_compressed) and pcl_compressed_ascii.pcd (the same
cloud, DATA ascii) as PCL lays them out: fields x y z rgb ring intensity timestamp descriptor
(COUNT 3), the compressed block structure-of-arrays, LZF by liblzf through python-lzf (an
encoder independent of the reader's). Run: python3 -m venv V && V/bin/pip install
python-lzf==0.2.6 && V/bin/python make_pcl_compressed.py (from this folder)."""
import struct

import lzf

N = 50
FIELDS = [  # name, PCD TYPE, SIZE, COUNT, struct code
    ("x", "F", 4, 1, "f"),
    ("y", "F", 4, 1, "f"),
    ("z", "F", 4, 1, "f"),
    ("rgb", "F", 4, 1, "f"),
    ("ring", "U", 2, 1, "H"),
    ("intensity", "F", 4, 1, "f"),
    ("timestamp", "F", 8, 1, "d"),
    ("descriptor", "F", 4, 3, "f"),
]


def point(i):
    rgb = struct.unpack("<f", struct.pack("<I", 0x00FF8000 | i))[0]  # PCL's packed colour
    return {
        "x": [i * 0.25],
        "y": [2.0],
        "z": [-1.0 + (i % 5) * 0.5],
        "rgb": [rgb],
        "ring": [i % 16],
        "intensity": [float(i % 7)],
        "timestamp": [1.6e9 + i * 1e-5],
        "descriptor": [0.5, 0.5, float(i % 2)],
    }


def header(data):
    col = lambda k: " ".join(str(f[k]) for f in FIELDS)
    return (
        "# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\n"
        f"FIELDS {col(0)}\nSIZE {col(2)}\nTYPE {col(1)}\nCOUNT {col(3)}\n"
        f"WIDTH {N}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {N}\nDATA {data}\n"
    ).encode()


points = [point(i) for i in range(N)]
soa = b"".join(struct.pack("<" + code * count, *p[name]) for name, _, _, count, code in FIELDS for p in points)
packed = lzf.compress(soa)
assert packed is not None and len(packed) < len(soa)
with open("pcl_compressed.pcd", "wb") as f:
    f.write(header("binary_compressed") + struct.pack("<II", len(packed), len(soa)) + packed)
with open("pcl_compressed_ascii.pcd", "wb") as f:
    f.write(header("ascii"))
    for p in points:
        f.write((" ".join(repr(float(v)) if code != "H" else str(v) for name, _, _, _, code in FIELDS for v in p[name]) + "\n").encode())
