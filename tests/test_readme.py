"""The README's env tables against the code, and its relative links, so that neither can drift.

The tables are found by their heading (``### Ids``, ``### Action``, ``### Observation``,
``### Reward``): the first markdown table after the heading, before the next heading.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

import toro_gym
from toro_gym.envs.walk import OBS_FIELDS, OPTIONAL_ACTIONS, REWARD_TERMS, action_names

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
HEADING = re.compile(r"^(#{1,6})\s+(.*?)\s*#*\s*$")
CELL_SPLIT = re.compile(r"(?<!\\)\|")
LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)(?:\s+\"[^\"]*\")?\)")


def _lines(path: Path) -> list[str]:
    """The file's lines, without those inside fenced code blocks (replaced by blanks)."""
    out, fenced = [], False
    for line in path.read_text(encoding="utf-8").splitlines():
        if line.lstrip().startswith("```"):
            fenced = not fenced
            out.append("")
        else:
            out.append("" if fenced else line)
    return out


def _cells(line: str) -> list[str]:
    s = line.strip()
    if s.startswith("|"):
        s = s[1:]
    if s.endswith("|") and not s.endswith("\\|"):
        s = s[:-1]
    return [c.strip() for c in CELL_SPLIT.split(s)]


def table_under(heading: str, path: Path = README) -> list[dict[str, str]]:
    """The rows (column header -> cell text) of the first table under ``heading`` (e.g. ``"### Action"``)."""
    lines = _lines(path)
    level, title = len(heading) - len(heading.lstrip("#")), heading.lstrip("#").strip()
    starts = [i for i, line in enumerate(lines)
              if (m := HEADING.match(line)) and len(m.group(1)) == level and m.group(2) == title]
    assert len(starts) == 1, f"{path.name}: expected one heading {heading!r}, found {len(starts)}"
    i = starts[0] + 1
    while i < len(lines) and not lines[i].lstrip().startswith("|"):
        assert not HEADING.match(lines[i]), f"{path.name}: no table under {heading!r} before {lines[i]!r}"
        i += 1
    assert i + 1 < len(lines), f"{path.name}: no table under {heading!r}"
    header = [c.strip("`*") for c in _cells(lines[i])]
    assert set(lines[i + 1].replace("|", "").strip()) <= set("-: "), (
        f"{path.name}: the table under {heading!r} has no separator row after its header")
    rows = []
    for line in lines[i + 2:]:
        if not line.lstrip().startswith("|"):
            break
        rows.append(dict(zip(header, _cells(line), strict=False)))
    return rows


def _code(cell: str) -> str:
    """The cell's text without markdown emphasis and code backticks."""
    return cell.replace("`", "").replace("**", "").strip()


def _column(rows: list[dict[str, str]], column: str, heading: str) -> list[str]:
    assert rows and column in rows[0], f"README table under {heading!r} has no column {column!r}"
    return [_code(r[column]) for r in rows]


def _assert_same_order(expected: list, got: list, what: str) -> None:
    missing = [x for x in expected if x not in got]
    extra = [x for x in got if x not in expected]
    assert not missing, f"README {what}: missing row(s) {missing}; the table has {got}"
    assert not extra, f"README {what}: row(s) {extra} not in the code; the code has {expected}"
    for i, (e, g) in enumerate(zip(expected, got, strict=True)):
        assert e == g, f"README {what}: row {i} is {g!r}, the code's order puts {e!r} there: {expected}"


def test_action_table_lists_every_action_in_order():
    rows = table_under("### Action")
    names = _column(rows, "name", "### Action")
    _assert_same_order(list(action_names(**dict.fromkeys(OPTIONAL_ACTIONS, True))), names,
                       "action table (### Action)")


def test_observation_table_lists_every_block_with_its_size_in_order():
    rows = table_under("### Observation")
    names = _column(rows, "name", "### Observation")
    _assert_same_order([name for name, _ in OBS_FIELDS], names, "observation table (### Observation)")
    index = 0
    for row, (name, size) in zip(rows, OBS_FIELDS, strict=True):
        m = re.match(r"\d+", _code(row["size"]))
        assert m, f"README observation table: block {name!r} has no size ({row['size']!r})"
        assert int(m.group()) == size, (
            f"README observation table: block {name!r} has size {m.group()}, OBS_FIELDS says {size}")
        if "index" in row:
            assert _code(row["index"]) == str(index), (
                f"README observation table: block {name!r} starts at {row['index']!r}, the code at {index}")
        index += size


def test_reward_table_lists_every_term():
    rows = table_under("### Reward")
    _assert_same_order(list(REWARD_TERMS), _column(rows, "term", "### Reward"), "reward table (### Reward)")


def test_ids_table_lists_every_registered_id():
    rows = table_under("### Ids")
    ids = _column(rows, "id", "### Ids")
    _assert_same_order(list(toro_gym.ENV_IDS), ids, "ids table (### Ids)")


def _slugs(path: Path) -> set[str]:
    """GitHub's heading anchors of a markdown file."""
    seen: dict[str, int] = {}
    out = set()
    for line in _lines(path):
        m = HEADING.match(line)
        if not m:
            continue
        base = re.sub(r"[^\w\- ]", "", m.group(2).replace("`", "").lower()).replace(" ", "-")
        n = seen.get(base, 0)
        seen[base] = n + 1
        out.add(base if n == 0 else f"{base}-{n}")
    return out


def _links(path: Path) -> list[str]:
    return [m.group(1) for line in _lines(path) for m in LINK.finditer(line)]


def _relative_links() -> list[str]:
    return sorted({t for t in _links(README) if not re.match(r"[a-z][a-z0-9+.-]*:", t)})


def test_readme_links_docs_and_images():
    links = _relative_links()
    assert any(t.startswith("docs/img/") for t in links), "README shows no figure from docs/img/"
    linked = {t.split("#")[0] for t in links}
    unlinked = sorted(p.relative_to(ROOT).as_posix() for p in (ROOT / "docs").glob("*.md")
                      if p.relative_to(ROOT).as_posix() not in linked)
    assert not unlinked, f"README links to none of {unlinked}"


@pytest.mark.parametrize("target", _relative_links())
def test_readme_relative_link_resolves(target: str):
    path, _, anchor = target.partition("#")
    file = (ROOT / path) if path else README
    assert file.exists(), f"README links to {target!r}: {file.relative_to(ROOT)} does not exist"
    if anchor and file.suffix == ".md":
        assert anchor in _slugs(file), (
            f"README links to {target!r}: {file.relative_to(ROOT)} has no heading with that anchor")
