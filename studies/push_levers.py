"""Which residual has leverage on the rules' weakest push cells: each cell's largest survived push with
the rules alone and with constant action components set on top. Figures: docs/experiments.md (the
weakest push cells, the step timing, and ``push_time``).

    python -m studies.push_levers --set t_ss=-1 t_ds=-1 [--kind rules] [--workers 2] [--json OUT]

The cells (``CELLS``: terrain, phase, direction) are the rules' six weakest of the push benchmark
(``eval.push_recovery``, session 24: 15-22.5 N s), each found by the benchmark's own bisection at seed
0, once with ``--kind``'s constant action (``eval.compare.kind_action``) and once with the ``--set``
components replaced (``action_overrides``; each value in [-1, 1], the component's range in the
``rules`` kind's env as ``WalkEnv.action_ranges`` gives it). The push comes at the phase of each
variant's own gait (``push_recovery.push_time``). JSON: ``{"set": {name: value}, "cells": [{terrain,
phase, direction_deg, kind_Ns, set_Ns}], "up", "down", "same"}``.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from eval._io import emit_json, map_episodes
from eval.compare import parse_set

CELLS = (("flat", "ss_early", 90.0), ("flat", "ss_mid", 90.0), ("grass", "ss_early", 90.0),
         ("grass", "ss_mid", 90.0), ("flat", "ds", 270.0), ("grass", "ss_mid", 135.0))
"""(terrain, phase, direction deg) of the rules' weakest cells."""


def run(overrides: dict[str, float], kind: str = "rules", workers: int = 2, iters: int = 3) -> dict[str, Any]:
    """Every cell of ``CELLS`` with ``kind`` and with ``overrides`` on top (``iters``: the bisection's
    halvings, the benchmark's 3)."""
    from eval.compare import CONSTANT_KINDS, kind_env_kwargs
    from eval.push_recovery import largest_push

    if kind not in CONSTANT_KINDS:
        raise ValueError(f"push_levers: kind = {kind!r}: valid: {list(CONSTANT_KINDS)}")
    if not overrides:
        raise ValueError("push_levers: --set needs at least one NAME=VALUE")
    tasks = [dict(kind=kind, policy="None", env_kwargs=kind_env_kwargs(kind, {}), terrain=t, phase=ph,
                  direction_deg=d, duration=0.1, iters=iters, seed=0, action_overrides=o)
             for o in (None, overrides) for t, ph, d in CELLS]
    found = [c["impulse_Ns"] for c in map_episodes(largest_push, tasks, workers)]
    n = len(CELLS)
    cells = [{"terrain": t, "phase": ph, "direction_deg": d, "kind_Ns": a, "set_Ns": b}
             for (t, ph, d), a, b in zip(CELLS, found[:n], found[n:])]
    return {"set": overrides, "kind": kind, "cells": cells,
            "up": sum(c["set_Ns"] > c["kind_Ns"] for c in cells),
            "down": sum(c["set_Ns"] < c["kind_Ns"] for c in cells),
            "same": sum(c["set_Ns"] == c["kind_Ns"] for c in cells)}


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(prog="python -m studies.push_levers", description=__doc__.split("\n")[0])
    p.add_argument("--set", type=parse_set, nargs="+", required=True, metavar="NAME=VALUE",
                   help="action components to hold constant on top of the kind's action")
    p.add_argument("--kind", default="rules")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--json", type=Path, default=None)
    a = p.parse_args(argv)
    try:
        out = run(dict(a.set), a.kind, a.workers)
    except ValueError as err:
        p.error(str(err))
    emit_json(out, a.json)


if __name__ == "__main__":
    main()
