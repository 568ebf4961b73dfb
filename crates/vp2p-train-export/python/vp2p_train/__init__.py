"""vp2p_train: trainer and ONNX exporter of the vp2p registration network (VP2P-Match).

Geometry (frames, pairs, plans, metrics, PnP) comes from the Rust library through the
extension module ``vp2p_train._native`` (see ``bridge``); this package adds the PyTorch network,
the losses, the training loop and the export.
"""

__version__ = "0.1.0"
