"""Shared fixtures: the tiny preset, one synthetic frame and its pair (all in memory)."""

import pytest
import torch

from vp2p_train import bridge
from vp2p_train.config import make_config

# Two shared cores: one torch thread avoids OpenMP spin-waits against other work.
torch.set_num_threads(1)


@pytest.fixture(scope="session")
def tiny_cfg():
    return make_config({"seed": 5, "preset": "tiny"})


@pytest.fixture(scope="session")
def synth_frame():
    return bridge.SynthSequence(3, "s0", 2).frame(1)


@pytest.fixture(scope="session")
def tiny_pair(tiny_cfg, synth_frame):
    return bridge.make_pair(synth_frame, 11, "train", tiny_cfg.data.pair, tiny_cfg.data.plan)
