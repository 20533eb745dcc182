"""Validation metrics of dos-train on hand-made predictions."""
import pytest
import torch

from reasonnet_agent import get_config
from reasonnet_agent.metrics import Evaluation
from reasonnet_agent.synthetic import synthetic_labels

CFG = get_config("tiny")


def outputs_from(targets, occupancy=None, heat=None, waypoints=None):
    lead = targets.light_state.shape
    light = torch.nn.functional.one_hot(targets.light_state, 4).float() * 10
    bev = targets.bev_map.clone()
    if heat is not None:
        bev[..., 0, :, :] = heat
    return {"waypoints": targets.waypoints if waypoints is None else waypoints, "bev_map": bev, "light_logits": light,
            "stop_logit": targets.stop_sign.float() * 20 - 10,
            "occupancy": targets.occupancy.clone() if occupancy is None else occupancy}, lead


def test_perfect_predictions_score_one_and_constant_occupancy_scores_the_base_rate():
    targets = synthetic_labels(CFG, (2, 3))
    targets.occupancy_hidden = torch.zeros_like(targets.occupancy, dtype=torch.bool)
    targets.occupancy_hidden[..., :25] = targets.occupancy[..., :25] > 0  # actors in the right half are "hidden"
    ev = Evaluation(CFG.future_steps)
    ev.update(*outputs_from(targets)[:1], targets)
    m = ev.summary()
    assert m["waypoint_ade_m"] == 0 and m["light_accuracy"] == 1 and m["stop_sign_accuracy"] == 1
    assert m["bev_detection_ap"] == pytest.approx(1.0)
    for group in ("all", "visible", "occluded"):
        assert m[f"occupancy_ap_{group}_1.0s"] == pytest.approx(1.0) and m[f"occupancy_iou_{group}_1.0s"] == pytest.approx(1.0)
    ev = Evaluation(CFG.future_steps)
    ev.update(outputs_from(targets, occupancy=torch.full_like(targets.occupancy, 0.3))[0], targets)
    m = ev.summary()
    positives = (targets.occupancy[:, :, 0] >= 0.5).sum()
    base_rate = positives / (positives + (targets.occupancy[:, :, 0] == 0).sum())
    assert m["occupancy_ap_all_0.5s"] == pytest.approx(float(base_rate), rel=1e-4)
    assert m["occupancy_iou_all_0.5s"] == 0


def test_a_peak_three_cells_off_is_a_miss_and_masked_waypoints_do_not_count():
    targets = synthetic_labels(CFG, (1, 1), objects=1)
    heat = torch.roll(targets.bev_map[..., 0, :, :], shifts=3, dims=-1)
    wrong = targets.waypoints + 2.0
    targets.waypoint_valid[:] = False
    ev = Evaluation(CFG.future_steps)
    ev.update(outputs_from(targets, heat=heat, waypoints=wrong)[0], targets)
    m = ev.summary()
    assert m["bev_detection_ap"] == 0 and m["waypoint_ade_m"] == 0  # no frame with a clean horizon


def test_recall_is_split_into_pedestrians_and_vehicles_by_the_labelled_box_length():
    targets = synthetic_labels(CFG, (1, 1), objects=2)
    centres = (targets.bev_map[0, 0, 0] >= 0.99).nonzero()
    assert len(centres) == 2
    (pr, pc), (vr, vc) = centres.tolist()
    targets.bev_map[0, 0, 3, pr, pc], targets.bev_map[0, 0, 3, vr, vc] = 0.5, 4.5  # a pedestrian, a car
    heat = targets.bev_map[..., 0, :, :].clone()
    heat[0, 0, max(pr - 3, 0):pr + 4, max(pc - 3, 0):pc + 4] *= 0.4  # the pedestrian's blob below RECALL_SCORE
    ev = Evaluation(CFG.future_steps)
    ev.update(outputs_from(targets, heat=heat)[0], targets)
    m = ev.summary()
    assert m["bev_recall_pedestrian"] == 0 and m["bev_recall_vehicle"] == 1


def test_the_speed_error_counts_moving_vehicles_only():
    targets = synthetic_labels(CFG, (1, 1), objects=3)
    centres = (targets.bev_map[0, 0, 0] >= 0.99).nonzero().tolist()
    assert len(centres) == 3
    (pr, pc), (sr, sc), (mr, mc) = centres
    label = targets.bev_map[0, 0]
    label[3, pr, pc], label[7, pr, pc] = 0.5, 2.0  # a walking pedestrian
    label[3, sr, sc], label[7, sr, sc] = 4.5, 0.0  # a parked car
    label[3, mr, mc], label[7, mr, mc] = 4.5, 12.0  # a moving car
    outputs = outputs_from(targets)[0]
    outputs["bev_map"][0, 0, 7, pr, pc] += 5.0
    outputs["bev_map"][0, 0, 7, sr, sc] += 5.0
    outputs["bev_map"][0, 0, 7, mr, mc] -= 3.0  # the one error that counts
    ev = Evaluation(CFG.future_steps)
    ev.update(outputs, targets)
    assert ev.summary()["bev_speed_error_moving_mps"] == pytest.approx(3.0)
