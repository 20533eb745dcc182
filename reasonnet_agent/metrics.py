"""Validation metrics of ReasonNet's predictions, accumulated over batches (`Evaluation.update`).

- waypoints: ADE / FDE (m) over the valid steps of clean frames;
- occupancy (stage 2): per horizon (+0.5 ... +2 s), IoU at p = 0.5 and average precision, for all actors
  and split into the actors the sensors see now (`visible`) and those they do not (`occluded`).
  A cell is a positive of a group when its coverage is >= 0.5 and (for the split) a hidden actor does or
  does not cover it; negatives are cells no actor covers; cells only partly covered are left out.
  AP is computed from 1000-bin score histograms, so memory does not grow with the data;
- BEV detection AP: predicted heat-map peaks (3 x 3 max-pool, score >= 0.05), matched in score order to
  the nearest unmatched true object centre within MATCH_RADIUS cells;
- BEV detection recall of pedestrians and of vehicles: the share of true centres (hidden actors included: the
  label has every object) with a predicted peak of score >= RECALL_SCORE (the controller's default
  `bev_threshold`) within MATCH_RADIUS cells. The heat map is class-agnostic, so the AP above is dominated by
  the far more numerous vehicles; a true centre is a pedestrian when its label's box length is below
  PEDESTRIAN_MAX_LENGTH (pedestrians are 0.5 m, cars 4 m+; `losses.object_centres`);
- BEV speed error of moving vehicles: the mean absolute error (m/s) of the speed channel at the true centres
  of vehicles whose labelled speed is at least MOVING_SPEED. A single frame shows where a vehicle is, not how
  fast it goes, so this is where memory (or a motion cue) should show: #2 and #4 are read from trucks that brake;
- light-state accuracy (4 classes) and stop-sign accuracy.
"""
from __future__ import annotations

import torch

from .losses import Targets, object_centres

BINS = 1000
MATCH_RADIUS = 2.0  # cells (= metres on the 1 m grid)
PEAK_SCORE = 0.05
RECALL_SCORE = 0.5
MOVING_SPEED = 1.0  # m/s: the labelled speed from which a vehicle counts as moving for the speed error
GROUPS = ("all", "visible", "occluded")


def average_precision(pos_hist: torch.Tensor, neg_hist: torch.Tensor) -> float:
    """AP from per-bin counts of positives and negatives (bins ordered by increasing score)."""
    tp = pos_hist.flip(0).cumsum(0).double()
    fp = neg_hist.flip(0).cumsum(0).double()
    total = tp[-1]
    if total == 0:
        return float("nan")
    precision = tp / (tp + fp).clamp(min=1)
    recall_step = torch.diff(tp, prepend=tp.new_zeros(1)) / total
    return float((precision * recall_step).sum())


def ranked_ap(scores: torch.Tensor, is_tp: torch.Tensor, positives: int) -> float:
    if positives == 0:
        return float("nan")
    order = scores.argsort(descending=True)
    tp = is_tp[order].double().cumsum(0)
    precision = tp / torch.arange(1, len(tp) + 1, dtype=torch.double)
    return float((precision * is_tp[order].double()).sum() / positives)


def heat_peaks(heat: torch.Tensor) -> torch.Tensor:
    """(N, H, W) heat -> (N, H, W) bool local maxima above PEAK_SCORE."""
    pooled = torch.nn.functional.max_pool2d(heat[:, None], 3, 1, 1)[:, 0]
    return (heat == pooled) & (heat >= PEAK_SCORE)


class Evaluation:
    """Accumulates the metrics of (outputs, targets) pairs with the same leading dims."""

    def __init__(self, future_steps: int):
        self.steps = future_steps
        self.sums = {"ade": 0.0, "fde": 0.0, "wp_frames": 0, "light_ok": 0, "stop_ok": 0, "frames": 0,
                     "speed_error": 0.0, "moving": 0}
        self.occ = {g: torch.zeros(future_steps, 2, BINS, dtype=torch.long) for g in GROUPS}  # [step, pos/neg, bin]
        self.iou = {g: torch.zeros(future_steps, 3, dtype=torch.long) for g in GROUPS}  # [step, tp/fp/fn]
        self.det_scores: list[torch.Tensor] = []
        self.det_tp: list[torch.Tensor] = []
        self.det_positives = 0
        self.recall = {kind: [0, 0] for kind in ("pedestrian", "vehicle")}  # [found, total] true centres

    @torch.no_grad()
    def update(self, outputs: dict[str, torch.Tensor], targets: Targets) -> None:
        lead = targets.light_state.shape
        flat = lambda x: x.reshape(-1, *x.shape[len(lead):])  # noqa: E731
        err = (flat(outputs["waypoints"]) - flat(targets.waypoints)).norm(dim=-1)  # (N, T_f)
        valid = flat(targets.waypoint_valid)
        full = valid.all(-1)  # frames whose every step is a clean, real target
        self.sums["ade"] += float(err[full].mean(-1).sum())
        self.sums["fde"] += float(err[full][:, -1].sum())
        self.sums["wp_frames"] += int(full.sum())
        self.sums["light_ok"] += int((flat(outputs["light_logits"]).argmax(-1) == flat(targets.light_state)).sum())
        self.sums["stop_ok"] += int(((flat(outputs["stop_logit"]) > 0).long() == flat(targets.stop_sign)).sum())
        self.sums["frames"] += int(targets.light_state.numel())
        bev, truth = flat(outputs["bev_map"]), flat(targets.bev_map)
        centres, pedestrians = object_centres(truth)  # (N, H, W) each
        self._detection(bev[:, 0], centres, pedestrians)
        moving = centres & ~pedestrians & (truth[:, 7] >= MOVING_SPEED)  # (N, H, W)
        self.sums["speed_error"] += float((bev[:, 7] - truth[:, 7]).abs()[moving].sum())
        self.sums["moving"] += int(moving.sum())
        if "occupancy" in outputs:
            self._occupancy(flat(outputs["occupancy"]), flat(targets.occupancy), flat(targets.future_valid),
                            None if targets.occupancy_hidden is None else flat(targets.occupancy_hidden))

    def _occupancy(self, pred: torch.Tensor, target: torch.Tensor, valid: torch.Tensor, hidden: torch.Tensor | None) -> None:
        bins = (pred.clamp(0, 1) * (BINS - 1)).round().long()
        negative = (target == 0) & valid[..., None, None]
        positive = (target >= 0.5) & valid[..., None, None]
        groups = {"all": positive}
        if hidden is not None:
            groups.update(visible=positive & ~hidden, occluded=positive & hidden)
        above = pred >= 0.5
        for g, pos in groups.items():
            for k in range(self.steps):
                b, p, n = bins[:, k], pos[:, k], negative[:, k]
                self.occ[g][k, 0] += torch.bincount(b[p], minlength=BINS)
                self.occ[g][k, 1] += torch.bincount(b[n], minlength=BINS)
                a = above[:, k]
                self.iou[g][k] += torch.stack([(a & p).sum(), (a & n).sum(), (~a & p).sum()])

    def _detection(self, heat: torch.Tensor, centres: torch.Tensor, pedestrians: torch.Tensor) -> None:
        """heat (N, H, W) predicted probability; centres, pedestrians (N, H, W) the label's (`object_centres`)."""
        peaks = heat_peaks(heat)
        for i in range(heat.shape[0]):
            pred = peaks[i].nonzero().float()
            truth = centres[i].nonzero().float()
            pedestrian = pedestrians[i][centres[i]]  # (len(truth),)
            scores = heat[i][peaks[i]]
            self.det_positives += len(truth)
            tp = torch.zeros(len(pred), dtype=torch.bool)
            found = torch.zeros(len(truth), dtype=torch.bool)
            if len(truth) and len(pred):
                dist = torch.cdist(pred, truth)  # (peaks, truths)
                found = ((dist <= MATCH_RADIUS) & (scores[:, None] >= RECALL_SCORE)).any(0)
                taken = torch.zeros(len(truth), dtype=torch.bool)
                for j in scores.argsort(descending=True).tolist():
                    d = dist[j].masked_fill(taken, float("inf"))
                    best = int(d.argmin())
                    if d[best] <= MATCH_RADIUS:
                        taken[best] = tp[j] = True
            for kind, mask in (("pedestrian", pedestrian), ("vehicle", ~pedestrian)):
                self.recall[kind][0] += int(found[mask].sum())
                self.recall[kind][1] += int(mask.sum())
            self.det_scores.append(scores)
            self.det_tp.append(tp)

    def summary(self) -> dict[str, float]:
        s, out = self.sums, {}
        frames = max(s["frames"], 1)
        out["waypoint_ade_m"] = s["ade"] / max(s["wp_frames"], 1)
        out["waypoint_fde_m"] = s["fde"] / max(s["wp_frames"], 1)
        out["light_accuracy"] = s["light_ok"] / frames
        out["stop_sign_accuracy"] = s["stop_ok"] / frames
        out["bev_detection_ap"] = ranked_ap(torch.cat(self.det_scores) if self.det_scores else torch.zeros(0),
                                            torch.cat(self.det_tp) if self.det_tp else torch.zeros(0, dtype=torch.bool),
                                            self.det_positives)
        for kind, (found, total) in self.recall.items():
            if total:
                out[f"bev_recall_{kind}"] = found / total
        if s["moving"]:
            out["bev_speed_error_moving_mps"] = s["speed_error"] / s["moving"]
        for g in GROUPS:
            if not self.occ[g].any():
                continue
            for k in range(self.steps):
                horizon = f"{0.5 * (k + 1):.1f}s"
                tp, fp, fn = self.iou[g][k].tolist()
                out[f"occupancy_iou_{g}_{horizon}"] = tp / max(tp + fp + fn, 1)
                out[f"occupancy_ap_{g}_{horizon}"] = average_precision(self.occ[g][k, 0], self.occ[g][k, 1])
        out["frames"] = s["frames"]
        return out


def metrics_table(columns: dict[str, dict[str, float]]) -> str:
    """Markdown table, one column per evaluated model; the occupancy metrics of the four horizons share
    a row ("+0.5 / +1.0 / +1.5 / +2.0 s")."""
    names = list(columns)
    rows: dict[str, list[str]] = {}
    for key in next(iter(columns.values())):
        if key == "frames":
            continue
        parts = key.rsplit("_", 1)
        row = f"{parts[0]} (+0.5 / 1 / 1.5 / 2 s)" if key.startswith("occupancy_") else key
        rows.setdefault(row, []).append(key)
    lines = ["| metric | " + " | ".join(names) + " |", "|---|" + "---|" * len(names)]
    for row, keys in rows.items():
        cells = [" / ".join(f"{columns[n].get(k, float('nan')):.3f}" for k in keys) for n in names]
        lines.append(f"| {row} | " + " | ".join(cells) + " |")
    lines.append("| frames | " + " | ".join(str(int(columns[n].get("frames", 0))) for n in names) + " |")
    return "\n".join(lines)
