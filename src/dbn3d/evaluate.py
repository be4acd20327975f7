"""Experiments and reports: protocols x models on stored features, the paper's tables, plots.

``evaluate_protocol`` trains each model on a protocol's train views (descriptors from a feature
store: a budget of ``max_descriptors`` spread evenly over the views, and at most
``max_descriptors_per_view`` of each) and scores its test views, every descriptor of each, through the same
:class:`~dbn3d.pipeline.Recognizer` aggregation; :func:`write_report` writes ``report.md``, a
self-contained ``report.html``, ``metrics.json`` and the PNG figures.
"""

from __future__ import annotations

import base64
import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ._atomic import atomic_write_bytes, atomic_write_text
from .learn.models import MODELS, make_model, model_family
from .pipeline import UNKNOWN, Recognizer
from .protocols import make_splits, validation_groups

__all__ = ["MODELS", "make_model", "evaluate_protocol", "evaluate_cross", "write_report", "PUBLISHED",
           "wilson_interval", "class_table"]

# Published figures (accuracy %, 10 categories unless noted), quoted from the papers; never ours.
PUBLISHED = {
    "instance": {"Lai et al. 2011 (SHOT-like shape / with colour)": (51.2, 90.6), "Bo et al. 2011": (54.3, 84.5),
                 "Schwarz et al. 2015": (None, 94.1), "the paper (SHOT / CSHOT)": (98.6, 99.7)},
    "category": {"Lai et al. 2011": (64.7, 83.8), "Bo et al. 2011": (78.8, 86.2),
                 "Schwarz et al. 2015": (None, 89.4), "the paper (SHOT / CSHOT)": (97.3, 99.0)},
}


def wilson_interval(correct: int, total: int, z: float = 1.96) -> tuple[float, float]:
    """95% binomial (Wilson score) confidence interval of an accuracy."""
    if total == 0:
        return (math.nan, math.nan)
    p = correct / total
    denom = 1 + z * z / total
    centre = (p + z * z / (2 * total)) / denom
    half = z * math.sqrt(p * (1 - p) / total + z * z / (4 * total * total)) / denom
    return (max(0.0, centre - half), min(1.0, centre + half))


@dataclass
class Result:
    """One (protocol, descriptor, model) run: per split, the true and predicted labels."""

    protocol: str
    descriptor: str
    model: str
    task: str
    splits: list = field(default_factory=list)  # dicts: name, y_true, y_pred, fit_s, predict_s, history

    @property
    def accuracies(self) -> list[float]:
        return [float(np.mean(np.asarray(s["y_true"]) == np.asarray(s["y_pred"]))) for s in self.splits]

    def summary(self) -> dict:
        acc = self.accuracies
        correct = sum(int(np.sum(np.asarray(s["y_true"]) == np.asarray(s["y_pred"]))) for s in self.splits)
        total = sum(len(s["y_true"]) for s in self.splits)
        lo, hi = wilson_interval(correct, total)
        unknown = sum(int(np.sum(np.asarray(s["y_pred"]) == UNKNOWN)) for s in self.splits)
        return {"protocol": self.protocol, "descriptor": self.descriptor, "model": self.model, "task": self.task,
                "accuracy": float(np.mean(acc)), "std": float(np.std(acc)) if len(acc) > 1 else None,
                "n_trials": len(acc), "ci95": [lo, hi], "n_test_views": total, "n_unknown": unknown,
                "fit_seconds": float(sum(s["fit_s"] for s in self.splits)),
                "predict_seconds": float(sum(s["predict_s"] for s in self.splits))}


def descriptor_label(store, fusion: str) -> str:
    """How a result names its features: ``cshot``, ``colour-shape`` or ``cshot + colour-shape``."""
    local, whole = store.features["descriptor"], store.features.get("global_descriptor")
    if fusion != "local" and not whole:
        raise ValueError(f"{store.folder}: fusion={fusion!r} needs global descriptors; this store has none "
                         "(extract it again with dbn3d >= 0.2)")
    return {"local": local, "global": whole, "fused": f"{local} + {whole}"}[fusion]


GLOBAL_MODEL = "view-logreg"  # the model column of fusion="global" results: the view-level classifier


def _run_split(store_train, train_idx, store_test, test_idx, task, model_name, seed, max_per_view, quick, descriptor,
               max_descriptors=None, protocol=None, fusion="local"):
    labels_train = store_train.labels(task)[train_idx]
    labels_test = store_test.labels(task)[test_idx]
    classifier = None if fusion == "global" else make_model(model_name, seed=seed, quick=quick)
    rec = Recognizer(descriptor=descriptor, classifier=classifier, fusion=fusion,
                     global_descriptor=store_train.features.get("global_descriptor") or "colour-shape",
                     max_descriptors_per_view=max_per_view, max_descriptors=max_descriptors, random_state=seed)
    # early stopping and the fusion weight hold out data by the protocol's rule, from the training views only
    groups = validation_groups(protocol, store_train.views, train_idx) if protocol else None
    t = time.perf_counter()
    rec.fit_descriptors(store_train.per_view(train_idx), labels_train, groups=groups,
                        global_descriptors=store_train.globals(train_idx) if fusion != "local" else None)
    fit_s = time.perf_counter() - t
    t = time.perf_counter()
    pred = rec.labels_from_proba(rec.proba_from_descriptors(
        store_test.per_view(test_idx), store_test.globals(test_idx) if fusion != "local" else None))
    predict_s = time.perf_counter() - t
    history = getattr(getattr(rec, "classifier_", None), "history_", None)
    return {"y_true": labels_test.tolist(), "y_pred": [str(p) for p in pred], "fit_s": fit_s, "predict_s": predict_s,
            "fusion_weight": getattr(rec, "fusion_weight_", None),
            "history": history, "n_train_views": len(train_idx), "n_train_descriptors": rec.n_descriptors_fit_}


def n_splits(store, protocol: str, *, seed=0, trials=None, n_trials=3) -> int:
    """How many train/test runs ``evaluate_protocol`` makes (for a progress bar's total)."""
    if protocol == "cross-style":
        return 1
    return len(make_splits(protocol, store.views, seed=seed, trials=trials, n_trials=n_trials))


def evaluate_protocol(store, protocol: str, model: str, *, seed=0, max_descriptors_per_view=None, max_descriptors=5000,
                      quick=False, trials=None, n_trials=3, progress=None, fusion="local") -> Result:
    """Train and test ``model`` under ``protocol`` on one feature store.

    ``progress``: a tqdm bar, advanced by one per split and labelled with the protocol, model
    and trial that runs. ``fusion``: the Recognizer's (``"global"`` ignores ``model``: the
    view-level classifier decides alone).
    """
    splits = make_splits(protocol, store.views, seed=seed, trials=trials, n_trials=n_trials)
    model = GLOBAL_MODEL if fusion == "global" else model
    result = Result(protocol, descriptor_label(store, fusion), model, splits[0].task)
    for k, split in enumerate(splits):
        if progress is not None:
            progress.set_description(f"{protocol} {model} {k + 1}/{len(splits)}")
        out = _run_split(store, split.train, store, split.test, split.task, model, seed, max_descriptors_per_view,
                         quick, store.features["descriptor"], max_descriptors, protocol, fusion)
        out["name"] = split.name
        result.splits.append(out)
        if progress is not None:
            progress.update(1)
    return result


def evaluate_cross(train_store, test_store, model: str, *, task="category", seed=0, max_descriptors_per_view=None,
                   max_descriptors=5000, quick=False, progress=None, fusion="local") -> Result:
    """``cross-style``: train on one dataset, test on another (the paper's Table 5)."""
    model = GLOBAL_MODEL if fusion == "global" else model
    result = Result("cross-style", descriptor_label(train_store, fusion), model, task)
    if progress is not None:
        progress.set_description(f"cross-style {model}")
    out = _run_split(train_store, np.arange(len(train_store)), test_store, np.arange(len(test_store)), task,
                     model, seed, max_descriptors_per_view, quick, train_store.features["descriptor"],
                     max_descriptors, "cross-style", fusion)
    out["name"] = "cross-style"
    result.splits.append(out)
    if progress is not None:
        progress.update(1)
    return result


# --------------------------------------------------------------------------- tables
def class_table(y_true, y_pred) -> list[dict]:
    """The paper's Tables 2 / 3: per class obj/c, TP, FN, wrong class, recall, precision."""
    y_true, y_pred = np.asarray(y_true), np.asarray(y_pred)
    rows = []
    for c in sorted(set(y_true)):
        mask = y_true == c
        tp = int(np.sum(y_pred[mask] == c))
        fn = int(mask.sum() - tp)
        predicted_c = int(np.sum(y_pred == c))
        confused = sorted({str(p) for p in y_pred[mask] if p != c})
        rows.append({"class": str(c), "obj/c": int(mask.sum()), "TP": tp, "FN": fn, "wrong class": ", ".join(confused),
                     "recall": tp / mask.sum(), "precision": tp / predicted_c if predicted_c else float("nan")})
    return rows


def md_table(rows, cols, fmt=None) -> str:
    fmt = fmt or {}
    out = ["| " + " | ".join(cols) + " |", "|" + "|".join("---" for _ in cols) + "|"]
    for r in rows:
        out.append("| " + " | ".join(fmt.get(c, "{}").format(r.get(c, "")) if r.get(c, "") is not None else ""
                                     for c in cols) + " |")
    return "\n".join(out)


# -------------------------------------------------------------------------- figures
def _confusion_png(y_true, y_pred, title) -> bytes:
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    classes = sorted(set(y_true) | (set(y_pred) - {UNKNOWN}))
    index = {c: i for i, c in enumerate(classes)}
    m = np.zeros((len(classes), len(classes)))
    for t, p in zip(y_true, y_pred, strict=True):
        if p in index:
            m[index[t], index[p]] += 1
    m = m / np.maximum(m.sum(axis=1, keepdims=True), 1)
    size = max(4, 0.4 * len(classes) + 2)
    fig, ax = plt.subplots(figsize=(size, size))
    ax.imshow(m, cmap="Blues", vmin=0, vmax=1)
    ax.set_xticks(range(len(classes)), classes, rotation=90, fontsize=7)
    ax.set_yticks(range(len(classes)), classes, fontsize=7)
    ax.set_xlabel("predicted")
    ax.set_ylabel("true")
    ax.set_title(title, fontsize=9)
    if len(classes) <= 12:
        for i in range(len(classes)):
            for j in range(len(classes)):
                if m[i, j] > 0:
                    ax.text(j, i, f"{m[i, j]:.2f}", ha="center", va="center", fontsize=6,
                            color="white" if m[i, j] > 0.5 else "black")
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    plt.close(fig)
    return buf.getvalue()


def _bars_png(summaries) -> bytes:
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    keys = sorted({(s["protocol"], s["descriptor"]) for s in summaries})
    order = list(MODELS)
    models = sorted({s["model"] for s in summaries}, key=lambda m: order.index(m) if m in order else 99)
    fig, ax = plt.subplots(figsize=(max(6, 1.3 * len(keys)), 4.8))
    width = 0.8 / max(len(models), 1)
    for j, model in enumerate(models):
        vals, errs = [], []
        for k in keys:
            s = next((s for s in summaries if (s["protocol"], s["descriptor"]) == k and s["model"] == model), None)
            vals.append(100 * s["accuracy"] if s else 0)
            errs.append(100 * (s["std"] or 0) if s else 0)
        ax.bar(np.arange(len(keys)) + j * width, vals, width, yerr=errs, label=model)
    ax.set_xticks(np.arange(len(keys)) + 0.4 - width / 2, [f"{p}\n{d}" for p, d in keys], fontsize=7)
    ax.set_ylabel("accuracy (%)")
    ax.set_ylim(0, 100)
    ax.legend(fontsize=7, ncol=4, loc="upper center", bbox_to_anchor=(0.5, -0.18))
    ax.set_title("accuracy per protocol (random split vs leave-sequence/instance-out)", fontsize=9)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    plt.close(fig)
    return buf.getvalue()


def _curves_png(results) -> bytes | None:
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    curves = [(f"{r.protocol} {r.descriptor} {r.model}", r.splits[0]["history"]) for r in results
              if model_family(r.model) == "dbn" and r.splits and r.splits[0].get("history")]
    if not curves:
        return None
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.5))
    for label, hist in curves:
        axes[0].plot([h["epoch"] for h in hist], [h["loss"] for h in hist], label=label)
        axes[1].plot([h["epoch"] for h in hist], [100 * h["train_error"] for h in hist], label=label)
    axes[0].set_ylabel("training loss")
    axes[1].set_ylabel("training error (%)")
    for ax in axes:
        ax.set_xlabel("epoch")
        ax.set_yscale("log")
    axes[0].legend(fontsize=5)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    plt.close(fig)
    return buf.getvalue()


# --------------------------------------------------------------------------- report
def write_report(results: list[Result], out, *, command: str = "", timings: dict | None = None,
                 parameters: dict | None = None, data_note: str = "", scenes=None) -> Path:
    """Write report.md, report.html (self-contained), metrics.json and figures/*.png into ``out``.

    ``scenes`` (a :class:`dbn3d.detection.ScenesEvaluation`) adds the scene section."""
    out = Path(out)
    figures = out / "figures"
    summaries = [r.summary() for r in results]
    images = {}

    def add_image(name, data):
        if data:
            atomic_write_bytes(figures / name, data)
            images[name] = data

    md = ["# dbn3d evaluation report", ""]
    if data_note:
        md += [data_note, ""]
    md += ["## Accuracy per protocol, descriptor and model", "",
           "Accuracies in %, with the 95% Wilson interval over test views; trial protocols give mean ± std "
           "over trials. `unknown`: test views without any descriptor (counted as errors).", ""]
    rows = [{**s, "accuracy %": 100 * s["accuracy"], "± std": None if s["std"] is None else 100 * s["std"],
             "95% CI": f"{100 * s['ci95'][0]:.1f}–{100 * s['ci95'][1]:.1f}", "views": s["n_test_views"],
             "unknown": s["n_unknown"], "fit s": s["fit_seconds"]} for s in summaries]
    md.append(md_table(rows, ["protocol", "descriptor", "model", "accuracy %", "± std", "95% CI", "views", "unknown",
                               "fit s"], {"accuracy %": "{:.1f}", "± std": "{:.1f}", "fit s": "{:.0f}"}))
    # descriptor comparison: one row per (protocol, model), one column per descriptor
    labels = sorted({s["descriptor"] for s in summaries}, key=lambda d: (d.count("+"), d))
    if len(labels) > 1:
        md += ["", "## Descriptors compared", "",
               "Accuracy % of each model on each descriptor (local, whole-view, and both fused: the Recognizer's "
               f"`fusion`); the whole-view descriptor alone is classified by `{GLOBAL_MODEL}` (a standardised "
               "logistic regression), shown in every row of its protocol.", ""]
        comp = []
        for protocol in sorted({s["protocol"] for s in summaries}):
            group = [s for s in summaries if s["protocol"] == protocol]
            for model in sorted({s["model"] for s in group if s["model"] != GLOBAL_MODEL}) or [GLOBAL_MODEL]:
                row = {"protocol": protocol, "model": model, **dict.fromkeys(labels)}
                for s in group:
                    if s["model"] in (model, GLOBAL_MODEL):
                        row[s["descriptor"]] = 100 * s["accuracy"]
                comp.append(row)
        md.append(md_table(comp, ["protocol", "model", *labels], {d: "{:.1f}" for d in labels}))
    # best DBN vs best baseline per (protocol, descriptor)
    md += ["", "## DBN against the best baseline on the same features", ""]
    verdicts = []
    for key in sorted({(s["protocol"], s["descriptor"]) for s in summaries}):
        group = [s for s in summaries if (s["protocol"], s["descriptor"]) == key]
        dbn = [s for s in group if model_family(s["model"]) == "dbn"]
        base = [s for s in group if model_family(s["model"]) == "baseline"]
        if dbn and base:
            bd, bb = max(dbn, key=lambda s: s["accuracy"]), max(base, key=lambda s: s["accuracy"])
            gap = 100 * (bd["accuracy"] - bb["accuracy"])
            verdicts.append({"protocol": key[0], "descriptor": key[1], "best DBN": f"{bd['model']} {100 * bd['accuracy']:.1f}",
                             "best baseline": f"{bb['model']} {100 * bb['accuracy']:.1f}",
                             "DBN - baseline (points)": f"{gap:+.1f}",
                             "verdict": "DBN at least as good" if gap >= 0 else f"DBN worse by {-gap:.1f} points"})
    md.append(md_table(verdicts, ["protocol", "descriptor", "best DBN", "best baseline", "DBN - baseline (points)",
                                   "verdict"]) if verdicts else "(no baseline was run)")
    # paper tables 2 and 3
    for protocol, table_name in (("paper-instance", "Table 2 (instance recognition)"),
                                 ("paper-category", "Table 3 (categorisation)")):
        for r in results:
            if r.protocol == protocol and r.model == "dbn-paper":
                s = r.splits[0]
                rows = class_table(s["y_true"], s["y_pred"])
                avg = {"class": "average", "obj/c": sum(x["obj/c"] for x in rows), "TP": sum(x["TP"] for x in rows),
                       "FN": sum(x["FN"] for x in rows), "recall": float(np.mean([x["recall"] for x in rows])),
                       "precision": float(np.nanmean([x["precision"] for x in rows]))}
                md += ["", f"## The paper's {table_name}, our run: {r.descriptor.upper()}, DBNClassifier.paper()", ""]
                md.append(md_table(rows + [avg], ["class", "obj/c", "TP", "FN", "wrong class", "recall", "precision"],
                                    {"recall": "{:.3f}", "precision": "{:.3f}"}))
    # published figures
    md += ["", "## Tables 4 and 6: published figures (other data, other features: not our measurements)", ""]
    for task in ("instance", "category"):
        ours = {s["descriptor"]: 100 * s["accuracy"] for s in summaries
                if s["protocol"] == f"paper-{task}" and s["model"] == "dbn-paper"}
        rows = [{"method": k, "shape": v[0], "shape + colour": v[1]} for k, v in PUBLISHED[task].items()]
        rows.append({"method": "**dbn3d, this run (generated or given data)**", "shape": ours.get("shot"),
                     "shape + colour": ours.get("cshot")})
        md += [f"### {task} recognition (published, %)", "",
               md_table(rows, ["method", "shape", "shape + colour"], {"shape": "{:.1f}", "shape + colour": "{:.1f}"}), ""]
    if scenes is not None:
        md += ["", scenes.markdown()]
        add_image("scenes_worst.png", scenes.worst_frames_png())
    # figures
    for r in results:
        if r.model == "dbn-paper" or r.protocol == "cross-style":
            s = r.splits[0]
            name = f"confusion_{r.protocol}_{r.descriptor}_{r.model}.png".replace(" ", "_")
            add_image(name, _confusion_png(s["y_true"], s["y_pred"], f"{r.protocol} {r.descriptor} {r.model}"))
    add_image("accuracy_per_protocol.png", _bars_png(summaries))
    add_image("training_curves.png", _curves_png(results))
    md += ["## Figures", ""] + [f"![{n}](figures/{n})" for n in images] + [""]
    if timings:
        md += ["## Time per stage (seconds)", "", md_table([{"stage": k, "seconds": v} for k, v in timings.items()],
                                                            ["stage", "seconds"], {"seconds": "{:.1f}"}), ""]
    md += ["## Command and parameters", "", f"    {command}", "", "```json", json.dumps(parameters or {}, indent=1),
           "```", ""]
    atomic_write_text(out / "report.md", "\n".join(md))
    html = _html("\n".join(md), images)
    atomic_write_text(out / "report.html", html)
    metrics = {"summaries": summaries, "timings": timings or {}, "parameters": parameters or {}, "command": command,
               "scenes": None if scenes is None else {"summary": scenes.summary(), "metrics": scenes.metrics},
               "results": [{"protocol": r.protocol, "descriptor": r.descriptor, "model": r.model, "task": r.task,
                            "splits": r.splits} for r in results]}
    atomic_write_text(out / "metrics.json", json.dumps(metrics, indent=1, default=float))
    return out / "report.md"


def _html(markdown: str, images: dict) -> str:
    """A small self-contained HTML rendering of the report (tables, headings, embedded PNGs)."""
    import html as h

    body, in_table, in_code = [], False, False
    for line in markdown.splitlines():
        if line.startswith("```"):
            body.append("</pre>" if in_code else "<pre>")
            in_code = not in_code
            continue
        if in_code:
            body.append(h.escape(line))
            continue
        if line.startswith("|"):
            cells = [c.strip() for c in line.strip("|").split("|")]
            if all(set(c) <= {"-"} for c in cells):
                continue
            if not in_table:
                body.append("<table>")
                in_table = True
                body.append("<tr>" + "".join(f"<th>{h.escape(c)}</th>" for c in cells) + "</tr>")
            else:
                body.append("<tr>" + "".join(f"<td>{h.escape(c).replace('**', '')}</td>" for c in cells) + "</tr>")
            continue
        if in_table:
            body.append("</table>")
            in_table = False
        if line.startswith("!["):
            name = line[line.index("(") + 1:-1].split("/")[-1]
            data = base64.b64encode(images[name]).decode()
            body.append(f'<p><img alt="{name}" src="data:image/png;base64,{data}"></p>')
        elif line.startswith("#"):
            level = len(line) - len(line.lstrip("#"))
            body.append(f"<h{level}>{h.escape(line[level:].strip())}</h{level}>")
        elif line.startswith("    "):
            body.append(f"<pre>{h.escape(line.strip())}</pre>")
        elif line.strip():
            body.append(f"<p>{h.escape(line)}</p>")
    if in_table:
        body.append("</table>")
    style = ("body{font-family:sans-serif;max-width:1100px;margin:2em auto}table{border-collapse:collapse;"
             "font-size:12px}td,th{border:1px solid #ccc;padding:2px 6px}img{max-width:100%}")
    return f"<!doctype html><html><head><meta charset='utf-8'><title>dbn3d report</title><style>{style}</style>" \
           f"</head><body>{''.join(body)}</body></html>"
