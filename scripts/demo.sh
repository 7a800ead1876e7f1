#!/usr/bin/env bash
# The main job: set up .venv if needed and run the demo (see README "Main job"). Extra args go to eval.demo.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
source scripts/setup.sh
.venv/bin/python -m eval.demo "$@"
