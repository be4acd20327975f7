"""Detection metrics for scenes: box IoU, matching, precision, recall and average precision.

Boxes are image boxes ``(top, bottom, left, right)`` in pixels, 1-based and inclusive (the RGB-D
Scenes convention), so a box's area is ``(bottom - top + 1) * (right - left + 1)``. Matching
follows PASCAL VOC (Everingham et al. 2010): detections in decreasing score order, each takes the
unmatched ground-truth box of highest IoU if that IoU is at least ``iou`` (0.5); average
precision is the area under the monotone precision envelope at every recall step (VOC 2010+).

* **class-agnostic**: any detection may match any box, whatever the labels; the score is the
  detection's point count (a larger cluster is more surely an object). Objects of categories
  the model does not know count as found when they are segmented, whatever their label.
* **per category**: a detection labelled ``c`` may only match a box of category ``c``, scored by
  its confidence; one row per category the model knows.
* **label accuracy**: of the boxes of known categories found class-agnostically, the fraction
  whose detection carries the right label.
* **open world**: per labelled category (known or not), the found objects named right, named
  ``unknown`` and named something else; the found objects of categories the model does not know
  and the detections that match no box (clutter: a robot arm, a window sill) that come out
  ``unknown``; and the *right answers*: of the found objects, those with their own label (a
  known category) or ``unknown`` (a category the model cannot know).
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

__all__ = ["box_iou", "iou_matrix", "match_detections", "average_precision", "detection_metrics",
           "ScenesEvaluation", "evaluate_scenes", "write_scene_report"]


def iou_matrix(a, b) -> np.ndarray:
    """IoU of every box of ``a`` (P, 4) with every box of ``b`` (G, 4): (P, G)."""
    a = np.asarray(a, dtype=np.float64).reshape(-1, 4)
    b = np.asarray(b, dtype=np.float64).reshape(-1, 4)
    top = np.maximum(a[:, None, 0], b[None, :, 0])
    bottom = np.minimum(a[:, None, 1], b[None, :, 1])
    left = np.maximum(a[:, None, 2], b[None, :, 2])
    right = np.minimum(a[:, None, 3], b[None, :, 3])
    inter = np.clip(bottom - top + 1, 0, None) * np.clip(right - left + 1, 0, None)
    area_a = (a[:, 1] - a[:, 0] + 1) * (a[:, 3] - a[:, 2] + 1)
    area_b = (b[:, 1] - b[:, 0] + 1) * (b[:, 3] - b[:, 2] + 1)
    union = area_a[:, None] + area_b[None, :] - inter
    return np.where(union > 0, inter / np.where(union > 0, union, 1), 0.0)


def box_iou(a, b) -> float:
    """IoU of two boxes ``(top, bottom, left, right)``."""
    return float(iou_matrix([a], [b])[0, 0])


def match_detections(pred_boxes, scores, truth_boxes, *, iou: float = 0.5):
    """Greedy VOC matching in one frame.

    Returns
    -------
    matched : ndarray of shape (P,), int64
        For each detection the index of its ground-truth box, or -1 (a false positive).
    """
    scores = np.asarray(scores, dtype=np.float64)
    matched = np.full(len(scores), -1, np.int64)
    if len(scores) == 0 or len(truth_boxes) == 0:
        return matched
    overlaps = iou_matrix(pred_boxes, truth_boxes)
    taken = np.zeros(overlaps.shape[1], bool)
    for i in np.argsort(-scores, kind="stable"):
        cand = np.where(taken, -1.0, overlaps[i])
        j = int(np.argmax(cand))
        if cand[j] >= iou:
            matched[i] = j
            taken[j] = True
    return matched


def average_precision(scores, is_true, n_truth: int) -> float:
    """VOC 2010+ average precision of scored detections (all frames pooled)."""
    if n_truth == 0:
        return float("nan")
    scores = np.asarray(scores, dtype=np.float64)
    order = np.argsort(-scores, kind="stable")
    tp = np.asarray(is_true, dtype=np.float64)[order]
    if len(tp) == 0:
        return 0.0
    ctp, cfp = np.cumsum(tp), np.cumsum(1 - tp)
    recall = ctp / n_truth
    precision = ctp / (ctp + cfp)
    r = np.concatenate([[0.0], recall, [1.0]])
    p = np.concatenate([[0.0], precision, [0.0]])
    for k in range(len(p) - 2, -1, -1):
        p[k] = max(p[k], p[k + 1])
    steps = np.flatnonzero(r[1:] != r[:-1])
    return float(np.sum((r[steps + 1] - r[steps]) * p[steps + 1]))


def detection_metrics(frames, *, known=(), iou: float = 0.5) -> dict:
    """Metrics over frames.

    Parameters
    ----------
    frames : list of (detections, truths)
        ``detections``: list of dicts with ``box`` (4,), ``label``, ``confidence``, ``n_points``;
        ``truths``: list of objects with ``category`` and ``as_tuple()`` (a ``SceneBox``).
    known : iterable of str
        The categories the model knows (rows of the per-category table).

    Returns
    -------
    dict with ``class_agnostic`` (precision, recall, ap, tp, n_detections, n_truth),
    ``per_category`` (one dict per known category), ``label_accuracy`` and ``n_known_found``,
    ``open_world`` (``labels``: per labelled category, found / right / unknown / other;
    ``untaught_rejected``, ``clutter_rejected`` and ``right_answers`` as fractions with their
    counts) and ``frames`` (per frame: tp, n_detections, n_truth, recall).
    """
    from .openset import UNKNOWN

    known = sorted(set(known))
    agn_scores, agn_true, n_truth, per_frame = [], [], 0, []
    cat = {c: {"scores": [], "true": [], "n_truth": 0} for c in known}
    right = found_known = 0
    labels = {}  # truth category -> found, right, unknown, other
    clutter = clutter_unknown = 0
    for detections, truths in frames:
        boxes = [d["box"] for d in detections]
        gt = [t.as_tuple() for t in truths]
        m = match_detections(boxes, [d["n_points"] for d in detections], gt, iou=iou)
        agn_scores += [d["n_points"] for d in detections]
        agn_true += list(m >= 0)
        n_truth += len(gt)
        for i, j in enumerate(m):
            if j < 0:
                clutter += 1
                clutter_unknown += detections[i]["label"] == UNKNOWN
                continue
            c, said = truths[j].category, detections[i]["label"]
            row = labels.setdefault(c, {"category": c, "known": c in cat, "found": 0, "right": 0, "unknown": 0,
                                        "other": 0})
            row["found"] += 1
            row["right" if said == c else "unknown" if said == UNKNOWN else "other"] += 1
            if c in cat:
                found_known += 1
                right += said == c
        tp = int((m >= 0).sum())
        per_frame.append({"tp": tp, "n_detections": len(detections), "n_truth": len(gt),
                          "recall": tp / len(gt) if gt else float("nan")})
        for c in known:
            di = [i for i, d in enumerate(detections) if d["label"] == c]
            gi = [j for j, t in enumerate(truths) if t.category == c]
            mc = match_detections([boxes[i] for i in di], [detections[i]["confidence"] for i in di],
                                  [gt[j] for j in gi], iou=iou)
            cat[c]["scores"] += [detections[i]["confidence"] for i in di]
            cat[c]["true"] += list(mc >= 0)
            cat[c]["n_truth"] += len(gi)
    tp = int(np.sum(agn_true))
    agnostic = {"precision": tp / len(agn_true) if agn_true else float("nan"),
                "recall": tp / n_truth if n_truth else float("nan"),
                "ap": average_precision(agn_scores, agn_true, n_truth), "tp": tp,
                "n_detections": len(agn_true), "n_truth": n_truth}
    rows = []
    for c in known:
        s = cat[c]
        ctp = int(np.sum(s["true"]))
        rows.append({"category": c, "n_truth": s["n_truth"], "n_detections": len(s["true"]), "tp": ctp,
                     "precision": ctp / len(s["true"]) if s["true"] else float("nan"),
                     "recall": ctp / s["n_truth"] if s["n_truth"] else float("nan"),
                     "ap": average_precision(s["scores"], s["true"], s["n_truth"])})
    rows_l = [labels[c] for c in sorted(labels)]
    untaught = sum(r["found"] for r in rows_l if not r["known"])
    untaught_unknown = sum(r["unknown"] for r in rows_l if not r["known"])
    good = right + untaught_unknown

    def frac(a, b):
        return {"fraction": a / b if b else float("nan"), "n": int(a), "of": int(b)}

    open_world = {"labels": rows_l, "untaught_rejected": frac(untaught_unknown, untaught),
                  "clutter_rejected": frac(clutter_unknown, clutter), "right_answers": frac(good, found_known + untaught)}
    return {"iou": iou, "class_agnostic": agnostic, "per_category": rows,
            "label_accuracy": right / found_known if found_known else float("nan"),
            "n_known_found": found_known, "open_world": open_world, "frames": per_frame}


# ------------------------------------------------------------------------ evaluation
@dataclass
class ScenesEvaluation:
    """Scene detection results over a set of labelled frames (see :func:`evaluate_scenes`)."""

    metrics: dict
    names: list[str]
    results: list = field(repr=False)
    records: list = field(repr=False)
    seconds_per_frame: float
    source: str = ""

    def summary(self) -> dict:
        a = self.metrics["class_agnostic"]
        ow = self.metrics["open_world"]
        return {"frames": len(self.names), "recall": a["recall"], "precision": a["precision"], "ap": a["ap"],
                "label_accuracy": self.metrics["label_accuracy"],
                "right_answers": ow["right_answers"]["fraction"], "clutter_rejected": ow["clutter_rejected"]["fraction"],
                "seconds_per_frame": self.seconds_per_frame}

    def _keypoints_line(self) -> str:
        objects = [o for r in self.results for o in r.objects]
        consulted = sum(bool(o.keypoints) for o in objects)
        return (f"Keypoints consulted for {consulted} of the {len(objects)} detections; the others answered by their "
                "whole view alone (the scene step's cascade).")

    def _unknown_line(self) -> str:
        from .openset import ASPECT_REASON, SIZE_REASON, THRESHOLD_REASON, UNKNOWN

        reasons = [o.reason or "" for r in self.results for o in r.objects if o.label == UNKNOWN]
        low = sum(x.startswith(THRESHOLD_REASON) for x in reasons)
        small = sum(x.startswith(SIZE_REASON) for x in reasons)
        odd = sum(x.startswith(ASPECT_REASON) for x in reasons)
        return (f"{len(reasons)} detections `unknown` by the open-set rule: {low} below the model's threshold, {small} "
                f"smaller than every training view of their class, {odd} of proportions none of them has, "
                f"{len(reasons) - low - small - odd} without evidence")

    def markdown(self, title: str = "Scenes: detection at IoU >= 0.5") -> str:
        from .report import md_table

        a = self.metrics["class_agnostic"]
        md = [f"## {title}", "",
              f"{len(self.names)} frames of {self.source or 'the given scenes'}: the support plane, the objects on it, "
              "each labelled by the category model. Class-agnostic: any segmented object found counts (also of "
              "categories the model does not know); per category: the label must be right. Boxes are the "
              "dataset's image boxes.", "",
              md_table([{"boxes": a["n_truth"], "detections": a["n_detections"], "found": a["tp"],
                         "recall": a["recall"], "precision": a["precision"], "AP": a["ap"],
                         "label accuracy (known, found)": self.metrics["label_accuracy"],
                         "ms / frame": 1000 * self.seconds_per_frame}],
                       ["boxes", "detections", "found", "recall", "precision", "AP", "label accuracy (known, found)",
                        "ms / frame"],
                       {"recall": "{:.3f}", "precision": "{:.3f}", "AP": "{:.3f}",
                        "label accuracy (known, found)": "{:.3f}", "ms / frame": "{:.0f}"}), "",
              self._keypoints_line(), "",
              "Per category the model knows:", "",
              md_table(self.metrics["per_category"], ["category", "n_truth", "n_detections", "tp", "recall",
                                                      "precision", "ap"],
                       {"recall": "{:.3f}", "precision": "{:.3f}", "ap": "{:.3f}"}), ""]
        ow = self.metrics.get("open_world")
        if ow:
            def said(f):
                return f"{f['n']} of {f['of']}" + (f" ({100 * f['fraction']:.0f} %)" if f["of"] else "")

            md += ["### Labels of the objects found (open world)", "",
                   "Per labelled category: the found objects named right, `unknown`, or something else. A category "
                   "the model does not know can only be answered right with `unknown`.", "",
                   md_table([{**r, "known": "yes" if r["known"] else "no"} for r in ow["labels"]],
                            ["category", "known", "found", "right", "unknown", "other"]), "",
                   f"- right answers (own label, or `unknown` for a category it does not know): "
                   f"**{said(ow['right_answers'])}**",
                   f"- objects of categories it does not know called `unknown`: {said(ow['untaught_rejected'])}",
                   f"- detections of no labelled object (clutter) called `unknown`: {said(ow['clutter_rejected'])}",
                   f"- {self._unknown_line()}", ""]
        return "\n".join(md)

    def worst_frames_png(self, n: int = 4) -> bytes | None:
        """A picture of the ``n`` frames of lowest recall, annotated (truth in white)."""
        from .render import figure_png, pyplot
        from .scene import annotate, read_frame

        plt = pyplot()

        frames = self.metrics["frames"]
        scored = [(np.nan_to_num(f["recall"], nan=1.0), -f["n_detections"] + f["tp"], k) for k, f in enumerate(frames)]
        pick = [k for *_, k in sorted(scored)[:n]]
        if not pick:
            return None
        fig, axes = plt.subplots(1, len(pick), figsize=(4.2 * len(pick), 3.4), squeeze=False)
        for ax, k in zip(axes[0], pick, strict=False):
            rec = self.records[k]
            frame = read_frame(rec.rgb)
            ax.imshow(annotate(frame, self.results[k], truth=rec.boxes))
            f = frames[k]
            ax.set_title(f"{self.names[k]}: {f['tp']}/{f['n_truth']} found, {f['n_detections']} detections", fontsize=8)
            ax.axis("off")
        fig.tight_layout()
        return figure_png(fig, dpi=90)


def evaluate_scenes(records, model, *, instance_model=None, params=None, progress=False, source="") -> ScenesEvaluation:
    """Run the scene step on labelled frames (:func:`dbn3d.datasets.scenes.scan_scenes`) and score it."""
    from .scene import SceneParams, read_frame, recognize_scene

    params = params or SceneParams()
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=len(records), unit="frame", desc="scenes", smoothing=0.1)
    results, frames, seconds = [], [], 0.0
    for rec in records:
        frame = read_frame(rec.rgb)
        t = time.perf_counter()
        result = recognize_scene(frame, model, instance_model=instance_model, params=params)
        seconds += time.perf_counter() - t
        results.append(result)
        dets = [{"box": o.image_box, "label": o.label, "confidence": o.confidence, "n_points": o.n_points}
                for o in result.objects if o.image_box is not None]
        frames.append((dets, rec.boxes))
        if bar is not None:
            bar.update(1)
    if bar is not None:
        bar.close()
    metrics = detection_metrics(frames, known=[str(c) for c in model.classes_])
    return ScenesEvaluation(metrics, [r.name for r in records], results, list(records),
                            seconds / max(len(records), 1), source)


def write_scene_report(evaluation: ScenesEvaluation, out, *, command: str = "") -> Path:
    """``scenes.md``, ``scenes.json`` (metrics and every detection) and ``figures/scenes_worst.png``."""
    from ._atomic import atomic_write_bytes, atomic_write_text

    out = Path(out)
    md = ["# dbn3d scene report", "", evaluation.markdown()]
    png = evaluation.worst_frames_png()
    if png:
        atomic_write_bytes(out / "figures" / "scenes_worst.png", png)
        md += ["![worst frames](figures/scenes_worst.png)", ""]
    if command:
        md += ["## Command", "", f"    {command}", ""]
    atomic_write_text(out / "scenes.md", "\n".join(md))
    data = {"summary": evaluation.summary(), "metrics": evaluation.metrics,
            "frames": [{"frame": n, **r.to_json()} for n, r in zip(evaluation.names, evaluation.results, strict=False)]}
    atomic_write_text(out / "scenes.json", json.dumps(data, indent=1, default=float))
    return out / "scenes.md"
