#!/usr/bin/env bash
# Create (or reuse) the project's virtual environment in .venv and install toro_gym into it.
# Sourced by scripts/demo.sh and scripts/test.sh; safe to run repeatedly.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
PY=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
  "$PY" -m venv .venv
fi
stamp=.venv/.toro_gym_installed
if [ ! -f "$stamp" ] || [ pyproject.toml -nt "$stamp" ]; then
  .venv/bin/python -m pip install -q --upgrade pip
  # the CPU build of torch from this machine's disk; an unpinned torch pulls a multi-GB CUDA build
  .venv/bin/python -m pip install -q "torch==2.13.0"
  .venv/bin/python -m pip install -q -e ".[train,dev]"
  # rl_zoo3 without its pins (a plain install pulls moviepy and an older pillow), then the few
  # light packages it imports; none of them touches torch
  .venv/bin/python -m pip install -q --no-deps rl_zoo3==2.9.2 sb3_contrib==2.9.2 sb3-team-hf-integration==3.2
  .venv/bin/python -m pip install -q "huggingface_hub>=2,<3" wasabi "optuna>=3"
  touch "$stamp"
fi
export MUJOCO_GL=${MUJOCO_GL:-egl}
export OPENBLAS_NUM_THREADS=${OPENBLAS_NUM_THREADS:-1}
