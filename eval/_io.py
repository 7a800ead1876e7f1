"""Output shared by the evaluation CLIs."""

from __future__ import annotations

import json
from pathlib import Path


def emit_json(data: dict, path: Path | None) -> str:
    """Print ``data`` as indented JSON and, if ``path`` is given, write it there (folders created)."""
    text = json.dumps(data, indent=2)
    print(text)
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text + "\n")
    return text
