"""docs/extending.md's code blocks marked ``python test`` run as written."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

DOC = Path(__file__).resolve().parents[1] / "docs" / "extending.md"
BLOCKS = re.findall(r"```python test\n(.*?)```", DOC.read_text(), re.S)


def test_the_page_has_runnable_examples():
    assert BLOCKS, "docs/extending.md lost its ```python test blocks"


@pytest.mark.parametrize("code", BLOCKS, ids=[f"block{i}" for i in range(len(BLOCKS))])
def test_example_runs(code: str) -> None:
    exec(compile(code, str(DOC), "exec"), {"__name__": "docs_extending"})
