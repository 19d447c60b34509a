"""Keep docs/results.md in step with the result fragments of the other reports.

``docs/results.md`` is hand-written around marked blocks:

* ``<!-- BEGIN include:docs/results_channel.md -->`` ... ``<!-- END include:docs/results_channel.md -->``:
  replaced by that fragment's current content, headings demoted by ``demote`` levels (so a
  fragment's ``# Title`` becomes a subsection); the fragments stay where they are;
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

__all__ = ["include_fragments", "update_block"]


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
    else:
        new = text.rstrip("\n") + f"\n\n<!-- BEGIN {name} -->\n{body}<!-- END {name} -->\n"
    if new != text:
        path.write_text(new)
        return True
    return False


def _demote(md: str, levels: int) -> str:
    out, fence = [], False
    for line in md.splitlines():
        if line.lstrip().startswith("```"):
            fence = not fence
        if not fence and re.match(r"^#{1,6} ", line):
            line = "#" * levels + line
        out.append(line)
    return "\n".join(out)


def include_fragments(path: str | Path = RESULTS, demote: int = 2) -> list[str]:
    """Refresh every ``include:<file>`` block of ``path`` from ``<file>`` (relative to the repo
    root). Missing fragments leave a note. Returns the fragments included."""
    path = Path(path)
    text = path.read_text()
    names = re.findall(r"<!-- BEGIN (include:[^ ]+) -->", text)
    done = []
    for name in names:
        src = ROOT / name.split(":", 1)[1]
        if src.is_file():
            body = _demote(src.read_text(), demote)
            done.append(str(src.relative_to(ROOT)))
        else:
            body = f"*(`{src.relative_to(ROOT)}` does not exist yet.)*"
        update_block(path, name, body)
    return done


if __name__ == "__main__":  # pragma: no cover
    target = Path(sys.argv[1]) if len(sys.argv) > 1 else RESULTS
    for f in include_fragments(target):
        sys.stdout.write(f"included {f}\n")
