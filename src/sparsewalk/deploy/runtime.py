"""Running the exported graph with onnxruntime."""

from __future__ import annotations

import os
import statistics
import time
from contextlib import contextmanager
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


@contextmanager
def one_core():
    """Pin this process to one core for the block (where the OS allows it), then restore its affinity."""
    cores = os.sched_getaffinity(0) if hasattr(os, "sched_getaffinity") else None
    if cores:
        os.sched_setaffinity(0, {min(cores)})
    try:
        yield
    finally:
        if cores:
            os.sched_setaffinity(0, cores)


def tick_stats(times_ms: list[float]) -> dict:
    """Median, p90, p99 and max of tick times [ms]."""
    t = sorted(times_ms)
    q = lambda f: t[min(len(t) - 1, int(f * len(t)))]  # noqa: E731
    return {"median_ms": statistics.median(t), "p90_ms": q(0.9), "p99_ms": q(0.99), "max_ms": t[-1]}


def time_ticks(path: str | Path, ticks: int = 2000, warmup: int = 100, seed: int = 0) -> dict:
    """Time ``ticks`` single-robot steps of the graph on one core, feeding its recurrent states back."""
    with one_core():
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
    return tick_stats(times)
