"""The report: Markdown and self-contained HTML (markdown-it-py), ``metrics.json`` and the PNG
figures of a set of experiment results (:mod:`dbn3d.evaluate`), plus the tables other reports
share (:func:`md_table`); every figure is drawn with :func:`dbn3d.render.pyplot` and ends in
:func:`dbn3d.render.figure_png`.
"""

from __future__ import annotations

import base64
import json
from pathlib import Path

import numpy as np

from ._atomic import atomic_write_bytes, atomic_write_text
from .learn.models import DEFAULT_MODEL, GLOBAL_MODEL, MODELS, model_family
from .openset import UNKNOWN
from .render import figure_png, pyplot

__all__ = ["write_report", "md_table", "class_table", "PUBLISHED"]

# Published figures (accuracy %, 10 categories unless noted), quoted from the papers; never ours.
PUBLISHED = {
    "instance": {"Lai et al. 2011 (SHOT-like shape / with colour)": (51.2, 90.6), "Bo et al. 2011": (54.3, 84.5),
                 "Schwarz et al. 2015": (None, 94.1), "the paper (SHOT / CSHOT)": (98.6, 99.7)},
    "category": {"Lai et al. 2011": (64.7, 83.8), "Bo et al. 2011": (78.8, 86.2),
                 "Schwarz et al. 2015": (None, 89.4), "the paper (SHOT / CSHOT)": (97.3, 99.0)},
}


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
    """A Markdown table of ``rows`` (dicts) in the columns ``cols``; ``fmt`` maps a column to its
    format string (default ``"{}"``); a missing or None cell is empty. The one table writer of the
    reports and the benchmarks."""
    fmt = fmt or {}
    out = ["| " + " | ".join(cols) + " |", "|" + "|".join("---" for _ in cols) + "|"]
    for r in rows:
        out.append("| " + " | ".join(fmt.get(c, "{}").format(r.get(c, "")) if r.get(c, "") is not None else ""
                                     for c in cols) + " |")
    return "\n".join(out)


# -------------------------------------------------------------------------- figures
def _confusion_runs(results) -> list:
    """The runs whose confusion matrix (of the first split) the report draws: for every protocol and
    descriptor, the default model's and the paper's DBN (``dbn-paper``) where they ran, else the
    most accurate model's, so that every evaluation has its pictures, whichever models it ran."""
    groups: dict = {}
    for r in results:
        if r.splits and r.splits[0]["y_true"]:
            groups.setdefault((r.protocol, r.descriptor), []).append(r)
    chosen = []
    for runs in groups.values():
        named = [r for r in runs if r.model in (DEFAULT_MODEL, "dbn-paper")]
        chosen += named or [max(runs, key=lambda r: r.summary()["accuracy"])]
    return chosen


def _confusion_png(y_true, y_pred, title) -> bytes:
    plt = pyplot()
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
    return figure_png(fig)


def _bars_png(summaries) -> bytes:
    plt = pyplot()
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
    return figure_png(fig)


def _curves_png(results) -> bytes | None:
    plt = pyplot()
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
    return figure_png(fig)


# --------------------------------------------------------------------------- report
def write_report(results: list, out, *, command: str = "", timings: dict | None = None,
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
           f"over trials. (default): the Recognizer's default classifier ({DEFAULT_MODEL}). `unknown`: test views without any descriptor (counted as errors).", ""]
    rows = [{**s, "model": s["model"] + (" (default)" if s["model"] == DEFAULT_MODEL else ""),
             "accuracy %": 100 * s["accuracy"], "± std": None if s["std"] is None else 100 * s["std"],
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
    for r in _confusion_runs(results):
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
    """The report as one self-contained HTML page: CommonMark with tables (markdown-it-py), the
    figures embedded as data URIs."""
    import re

    from markdown_it import MarkdownIt

    body = MarkdownIt("commonmark").enable("table").render(markdown)

    def embed(match):
        name = match.group(1).split("/")[-1]
        if name not in images:
            return match.group(0)
        return f'src="data:image/png;base64,{base64.b64encode(images[name]).decode()}"'

    body = re.sub(r'src="(figures/[^"]+)"', embed, body)
    style = ("body{font-family:sans-serif;max-width:1100px;margin:2em auto}table{border-collapse:collapse;"
             "font-size:12px}td,th{border:1px solid #ccc;padding:2px 6px}img{max-width:100%}")
    return f"<!doctype html><html><head><meta charset='utf-8'><title>dbn3d report</title><style>{style}</style>" \
           f"</head><body>{body}</body></html>"
