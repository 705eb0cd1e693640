"""Running the exported graph with onnxruntime."""

from __future__ import annotations

import statistics
import time
from pathlib import Path

import numpy as np


def session(path: str | Path, threads: int = 1):
    """An onnxruntime CPU session with ``threads`` intra-op threads (one core by default)."""
    import onnxruntime as ort

    opts = ort.SessionOptions()
    opts.intra_op_num_threads = threads
    opts.inter_op_num_threads = 1
    opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    return ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])


def time_ticks(path: str | Path, ticks: int = 2000, warmup: int = 100, seed: int = 0) -> dict:
    """Time ``ticks`` single-robot steps of the graph, feeding its recurrent states back, pinned to one core
    where the OS allows it."""
    import os

    pinned = hasattr(os, "sched_getaffinity")
    if pinned:
        cores = os.sched_getaffinity(0)
        os.sched_setaffinity(0, {min(cores)})
    try:
        return _time_ticks(path, ticks, warmup, seed)
    finally:
        if pinned:
            os.sched_setaffinity(0, cores)


def _time_ticks(path, ticks: int, warmup: int, seed: int) -> dict:
    sess = session(path)
    rng = np.random.default_rng(seed)
    feeds = {}
    for inp in sess.get_inputs():
        shape = [1 if not isinstance(d, int) else d for d in inp.shape]
        feeds[inp.name] = rng.standard_normal(shape).astype(np.float32) * 0.1
    names = [o.name for o in sess.get_outputs()]
    recurrent = [n for n in ("h_prop", "h_trcr") if n in feeds]
    times = []
    for k in range(warmup + ticks):
        t = time.perf_counter()
        out = sess.run(names, feeds)
        for name in recurrent:
            feeds[name] = out[names.index(name + "_out")]
        if k >= warmup:
            times.append((time.perf_counter() - t) * 1e3)
    times.sort()
    q = lambda f: times[min(len(times) - 1, int(f * len(times)))]  # noqa: E731
    return {"median_ms": statistics.median(times), "p90_ms": q(0.9), "p99_ms": q(0.99), "max_ms": times[-1]}
