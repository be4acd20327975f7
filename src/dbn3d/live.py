"""A recording replayed at its own rate, as a robot's camera delivers it: ``dbn3d scene --live``.

Each message is due at its stamp (the first message's at the start, the rest at their offsets
from it). A frame is processed when the consumer is free; messages that fell due while it was
busy wait in a queue of one, as for a ROS subscriber with ``queue_size=1``: a newer one replaces
an older one, which is *dropped*, so the answers never fall behind the camera. A frame's latency
is the time from its due time to the end of its processing.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable, Iterator

import numpy as np

__all__ = ["paced", "LatencyStats"]


def paced(items: Iterable, stamp_ns: Callable, clock=time.monotonic, sleep=time.sleep) -> Iterator[tuple]:
    """Yield ``(item, due, dropped)`` for every item, in order, at the recording's rate.

    ``stamp_ns(item)`` is the item's stamp (ns), or None for an item that is passed on at once
    (an error, a frame without a stamp). ``due`` is the clock time it fell due. The consumer
    processes a non-dropped item before it asks for the next one: of the items that fell due
    while it was busy, the newest is handed out next and the others are dropped.
    """
    t0 = s0 = None
    free = None  # clock time the consumer last became free
    queued = None  # (item, due): the newest item that fell due while the consumer was busy
    for item in items:
        stamp = stamp_ns(item)
        if stamp is None:
            yield item, clock(), False
            continue
        if t0 is None:
            t0, s0 = clock(), stamp
        due = t0 + (stamp - s0) / 1e9
        if free is not None and due <= free:  # it fell due while the consumer was busy
            if queued is not None:
                yield (*queued, True)  # superseded by a newer one
            queued = (item, due)
            continue
        if queued is not None:  # the newest of those that waited: now
            yield (*queued, False)
            free, queued = clock(), None
            if due <= free:  # and this one fell due meanwhile
                queued = (item, due)
                continue
        wait = due - clock()
        if wait > 0:
            sleep(wait)
        yield item, due, False
        free = clock()
    if queued is not None:
        yield (*queued, False)


class LatencyStats:
    """Latencies (seconds) of the processed frames and the count of dropped ones."""

    def __init__(self):
        self.latencies: list[float] = []
        self.dropped = 0
        self.first_due = self.last_done = None

    def add(self, due: float, done: float) -> float:
        self.latencies.append(done - due)
        self.first_due = due if self.first_due is None else min(self.first_due, due)
        self.last_done = done
        return done - due

    def summary(self) -> dict:
        lat = np.asarray(self.latencies)
        span = (self.last_done - self.first_due) if self.latencies else 0.0
        return {"answered": len(lat), "dropped": self.dropped,
                "latency_ms_p50": round(float(np.percentile(lat, 50)) * 1000, 1) if len(lat) else None,
                "latency_ms_p95": round(float(np.percentile(lat, 95)) * 1000, 1) if len(lat) else None,
                "frames_per_s": round(len(lat) / span, 2) if span > 0 else None}
