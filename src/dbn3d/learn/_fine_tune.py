"""The fine-tuning loops of :class:`~dbn3d.learn.dbn.DBNClassifier`, over the estimator's state
(its network ``_net``, minibatches, generator, ``history_`` and settings): backprop epochs with
early stopping on held-out rows, and the up-down (contrastive wake-sleep) epochs of Hinton,
Osindero and Teh (2006)."""

from __future__ import annotations

import sys
import time

import numpy as np
import torch

from ._networks import UpDown
from ._torch import epoch_progress
from .rbm import check_finite


def train_epochs(est, n_epochs, batches, y, optimizer, lr0, epoch0=0, rows=None, validation=None):
    """Fine-tune ``est._net`` by backprop for ``n_epochs`` on ``rows`` of ``batches`` (all when None). With
    ``validation`` (row indices), stop once its loss has not improved for
    ``n_iter_no_change`` epochs and put back the weights of the best epoch."""
    lr = lr0
    replacement = est.minibatches == "replacement"
    progress = epoch_progress(n_epochs, est.verbose)
    best = ((np.inf, np.inf), 0, None)  # (validation error, loss), epoch, weights
    for epoch in range(n_epochs):
        for group in optimizer.param_groups:
            group["lr"] = lr
        start = time.perf_counter()
        total, wrong, seen = 0.0, 0, 0
        for idx in batches.epoch(int(est.batch_size), est._rng, replacement=replacement, rows=rows):
            v = batches.take(idx)
            target = y[torch.from_numpy(idx).to(est._device)]
            logits = est._net.logits(v, train=True)
            loss = torch.nn.functional.cross_entropy(logits, target,
                                                     label_smoothing=float(est.label_smoothing))
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()
            total += float(loss.detach()) * len(idx)
            wrong += int((logits.argmax(1) != target).sum())
            seen += len(idx)
        record = {"epoch": epoch0 + epoch + 1, "loss": total / seen, "train_error": wrong / seen,
                  "learning_rate": lr, "seconds": time.perf_counter() - start}
        check_finite(record["loss"], "DBN", record["epoch"], lr, "learning_rate", "fine-tuning")
        if validation is not None:
            record["validation_loss"], record["validation_error"] = evaluate_rows(est, batches, y, validation)
        est.history_.append(record)
        if est.verbose:
            progress.update(1)
            extra = (f", validation loss {record['validation_loss']:.4f} err {record['validation_error']:.4f}"
                     if validation is not None else "")
            progress.write(f"Epoch {record['epoch']}: loss {record['loss']:.6f}, err {record['train_error']:.4f}"
                           f"{extra}, (lr {lr:.6g}) {record['seconds']:.2f}s", file=sys.stdout)
        lr *= float(est.learning_rate_decay)
        if validation is not None:  # the validation error decides, its loss breaks ties
            score = (record["validation_error"], record["validation_loss"])
            if score < best[0]:
                best = (score, epoch + 1, [t.detach().clone() for t in est._net.tensors()])
            elif epoch + 1 - best[1] >= int(est.n_iter_no_change):
                break
    progress.close()
    if validation is not None and best[2] is not None:
        with torch.no_grad():
            for t, saved in zip(est._net.tensors(), best[2], strict=True):
                t.copy_(saved)
        est.best_epoch_ = best[1]
    return lr


def evaluate_rows(est, batches, y, rows, chunk=4096):
    """Mean cross-entropy and error of the network (no dropout) on ``rows``."""
    total, wrong = 0.0, 0
    with torch.no_grad():
        for start in range(0, len(rows), chunk):
            idx = rows[start:start + chunk]
            target = y[torch.from_numpy(idx).to(est._device)]
            logits = est._net.logits(batches.take(idx))
            total += float(torch.nn.functional.cross_entropy(logits, target, reduction="sum"))
            wrong += int((logits.argmax(1) != target).sum())
    return total / len(rows), wrong / len(rows)


def up_down_epochs(est, layers):
    """Contrastive wake-sleep fine-tuning (:class:`~dbn3d.learn._networks.UpDown`)."""
    est._net = net = UpDown.from_pretrained(layers, len(est.classes_))
    lr = est._pretrain_lr()
    y = est._y.cpu().numpy()
    progress = epoch_progress(int(est.epochs), est.verbose)
    with torch.no_grad():
        for epoch in range(int(est.epochs)):
            start = time.perf_counter()
            for idx in est._batches.epoch(int(est.batch_size), est._rng):
                labels = est._one_hot(est._y[torch.from_numpy(idx).to(est._device)])
                net.step(est._batches.take(idx), labels, lr=lr, l2=est.l2,
                         gaussian_visible=est.visible == "gaussian", gen=est._gen)
            proba = net.proba(est._batches)
            err = float((proba.argmax(1) != y).mean())
            record = {"epoch": epoch + 1, "loss": float(-np.log(np.maximum(proba[np.arange(len(proba)), y],
                                                                           1e-12)).mean()),
                      "train_error": err, "learning_rate": lr, "seconds": time.perf_counter() - start}
            check_finite(record["loss"], "DBN", epoch + 1, lr, "pretrain_learning_rate", "up-down fine-tuning")
            est.history_.append(record)
            if est.verbose:
                progress.update(1)
                progress.write(f"Epoch {epoch + 1}: loss {record['loss']:.6f}, err {err:.4f}, "
                               f"(lr {lr:.6g}) {record['seconds']:.2f}s", file=sys.stdout)
    progress.close()
