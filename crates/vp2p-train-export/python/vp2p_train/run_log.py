"""A run's log: ``log.csv`` (one row per epoch, columns added as they appear), its plot
``loss.png`` and the rows as JSON lines on the console.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path


def append_csv(path: Path, row: dict) -> None:
    rows = []
    if path.is_file():
        with open(path) as f:
            rows = list(csv.DictReader(f))
    rows.append({k: str(v) for k, v in row.items()})
    keys: list[str] = []
    for r in rows:
        keys += [k for k in r if k not in keys]
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=keys)
        w.writeheader()
        w.writerows(rows)


def json_line(row: dict) -> str:
    """A log row as one JSON line, floats to 4 decimals."""
    return json.dumps({k: (round(v, 4) if isinstance(v, float) else v) for k, v in row.items()})


def plot(log_path: Path, png_path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    with open(log_path) as f:
        rows = list(csv.DictReader(f))
    if not rows:
        return
    ep = [int(r["epoch"]) for r in rows]
    fig, ax = plt.subplots(1, 2, figsize=(10, 4))
    for k in ("train_total", "train_descriptor", "train_detection", "val_loss_total"):
        if k in rows[0] and rows[0][k] != "":
            ax[0].plot(ep, [float(r[k]) for r in rows], marker="o", label=k)
    ax[0].set_xlabel("epoch")
    ax[0].set_ylabel("loss")
    ax[0].legend()
    for k in ("val_rte_m", "val_rre_deg"):
        if k in rows[0] and rows[0][k] != "":
            ax[1].plot(ep, [float(r[k]) for r in rows], marker="o", label=k)
    ax[1].set_xlabel("epoch")
    ax[1].legend()
    fig.tight_layout()
    fig.savefig(png_path, dpi=100)
    plt.close(fig)
