"""Keep docs/results.md in step with the result fragments of the other reports.

``docs/results.md`` is hand-written around marked blocks:

* ``<!-- BEGIN include:docs/results_channel.md -->`` ...
  ``<!-- END include:docs/results_channel.md -->``:
  replaced by that fragment's current content, its headings shifted so the top one becomes
  level ``level`` (a subsection of results.md's section); the fragments stay where they are;
* ``<!-- BEGIN <name> -->`` ... ``<!-- END <name> -->``: a generated block written by a script
  (:func:`update_block`, e.g. ``scaling`` by ``eval/scaling.py publish=true``).

    python -m marl_irs.evaluation.docs            # refresh every include block of docs/results.md
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
RESULTS = ROOT / "docs" / "results.md"

__all__ = ["include_fragments", "shift_headings", "update_block"]


def _block_re(name: str) -> re.Pattern:
    n = re.escape(name)
    return re.compile(rf"(<!-- BEGIN {n} -->\n)(.*?)(<!-- END {n} -->)", re.S)


def update_block(path: str | Path, name: str, content: str) -> bool:
    """Replace the block ``name`` of ``path`` by ``content`` (appended at the end if missing).
    Returns whether the file changed."""
    path = Path(path)
    text = path.read_text() if path.is_file() else ""
    body = content.rstrip("\n") + "\n"
    rx = _block_re(name)
    if rx.search(text):
        new = rx.sub(lambda m: m.group(1) + body + m.group(3), text, count=1)
    else:  # appended after a blank line; a new (or empty) file starts with the block
        head = text.rstrip("\n") + "\n\n" if text.strip() else ""
        new = head + f"<!-- BEGIN {name} -->\n{body}<!-- END {name} -->\n"
    if new != text:
        path.write_text(new)
        return True
    return False


def _headings(md: str) -> list[tuple[int, int]]:
    """``(line index, level)`` of the markdown headings outside code fences."""
    out, fence = [], False
    for i, line in enumerate(md.splitlines()):
        if line.lstrip().startswith("```"):
            fence = not fence
        m = re.match(r"^(#{1,6}) ", line)
        if not fence and m:
            out.append((i, len(m.group(1))))
    return out


def shift_headings(md: str, level: int) -> str:
    """Shift every heading so the top-level one becomes ``level`` (capped at 6)."""
    hs = _headings(md)
    if not hs:
        return md
    shift = level - min(lv for _, lv in hs)
    lines = md.splitlines()
    for i, lv in hs:
        lines[i] = "#" * min(6, max(1, lv + shift)) + lines[i][lv:]
    return "\n".join(lines)


def include_fragments(path: str | Path = RESULTS, level: int = 3) -> list[str]:
    """Refresh every ``include:<file>`` block of ``path`` from ``<file>`` (relative to the repo
    root). Missing fragments leave a note. Returns the fragments included."""
    path = Path(path)
    text = path.read_text()
    names = re.findall(r"<!-- BEGIN (include:[^ ]+) -->", text)
    done = []
    for name in names:
        src = ROOT / name.split(":", 1)[1]
        if src.is_file():
            body = shift_headings(src.read_text(), level)
            done.append(str(src.relative_to(ROOT)))
        else:
            body = f"*(`{src.relative_to(ROOT)}` does not exist yet.)*"
        update_block(path, name, body)
    return done


if __name__ == "__main__":  # pragma: no cover
    target = Path(sys.argv[1]) if len(sys.argv) > 1 else RESULTS
    for f in include_fragments(target):
        sys.stdout.write(f"included {f}\n")
