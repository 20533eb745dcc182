"""`dos-train plot`: a run's training and validation curves, drawn from its train.csv into <run>/curves.png."""
from __future__ import annotations

import csv
from pathlib import Path


def plot(run_dir: str) -> Path:
    """Training and validation curves of a run (train.csv) -> <run>/curves.png."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = Path(run_dir) / "train.csv"
    if not path.is_file():
        raise FileNotFoundError(f"no training log at {path}")
    with open(path) as f:
        rows = list(csv.DictReader(f))
    series = lambda key: [(int(r["step"]), float(r[key])) for r in rows if r.get(key) not in (None, "")]  # noqa: E731
    losses = [k for k in rows[0] if k.startswith("loss")] if rows else []
    keys = list(dict.fromkeys(k for r in rows for k in r))
    panels = [("validation: signs, BEV AP and recall, occupancy AP (visible actors)",
               lambda k: k in ("val_light_accuracy", "val_bev_detection_ap") or k.startswith(("val_bev_recall", "val_occupancy_ap_visible"))),
              ("validation: occupancy AP (occluded actors)", lambda k: k.startswith("val_occupancy_ap_occluded")),
              ("validation: waypoint ADE / FDE (m)", lambda k: k in ("val_waypoint_ade_m", "val_waypoint_fde_m"))]
    fig, axes = plt.subplots(1, 4, figsize=(20, 4.5))
    for k in losses:
        if series(k):
            xs, ys = zip(*series(k))
            axes[0].plot(xs, ys, label=k)
    axes[0].set(title="training loss (log; negative values not drawn)", xlabel="step", yscale="log")
    axes[0].legend(fontsize=7)
    for ax, (title, wanted) in zip(axes[1:], panels):
        for k in (k for k in keys if wanted(k) and series(k)):
            xs, ys = zip(*series(k))
            ax.plot(xs, ys, marker="o", label=k[4:])
        ax.set(title=title, xlabel="step")
        if ax.lines:
            ax.legend(fontsize=7)
        else:
            ax.text(0.5, 0.5, "not predicted in this stage", ha="center", transform=ax.transAxes)
    fig.suptitle(str(Path(run_dir)))
    fig.tight_layout()
    out = Path(run_dir) / "curves.png"
    fig.savefig(out, dpi=90)
    plt.close(fig)
    return out
