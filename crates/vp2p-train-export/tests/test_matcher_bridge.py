"""The Rust matcher through the bridge equals a brute-force arg-max over the kept items."""

import numpy as np

from vp2p_train import bridge


def _unit(rng, n, c):
    a = rng.standard_normal((n, c)).astype(np.float32)
    return a / np.linalg.norm(a, axis=1, keepdims=True)


def test_match_descriptors_equals_brute_force():
    rng = np.random.default_rng(0)
    gw, gh, n, c = 16, 8, 300, 32
    pix, pts = _unit(rng, gw * gh, c), _unit(rng, n, c)
    ps = rng.uniform(0.5, 1.0, gw * gh).astype(np.float32)
    qs = rng.uniform(0.5, 1.0, n).astype(np.float32)
    xyz = rng.standard_normal((n, 3)).astype(np.float32)
    # The published matcher: the plain arg-max of the similarity.
    m = bridge.match_descriptors(pix, ps, gw, pts, qs, xyz, {"score_threshold": 0.9, "min_kept": 0, "dual_softmax": None})
    kept_px, kept_pt = np.nonzero(ps > 0.9)[0], np.nonzero(qs > 0.9)[0]
    assert np.array_equal(m["pixel_index"], kept_px)
    best = kept_pt[np.argmax(pix[kept_px] @ pts[kept_pt].T, axis=1)]
    assert np.array_equal(m["point_index"], best)
    assert np.allclose(m["points"], xyz[best])
    assert np.allclose(m["pixel_xy"], np.stack([kept_px % gw + 0.5, kept_px // gw + 0.5], 1))
    assert np.allclose(m["similarity"], np.sum(pix[kept_px] * pts[best], axis=1), atol=1e-5)
    # The default, dual softmax at temperature 0.1: S_ij - L_j / 2 with L_j the point's
    # log-sum-exp over the kept pixels (to the bfloat16 log-sum-exp of the AMX path: near-ties).
    d = bridge.match_descriptors(pix, ps, gw, pts, qs, xyz, {"score_threshold": 0.9, "min_kept": 0})
    s = (pix[kept_px] @ pts[kept_pt].T).astype(np.float64)
    lse = 0.1 * np.log(np.sum(np.exp(s / 0.1), axis=0))
    score = s - 0.5 * lse[None, :]
    got = np.searchsorted(kept_pt, d["point_index"])
    assert np.array_equal(kept_pt[got], d["point_index"])
    gap = score.max(axis=1) - score[np.arange(len(kept_px)), got]
    assert gap.max() < 5e-3 and np.mean(gap == 0) > 0.9, gap.max()
    # The floor: nothing above 0.999, so the 20 highest of each side are kept.
    f = bridge.match_descriptors(pix, ps, gw, pts, qs, xyz, {"score_threshold": 0.999, "min_kept": 20})
    assert np.array_equal(np.sort(f["pixel_index"]), np.sort(np.argsort(-ps, kind="stable")[:20]))


def test_match_descriptors_rejects_bad_options():
    import pytest

    z = np.zeros((4, 2), np.float32)
    with pytest.raises(bridge.Vp2pError, match="unknown match option"):
        bridge.match_descriptors(z, np.zeros(4, np.float32), 2, z, np.zeros(4, np.float32), np.zeros((4, 3), np.float32), {"treshold": 1})


def test_match_descriptors_reads_the_matcher_of_inference_settings():
    import pytest

    from vp2p_train.config import EvalConfig, inference_settings

    rng = np.random.default_rng(1)
    gw, gh, n, c = 16, 8, 300, 32
    pix, pts = _unit(rng, gw * gh, c), _unit(rng, n, c)
    ps = rng.uniform(0.5, 1.0, gw * gh).astype(np.float32)
    qs = rng.uniform(0.5, 1.0, n).astype(np.float32)
    xyz = rng.standard_normal((n, 3)).astype(np.float32)
    settings = inference_settings(EvalConfig(score_threshold=0.6, min_kept=0, max_pixels=50, selection="first_in_order"))
    a = bridge.match_descriptors(pix, ps, gw, pts, qs, xyz, settings=settings)
    b = bridge.match_descriptors(pix, ps, gw, pts, qs, xyz, {"score_threshold": 0.6, "min_kept": 0, "max_pixels": 50,
                                                             "selection": "FirstInOrder", "dual_softmax": 0.1})
    assert len(a["pixel_index"]) == 50
    for k in ("pixel_index", "point_index"):
        assert np.array_equal(a[k], b[k]), k
    with pytest.raises(bridge.Vp2pError, match="not both"):
        bridge.match_descriptors(pix, ps, gw, pts, qs, xyz, {"min_kept": 0}, settings=settings)
