"""``dbn3d train``, ``evaluate``, ``bench`` and ``demo``: models from feature stores, and their measurement."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from .._atomic import FolderLock
from ..errors import OutputLockedError
from ._common import (
    _SMOOTHING_HELP,
    _check_part_flag,
    _count,
    _floor,
    _given,
    _non_negative,
    _output_folder,
    _part_names,
    _smoothing,
    _threshold,
    add_threads_option,
)


def _classifier_from_args(args):
    from ..learn import DBNClassifier
    from ..learn.models import MODELS, make_model

    if args.model is not None:
        if MODELS[args.model].family != "dbn":
            if args.hidden or args.epochs is not None or args.pretrain_epochs is not None:
                raise ValueError(f"--hidden, --epochs and --pretrain-epochs set a DBN; --model {args.model} is not one")
            return make_model(args.model, seed=args.seed)
        model = make_model(args.model, seed=args.seed)
        overrides = {"verbose": 0 if args.quiet else 1}
        if args.hidden:
            overrides["hidden_layer_sizes"] = tuple(args.hidden)
        if args.epochs is not None:
            overrides["epochs"] = args.epochs
        if args.pretrain_epochs is not None:
            overrides["pretrain_epochs"] = args.pretrain_epochs
        return model.set_params(**overrides)
    preset = getattr(DBNClassifier, args.preset)
    overrides = {"verbose": 0 if args.quiet else 1, "random_state": args.seed}
    if args.hidden:
        overrides["hidden_layer_sizes"] = tuple(args.hidden)
    if args.epochs is not None:
        overrides["epochs"] = args.epochs
    if args.pretrain_epochs is not None and args.preset != "nolearn":
        overrides["pretrain_epochs"] = args.pretrain_epochs
    return preset(**overrides)


def _local_part_from_args(args):
    """``--local-part``; left out: :func:`dbn3d.evaluate.default_local_part` of the model (the rule of
    ``dbn3d evaluate``, so that a trained model is the one its evaluation measured)."""
    from ..evaluate import default_local_part

    part = args.local_part or default_local_part(args.model or f"dbn-{args.preset}")
    return None if part == "whole" else part


def cmd_train(args) -> int:
    from ..store import FeatureStore

    store = FeatureStore(args.store)
    store.verify()  # a model must not say it was trained on rows the store no longer holds
    _check_part_flag(store, "local", args.local_part)
    _check_part_flag(store, "global", args.global_part)
    _output_folder(args.output)
    from .._atomic import FolderLock
    from ..errors import OutputLockedError

    # held while it trains: a second train into the folder is refused now, not after its training
    with FolderLock(args.output, error=OutputLockedError, doing="another dbn3d run is writing a model into this folder"):
        return _train_into(args, store)


def _train_into(args, store) -> int:
    from .._validation import check_training_classes
    from ..pipeline import Recognizer
    from ..protocols import Split, check_split, make_splits, task_groups, task_of, validation_groups

    f = store.features
    labels = store.labels(args.task)
    fusion = args.fusion or ("fused" if store.global_descriptors is not None else "local")
    if fusion != "local" and store.global_descriptors is None:
        raise ValueError(f"{args.store}: --fusion {fusion} needs global descriptors; this store has none "
                         "(extract it again with dbn3d >= 0.2)")
    if args.split == "all":
        train, test = np.arange(len(store)), np.array([], dtype=int)
        groups = task_groups(args.task, store.views, train)
    else:
        if args.task == "instance" and task_of(args.split) == "category":
            raise ValueError(f"--split {args.split} tests on instances left out of training, which an instance "
                             "model cannot name; use --task category")
        split = make_splits(args.split, store.views, seed=args.seed)[0]
        # test classes no training view has would make the test accuracy it reports a false one
        check_split(Split(split.train, split.test, args.task, split.name), store.views, where=args.store,
                    need_test=False)
        train, test = split.train, split.test
        groups = validation_groups(args.split, store.views, train)
    check_training_classes(labels[train], task=args.task, where=args.store if args.split == "all" else
                           f"{args.store} (the training part of --split {args.split})")
    recognizer = Recognizer.from_store(store, aggregate=args.aggregate if f["aggregate"] != "global" else "global",
                                       classifier=_classifier_from_args(args),
                                       max_descriptors_per_view=args.max_descriptors_per_view,
                                       max_descriptors=args.max_descriptors, random_state=args.seed, fusion=fusion,
                                       unknown_threshold=args.unknown_threshold,
                                       calibration=None if args.calibration == "none" else args.calibration,
                                       **_given(proba_floor=args.proba_floor, global_smoothing=args.global_smoothing),
                                       local_part=_local_part_from_args(args),
                                       global_part=None if args.global_part == "whole" else args.global_part)
    recognizer.fit_descriptors(store.per_view(train), labels[train], groups=groups, progress=not args.quiet,
                               global_descriptors=store.globals(train) if fusion != "local" else None)
    replaced = (Path(args.output) / "recognizer.json").exists()  # said, not done silently
    recognizer.save(args.output)
    line = f"{args.output}: {len(recognizer.classes_)} classes ({args.task}), trained on {len(train)} views " \
           f"({recognizer.n_descriptors_fit_} descriptors, {recognizer.n_unknown_fit_} views without any)"
    if replaced:
        line += "; it replaces the model that was in the folder"
    if len(test):
        G = store.globals(test) if fusion != "local" else None
        predicted = recognizer.labels_from_proba(recognizer.proba_from_descriptors(store.per_view(test), G), None, G)
        line += f"; {args.split} test accuracy {np.mean(predicted == labels[test]):.4f} on {len(test)} views"
    print(line)
    print(_choices_line(recognizer))
    return 0


def _choices_line(recognizer) -> str:
    """What the fit chose on its held-out training views, in one line (or that it chose nothing)."""
    chosen = (getattr(recognizer, "selection_", None) or {}).get("chosen")
    threshold = recognizer.unknown_threshold_
    said = f"unknown below {threshold:.3f}" if threshold is not None else "no unknown threshold"
    if chosen is None:
        weight = f"keypoint weight {recognizer.fusion_weight_:g}; " if recognizer.fusion == "fused" else ""
        return f"  chosen: nothing on held-out views (too few of them: fixed settings); {weight}{said}"
    fusion = recognizer.fusion
    parts = [f"keypoint weight {chosen['weight']:g}"] if fusion == "fused" else []
    if fusion != "global":
        parts.append(f"keypoints read {chosen['local_part'] or 'all'}")
    if fusion != "local":
        parts.append(f"whole view reads {chosen['global_part'] or 'all'}")
    if chosen["params"]:
        parts.append(", ".join(f"{k} {v}" for k, v in chosen["params"].items()))
    if "temperature" in chosen:
        parts.append(f"temperature {chosen['temperature']:.2f}")
    return (f"  chosen on {recognizer.selection_['n_validation_views']} held-out training views "
            f"(validation accuracy {chosen['accuracy']:.3f}): " + "; ".join(parts) + f"; {said}")


def cmd_evaluate(args) -> int:
    import shlex

    from ..evaluate import MODELS, check_protocol, descriptor_label, evaluate_all, write_report
    from ..store import FeatureStore

    store = FeatureStore(args.store)
    _check_part_flag(store, "local", args.local_part)
    from ..learn.models import DEFAULT_MODEL

    # "default": the Recognizer's default classifier, by the registry's name for it
    models = list(dict.fromkeys(DEFAULT_MODEL if m == "default" else m for m in (args.models or list(MODELS))))
    trials = None
    if args.trials:
        from ..datasets.washington import read_trials

        trials = read_trials(args.trials)
    if "cross-style" in args.protocol and not args.test_store:
        raise ValueError("--protocol cross-style needs --test-store STORE")
    test_store = FeatureStore(args.test_store) if args.test_store else None
    for opened in (store, test_store):  # before any fit: the kept runs are keyed by what the stores say they hold
        if opened is not None:
            opened.verify()
    for fusion in args.fusion:  # a fusion the store cannot feed fails now too
        descriptor_label(store, fusion)
    for protocol in args.protocol:  # every protocol the store cannot hold fails now, not after the others' fits
        check_protocol(store, protocol, seed=args.seed, trials=trials, n_trials=args.n_trials, test_store=test_store)
    _output_folder(args.output)
    # one evaluation a report folder: two would prune each other's kept runs and overwrite the report
    with FolderLock(args.output, error=OutputLockedError, doing="another dbn3d evaluate is writing this report"):
        def said(result, bar):
            s = result.summary()
            bar.write(f"{result.protocol:<16} {s['descriptor']:<20} {s['model']:<20} {100 * s['accuracy']:.1f}%"
                      + (f" ± {100 * s['std']:.1f}" if s["std"] is not None else ""), file=sys.stdout)

        # every finished run is kept in OUT/runs: an evaluation stopped part-way resumes where it stopped
        results, cache = evaluate_all(
            store, args.protocol, models, args.fusion, folder=Path(args.output) / "runs", test_store=test_store,
            trials=trials, n_trials=args.n_trials, seed=args.seed, max_descriptors_per_view=args.max_descriptors_per_view,
            max_descriptors=args.max_descriptors, proba_floor=args.proba_floor, local_part=args.local_part,
            global_smoothing=args.global_smoothing, reuse=not args.fresh, workers=args.workers,
            scheduler=args.scheduler, progress=not args.quiet, on_result=said)
        report = write_report(results, args.output, command="dbn3d " + " ".join(shlex.quote(a) for a in sys.argv[1:]),
                              parameters=vars(args) | {"func": None})
        cache.prune()  # runs of other dbn3d code or store contents; those of other models or settings stay
        print(f"report: {report}" + (f" ({cache.reused} of {len(cache.used)} runs reused from {cache.folder})"
                                     if cache.reused else ""))
        return 0


def cmd_bench(args) -> int:
    from ..bench import BENCHMARKS, DEFAULT_DATA

    if args.which != "all" and args.which not in BENCHMARKS:
        raise ValueError(f"unknown benchmark {args.which!r}; choose from all, {', '.join(BENCHMARKS)}")
    names = list(BENCHMARKS) if args.which == "all" else [args.which]
    data = DEFAULT_DATA if args.data is None else Path(args.data)
    if not (data / "washington").is_dir():
        raise ValueError(f"{data}: not the benchmarks' data folder (it has no washington/); pass --data with "
                         "the tests/data folder of a source checkout")
    for name in names:
        kwargs = {"data": data}
        if args.repeats:
            kwargs["repeats"] = args.repeats
        print(BENCHMARKS[name](**kwargs))
        print()
    return 0


def cmd_demo(args) -> int:
    from ..demo import run_demo

    return run_demo(out=_output_folder(args.out), size=args.size, workers=args.workers, seed=args.seed)


def add_commands(sub) -> None:
    """Add ``train``, ``evaluate``, ``bench``, ``demo`` to the subparsers ``sub``."""
    from ..learn.models import DEFAULT_MODEL, MODELS

    p = sub.add_parser("train", help="train a Recognizer from a feature store",
                       description="No re-extraction: the descriptors come from the store.")
    p.add_argument("store", metavar="STORE", help="a feature store (dbn3d extract)")
    p.add_argument("-o", "--output", required=True, metavar="MODEL", help="the model folder to write")
    p.add_argument("--task", choices=["instance", "category"], default="category", help="what to name: the object instance or its category (default: category)")
    p.add_argument("--split", default="all", help="all, or a protocol whose train part is used: paper-instance, "
                   "paper-category, lai-instance, lai-acf, lai-category (its test accuracy is printed)")
    p.add_argument("--model", choices=list(MODELS), default=None,
                   help="any registered model (default: the DBN of --preset); e.g. rbf-svm, random-forest. "
                   "Saved without pickle: DBNs as safetensors, the others with skops")
    p.add_argument("--preset", choices=["regularized", "paper", "nolearn"], default="regularized",
                   help="DBN preset (default regularized: the Recognizer's default; paper and nolearn reproduce "
                        "the paper's Table 1 and nolearn's DBN)")
    p.add_argument("--hidden", type=_count, nargs="+", default=None, help="hidden layer sizes (default 600 600)")
    p.add_argument("--epochs", type=_count, default=None, help="fine-tuning epochs (>= 1: without any, the "
                   "output layer is its random initial weights)")
    p.add_argument("--pretrain-epochs", type=_non_negative, default=None, help="CD-1 epochs per RBM; 0: no pre-training (default: the preset's)")
    p.add_argument("--aggregate", choices=["mean_log_proba", "vote"], default="mean_log_proba", help="how the keypoints' posteriors make the view's (default: mean_log_proba)")
    p.add_argument("--proba-floor", type=_floor, default=None, metavar="P",
                   help="mean_log_proba floors each keypoint's posterior at P (default: the Recognizer's, 1e-12, "
                        "the plain product); 1e-4: no keypoint can veto a class, better with --fusion local")
    p.add_argument("--global-smoothing", type=_smoothing, default=None, metavar="S",
                   help=_SMOOTHING_HELP.format(whose="a fused model's"))
    p.add_argument("--fusion", choices=["local", "global", "fused"], default=None,
                   help="what decides a view (default: fused when the store has global descriptors, else local)")
    p.add_argument("--local-part", choices=["auto", "whole", *_part_names("local")], default=None,
                   help="the columns of the keypoint descriptor the classifier reads: whole, one part (CSHOT: shot, "
                        "its shape values), or auto: chosen with the fusion weight on held-out training views "
                        "(default: auto for the default model, whole for any other, as dbn3d evaluate)")
    p.add_argument("--global-part", choices=["auto", "whole", *_part_names("global")], default="auto",
                   help="the columns of the whole-view descriptor its classifier reads: whole, one part (colour-shape: "
                        "colour, shape), or auto: chosen with the fusion weight on held-out training views")
    p.add_argument("--unknown-threshold", type=_threshold, default=None, metavar="T|auto",
                   help="open set: answer 'unknown' below this highest posterior; auto = chosen on held-out "
                        "training views so that 5%% of the known views are rejected (default: always a class)")
    p.add_argument("--calibration", choices=("none", "temperature"), default="none",
                   help="temperature: scale the posteriors by a temperature fitted on held-out training views, "
                        "so that the printed confidence follows the accuracy (default none)")
    p.add_argument("--max-descriptors-per-view", type=_count, default=None, help="keep at most this many descriptors of each training view (default: all)")
    p.add_argument("--max-descriptors", type=_count, default=None,
                   help="training budget: at most ceil(N / training views) descriptors of each view")
    p.add_argument("--seed", type=int, default=0, help="random seed (default: 0)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    add_threads_option(p)
    p.set_defaults(func=cmd_train)

    p = sub.add_parser("evaluate", help="protocols x models on a feature store, with a report",
                       description="Train and test each model under each protocol on stored features.")
    p.add_argument("store", metavar="STORE", help="a feature store (dbn3d extract)")
    p.add_argument("--protocol", nargs="+", required=True,
                   choices=["paper-instance", "paper-category", "lai-instance", "lai-acf", "lai-category", "cross-style"],
                   help="the train/test splits (docs/washington.md); several run one after another")
    p.add_argument("-o", "--output", required=True, metavar="REPORT", help="the report folder (report.md, report.html, figures/, runs/)")
    p.add_argument("--models", nargs="+", choices=["default", *MODELS], default=None, metavar="MODEL",
                   help=f"'default' (the Recognizer's default classifier, {DEFAULT_MODEL}) or registered models "
                        f"(default: every model: {', '.join(MODELS)})")
    p.add_argument("--test-store", default=None, help="for cross-style: the store to test on")
    p.add_argument("--trials", default=None, help="the official lai-category trials: the dataset's "
                   "testinstance_ids.txt, or a folder of trial_*.txt")
    p.add_argument("--n-trials", type=_count, default=3, help="seeded trials when --trials is not given")
    p.add_argument("--max-descriptors-per-view", type=_count, default=None,
                   help="descriptors of each training view (default: all, or as --max-descriptors allows)")
    p.add_argument("--max-descriptors", type=_count, default=5000,
                   help="training budget: at most ceil(N / training views) descriptors of each view (default 5000)")
    p.add_argument("--seed", type=int, default=0, help="random seed (default: 0)")
    p.add_argument("--fusion", nargs="+", choices=["local", "global", "fused"], default=["local"],
                   help="features deciding a view: local descriptors (default), the whole-view descriptor, or both")
    p.add_argument("--proba-floor", type=_floor, default=None, metavar="P",
                   help="every model's keypoint posteriors floored at P before the mean log-posterior (default: the "
                        "Recognizer's, 1e-12)")
    p.add_argument("--global-smoothing", type=_smoothing, default=None, metavar="S",
                   help=_SMOOTHING_HELP.format(whose="every fused model's"))
    p.add_argument("--local-part", choices=["auto", "whole", *_part_names("local")], default=None,
                   help="the columns of the keypoint descriptor every model reads: whole, one part (CSHOT: shot), or "
                        "auto: chosen on held-out training views (default: auto for the default model, whole for "
                        "the others)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--fresh", action="store_true", help="make every run again (the runs kept in OUT/runs of an "
                   "earlier, stopped evaluation are replaced, not reused)")
    p.add_argument("--workers", type=_count, default=1,
                   help="local processes making the runs side by side (a Dask LocalCluster when > 1; one torch "
                        "thread each)")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="make the runs on a Dask scheduler's workers, e.g. tcp://host:8786 (the stores on a shared "
                        "file system)")
    add_threads_option(p)
    p.set_defaults(func=cmd_evaluate)

    p = sub.add_parser("bench", help="benchmarks side by side with PCL (pclref), as ratios",
                       description="Time dbn3d and PCL (shared/tools/pclref, if built) on the same data in one run.")
    p.add_argument("which", nargs="?", default="all", help="all, or one of dbn3d.bench.BENCHMARKS (io, sift, shot, "
                   "dbn, predict, global, fpfh, scene, normals)")
    p.add_argument("--data", default=None,
                   help="folder with pcl/ and pclref/ test data (default: the source checkout's tests/data)")
    p.add_argument("--repeats", type=int, default=0, help="runs per measurement (median); default per benchmark")
    p.set_defaults(func=cmd_bench)

    p = sub.add_parser("demo", help="run the main job on the embedded default data and print a report")
    p.add_argument("--out", default="demo-out", help="output folder (default demo-out)")
    size = p.add_mutually_exclusive_group()
    size.add_argument("--quick", dest="size", action="store_const", const="quick", default="standard",
                      help="a smoke run: a small dataset and small models (about 1 minute)")
    size.add_argument("--full", dest="size", action="store_const", const="full",
                      help="every model on SHOT, CSHOT and FPFH at full size (about 35 minutes; default: every stage "
                           "on a dataset sized to finish in about 5 minutes)")
    p.add_argument("--workers", type=_count, default=2, help="processes for generating and extracting (default: 2)")
    p.add_argument("--seed", type=int, default=0, help="random seed (default: 0)")
    p.set_defaults(func=cmd_demo)
