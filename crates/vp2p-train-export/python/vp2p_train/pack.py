"""``vp2p-train pack`` / ``unpack``: real training frames in a few tens of megabytes, for a
machine that the frames cannot reach otherwise (a remote GPU host or a cluster job, to which
they are copied with the working tree), and back into a dataset folder there.

Pack: every frame of each KITTI dataset source (raw, odometry or object: one calibration for
all of a source's frames, checked, since they come back as one sequence) and every camera of
``data.cameras`` that it has, one file per frame (``NNNNNN.npz.xz``: an ``.npz`` compressed
with LZMA):
- the scan voxel-downsampled in the LiDAR frame (``voxel_m``, the pair protocol's 0.1 m: the
  centroid of each voxel's points and their mean intensity), coordinates rounded to 1 cm in
  int16 (points beyond 327 m dropped), sorted (z, x, y) and stored as differences from the
  previous point (int16, wrapping), intensity to 1/255 in uint8;
- per camera the image as JPEG (``jpeg_quality``), the intrinsics and ``cam_from_lidar``.
About 140 kB a KITTI scan and 80 kB an image at quality 80: drive A and drive 0009 (129 scans,
180 images) take about 34 MB. What the pair protocol makes of a packed frame differs from the
original by the JPEG error and by the second voxel downsampling (in the camera frame, on the
packed centroids), which merges a few of the voxels (``test_pack``).

Unpack: each source as a KITTI odometry folder, ``OUT/NAME/sequences/00`` with ``calib.txt``
(``Tr`` the first camera's ``cam_from_lidar``, ``P_c = K_c [I | t_c - t_first]``: the cameras
share one rotation, as KITTI's rectified ones do), ``image_C/NNNNNN.png`` (the JPEG bytes:
vp2p-core decodes by content) and ``velodyne/NNNNNN.bin``; it returns the ``--data`` string of
those folders.
"""

from __future__ import annotations

import io
import json
import lzma
import zipfile
from pathlib import Path

import numpy as np

from .config import Config
from .data import SYNTHETIC, FrameSource, parse_named_sources

FORMAT = "vp2p-train pack 1"
CM_LIMIT = 32767  # int16 centimetres


def voxel_centroids(cloud: np.ndarray, voxel_m: float) -> np.ndarray:
    """``[M x 4]`` (x, y, z, intensity) to one row per occupied voxel of side ``voxel_m``: the
    mean of its points, in the order of the voxels' first points."""
    keys = np.floor(cloud[:, :3].astype(np.float64) / voxel_m).astype(np.int64)
    _, first, inverse = np.unique(keys, axis=0, return_index=True, return_inverse=True)
    inverse = inverse.reshape(-1)
    sums = np.zeros((len(first), 4))
    np.add.at(sums, inverse, cloud.astype(np.float64))
    centroids = sums / np.bincount(inverse, minlength=len(first))[:, None]
    return centroids[np.argsort(first, kind="stable")]


def _jpeg(image: np.ndarray, quality: int) -> np.ndarray:
    from PIL import Image

    out = io.BytesIO()
    Image.fromarray(image).save(out, "JPEG", quality=quality)
    return np.frombuffer(out.getvalue(), dtype=np.uint8)


def pack(cfg: Config, data: str, out: Path, voxel_m: float = 0.1, jpeg_quality: int = 80, progress=None) -> dict:
    """Writes the frames of ``data``'s dataset sources (``synthetic`` is left out: it is made
    wherever the trainer runs) into the new folder ``out``; returns the manifest."""
    if out.exists():
        raise FileExistsError(f"{out} exists (pack writes a new folder)")
    if not 0 < voxel_m <= 1:
        raise ValueError(f"--voxel-m {voxel_m}: between 0 and 1 m")
    if not 1 <= jpeg_quality <= 100:
        raise ValueError(f"--jpeg-quality {jpeg_quality}: between 1 and 100")
    named = [(n, s) for n, s in parse_named_sources(data) if s != SYNTHETIC]
    if not named:
        raise ValueError("--data names no dataset folder (synthetic scenes need no packing)")
    source = FrameSource(cfg, data)
    # Written beside `out` and renamed when complete: a failed pack leaves no pack behind.
    final, out = out, out.with_name(out.name + ".partial")
    if out.exists():
        raise FileExistsError(f"{out} exists (an earlier pack that failed: remove it)")
    out.mkdir(parents=True)
    manifest = {"format": FORMAT, "voxel_m": voxel_m, "jpeg_quality": jpeg_quality, "sources": []}
    for name, src in named:
        ds = source.dataset(src)
        cams = source._cameras(ds, src)
        if any(c not in "0123" or len(c) != 1 for c in cams):
            raise ValueError(f"{src}: cameras {list(cams)}: a pack holds KITTI's cameras 0-3")
        (out / name).mkdir()
        dropped, calib = 0, None
        for i in range(len(ds)):
            arrays: dict[str, np.ndarray] = {}
            for c in cams:
                f = ds.load(i, c)
                if f.cam_from_lidar is None:
                    raise ValueError(f"{src}: frame {i} has no ground-truth extrinsic")
                if "xyz_cm_delta" not in arrays:
                    v = voxel_centroids(f.cloud, voxel_m)
                    cm = np.round(v[:, :3] * 100)
                    keep = np.all(np.abs(cm) <= CM_LIMIT, axis=1)
                    dropped += int((~keep).sum())
                    xyz = cm[keep].astype(np.int16)
                    order = np.lexsort((xyz[:, 1], xyz[:, 0], xyz[:, 2]))
                    arrays["xyz_cm_delta"] = np.diff(xyz[order], axis=0, prepend=np.zeros((1, 3), np.int16))
                    arrays["intensity"] = np.round(np.clip(v[keep, 3][order], 0, 1) * 255).astype(np.uint8)
                arrays[f"jpeg_{c}"] = _jpeg(f.image, jpeg_quality)
                arrays[f"K_{c}"] = np.asarray(f.K, dtype=np.float64)
                arrays[f"cam_from_lidar_{c}"] = np.asarray(f.cam_from_lidar, dtype=np.float64)
            buf = io.BytesIO()
            text = _calib_text(list(cams), arrays)
            if calib is None:
                calib = text
            elif text != calib:
                raise ValueError(f"{src}: frame {i} has another calibration than frame 0 (a packed source comes back as one "
                                 "sequence: pack such frames as sources of their own)")
            np.savez(buf, **arrays)
            (out / name / f"{i:06d}.npz.xz").write_bytes(lzma.compress(buf.getvalue()))
            if progress:
                progress(name, i + 1, len(ds))
        manifest["sources"].append({"name": name, "frames": len(ds), "cameras": list(cams), "points_beyond_range": dropped})
    (out / "manifest.json").write_text(json.dumps(manifest, indent=2) + "\n")
    out.rename(final)
    return manifest


def read_manifest(pack_dir: Path) -> dict:
    path = pack_dir / "manifest.json"
    if not path.is_file():
        raise FileNotFoundError(f"{path}: not found (not a folder written by vp2p-train pack)")
    try:
        manifest = json.loads(path.read_text())
    except json.JSONDecodeError as err:
        raise ValueError(f"{path}: not JSON ({err})") from None
    if not isinstance(manifest, dict) or manifest.get("format") != FORMAT:
        found = manifest.get("format") if isinstance(manifest, dict) else None
        raise ValueError(f"{path}: format {found!r}, this trainer reads {FORMAT!r}")
    sources = manifest.get("sources")
    ok = isinstance(sources, list) and all(
        isinstance(s, dict) and isinstance(s.get("name"), str) and s["name"] and "/" not in s["name"] and s["name"] not in (".", "..")
        and isinstance(s.get("frames"), int) and s["frames"] >= 0
        and isinstance(s.get("cameras"), list) and s["cameras"] and all(c in ("0", "1", "2", "3") for c in s["cameras"])
        for s in sources)
    if not ok:
        raise ValueError(f"{path}: 'sources' is not a list of {{name, frames, cameras (of 0-3)}}")
    return manifest


def read_frame(path: Path, cams: list[str]) -> dict[str, np.ndarray]:
    """The arrays of one packed frame, checked (a missing, cut or foreign file is a ValueError
    or FileNotFoundError naming it)."""
    if not path.is_file():
        raise FileNotFoundError(f"{path}: missing (the pack's manifest lists it)")
    try:
        with np.load(io.BytesIO(lzma.decompress(path.read_bytes())), allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except (lzma.LZMAError, zipfile.BadZipFile, ValueError, EOFError, OSError) as err:
        raise ValueError(f"{path}: not a packed frame ({err})") from None
    need = ["xyz_cm_delta", "intensity"] + [f"{k}_{c}" for c in cams for k in ("jpeg", "K", "cam_from_lidar")]
    missing = [k for k in need if k not in arrays]
    if missing:
        raise ValueError(f"{path}: no {missing}")
    d, n = arrays["xyz_cm_delta"], len(arrays["intensity"])
    if d.dtype != np.int16 or d.shape != (n, 3) or arrays["intensity"].dtype != np.uint8:
        raise ValueError(f"{path}: points of shape {d.shape} ({d.dtype}) with {n} intensities ({arrays['intensity'].dtype})")
    for c in cams:
        if arrays[f"K_{c}"].shape != (3, 3) or arrays[f"cam_from_lidar_{c}"].shape != (4, 4):
            raise ValueError(f"{path}: camera {c}'s intrinsics or extrinsic have the wrong shape")
    return arrays


def _calib_text(cams: list[str], arrays) -> str:
    """KITTI odometry ``calib.txt`` of one frame's cameras (module docs)."""
    first = cams[0]
    tr = arrays[f"cam_from_lidar_{first}"]
    rows = {}
    for c in cams:
        t = arrays[f"cam_from_lidar_{c}"]
        if not np.allclose(t[:3, :3], tr[:3, :3], atol=1e-6):
            raise ValueError(f"cameras {first} and {c} are not rectified to one rotation: a KITTI odometry calib.txt cannot hold them")
        K = arrays[f"K_{c}"]
        rows[c] = np.hstack([K, (K @ (t[:3, 3] - tr[:3, 3]))[:, None]])

    def fmt(m) -> str:
        return " ".join(f"{x:.12e}" for x in np.asarray(m).reshape(-1))

    return "".join(f"P{i}: {fmt(rows.get(str(i), rows[first]))}\n" for i in range(4)) + f"Tr: {fmt(tr[:3])}\n"


def unpack(pack_dir: Path, out: Path) -> str:
    """Writes the pack ``pack_dir`` as KITTI odometry folders under the new folder ``out``;
    returns their ``--data`` string (``NAME=out/NAME,...``)."""
    manifest = read_manifest(pack_dir)
    if out.exists():
        raise FileExistsError(f"{out} exists (unpack writes a new folder)")
    parts = []
    for s in manifest["sources"]:
        name, cams = s["name"], s["cameras"]
        seq = out / name / "sequences" / "00"
        for c in cams:
            (seq / f"image_{c}").mkdir(parents=True)
        (seq / "velodyne").mkdir(parents=True)
        calib = None
        for i in range(s["frames"]):
            path = pack_dir / name / f"{i:06d}.npz.xz"
            z = read_frame(path, cams)
            text = _calib_text(cams, z)
            if calib is None:
                calib = text
                (seq / "calib.txt").write_text(text)
            elif text != calib:
                raise ValueError(f"{path}: another calibration than frame 0 of {name} (one sequence holds one)")
            xyz = np.cumsum(z["xyz_cm_delta"], axis=0, dtype=np.int16)
            cloud = np.hstack([xyz.astype(np.float32) / 100, (z["intensity"].astype(np.float32) / 255)[:, None]])
            cloud.astype("<f4").tofile(seq / "velodyne" / f"{i:06d}.bin")
            for c in cams:
                (seq / f"image_{c}" / f"{i:06d}.png").write_bytes(z[f"jpeg_{c}"].tobytes())
        parts.append(f"{name}={out / name}")
    return ",".join(parts)


__all__ = ["pack", "read_manifest", "unpack", "voxel_centroids"]
