"""Output shared by the evaluation CLIs."""

from __future__ import annotations

import argparse
import json
import multiprocessing
from collections.abc import Callable
from pathlib import Path
from typing import Any

from threadpoolctl import threadpool_limits


def single_threaded_blas() -> None:
    """One BLAS thread in this process (each CLI calls it first; env workers set their own through
    ``WalkEnv(blas_threads=1)``): the controller's many small products only contend for threads, 10-100x
    slower on a busy 2-core machine (docs/env.md)."""
    threadpool_limits(1, user_api="blas")


def emit_json(data: dict, path: Path | None) -> str:
    """Print ``data`` as indented JSON and, if ``path`` is given, write it there (folders created)."""
    text = json.dumps(data, indent=2)
    print(text)
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text + "\n")
    return text


def map_episodes(fn: Callable[[dict], Any], tasks: list[dict], workers: int) -> list[Any]:
    """``[fn(t) for t in tasks]``, in ``workers`` spawned processes when more than one (spawn: fresh
    interpreters, since torch and OpenMP threads do not survive a fork). ``fn`` must be importable."""
    n_proc = max(1, min(workers, len(tasks)))
    if n_proc == 1:
        return [fn(t) for t in tasks]
    with multiprocessing.get_context("spawn").Pool(n_proc) as pool:
        return pool.map(fn, tasks, chunksize=1)


def seed_range(text: str) -> list[int]:
    """argparse type of ``--seeds FIRST-LAST`` (inclusive) or ``--seeds N``: the list of seeds."""
    lo, _, hi = text.partition("-")
    try:
        first, last = int(lo), int(hi or lo)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--seeds {text!r}: must be FIRST-LAST (inclusive) or one seed") \
            from None
    if last < first:
        raise argparse.ArgumentTypeError(f"--seeds {text!r}: LAST must be at least FIRST")
    return list(range(first, last + 1))
