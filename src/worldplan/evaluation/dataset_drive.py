"""How a dataset's episodes drove, from the privileged labels recorded beside them (for measuring
only: no trainer reads them): ``worldplan inspect`` prints it under the dataset's summary.

Per policy, over the labelled steps (the frame after each action): the share with all four wheels
on the grass, the share of the road steps heading against the track (the turn-round after a spin),
the mean speed on the road; and the steps an agent's excursions played (``meta["excursions"]``).
"""

from __future__ import annotations

import numpy as np

from worldplan.data.dataset import Dataset
from worldplan.data.episode import read_labels
from worldplan.env.privileged import PROBE_LABELS, all_on_grass, wrong_way


def drive_stats(dataset: Dataset) -> dict[str, dict]:
    """policy -> {"steps", "grass", "wrong_way", "road_speed", "excursion_steps"} over its labelled
    episodes (shares of the steps; the speed in the label's units); policies without labels are left out."""
    by_policy: dict[str, list] = {}
    for ref in dataset.episodes:
        labels = read_labels(ref.path)
        if labels is None or list(ref.meta.get("label_names", ())) != list(PROBE_LABELS):
            continue
        played = sum(steps for _, steps in ref.meta.get("excursions", ()))
        by_policy.setdefault(str(ref.meta.get("policy")), []).append((labels[1:], played))
    stats = {}
    for policy, episodes in sorted(by_policy.items()):
        labels = np.concatenate([labels for labels, _ in episodes])
        speed, angle, wheels = (labels[:, PROBE_LABELS.index(name)] for name in ("speed", "angle", "grass_wheels"))
        grass = all_on_grass(wheels)
        road, backwards = ~grass, wrong_way(angle, grass)
        stats[policy] = {"steps": len(labels), "grass": float(grass.mean()),
                         "wrong_way": float(backwards.sum() / max(road.sum(), 1)),
                         "road_speed": float(speed[road].mean()) if road.any() else float("nan"),
                         "excursion_steps": sum(played for _, played in episodes)}
    return stats


def drive_summary(dataset: Dataset) -> str:
    """The lines ``worldplan inspect`` prints of :func:`drive_stats` ("" where no episode has labels)."""
    stats = drive_stats(dataset)
    if not stats:
        return ""
    lines = [f"  {'how they drove':<14}{'steps':>9}{'on the grass':>14}{'wrong way':>11}{'road speed':>12}"
             f"{'excursions':>12}   (probe labels, for measuring)"]
    for policy, s in stats.items():
        lines.append(f"  {policy:<14}{s['steps']:>9}{s['grass']:>14.1%}{s['wrong_way']:>11.1%}{s['road_speed']:>12.1f}"
                     f"{s['excursion_steps'] / s['steps']:>12.1%}")
    return "\n".join(lines)
