"""``train/sac.py --help``: every training option with its description (Hydra's
``hydra.help.template``, filled in by the ``marl_irs_help`` resolver of ``configs/sac.yaml``).

The descriptions are the comments of ``configs/sac.yaml`` and of its groups' files
(``configs/env/paper.yaml`` lists every scenario key), then the ``#:`` field comments of
:mod:`marl_irs.training.config`'s dataclasses; the values are those of the config as composed
with the overrides given before ``--help``. Imports neither torch nor the training code.
"""

from __future__ import annotations

import dataclasses
import json
import re
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

from marl_irs.training.config import TrainConfig

NOT_OPTIONS = ("hydra", "preset")  # composed keys that are not training options
UNDOCUMENTED = "(undocumented)"
_KEY_LINE = re.compile(r"^(\s*)([A-Za-z_][\w]*):(?:\s+([^#\s][^#]*?))?\s*(?:#\s?(.*))?$")
_GROUP_LINE = re.compile(r"^\s*-\s+(\w+):\s*\S+\s*#\s?(.*)$")


def yaml_comments(text: str, prefix: str = "") -> tuple[dict[str, str], dict[str, str]]:
    """``({dotted key: comment}, {config group: comment})`` of a YAML config's text: the
    ``key: value  # comment`` lines (a comment-only line starting in the same column continues
    the comment above), and the ``- group: option  # comment`` lines of its defaults list.
    Keys inside lists and the ``hydra`` node are not options and are left out."""
    keys: dict[str, str] = {}
    groups: dict[str, str] = {}
    stack: list[tuple[int, str]] = []
    skip_below: int | None = None  # inside a list (or the hydra node): lines deeper than this
    last: tuple[str, int] | None = None  # (key, comment column) that a comment line continues
    in_defaults = False
    for line in text.splitlines():
        indent = len(line) - len(line.lstrip())
        body = line.strip()
        if not body:
            continue
        if body.startswith("#"):
            if last and line.index("#") == last[1]:
                keys[last[0]] += " " + body[1:].strip()
            continue
        group = _GROUP_LINE.match(line) if in_defaults else None
        if group:
            groups[group.group(1)] = group.group(2).strip()
        last = None
        if skip_below is not None and indent > skip_below:
            continue
        skip_below, in_defaults = None, False
        if body.startswith("-"):
            skip_below = indent
            continue
        m = _KEY_LINE.match(line)
        if not m:
            continue
        while stack and stack[-1][0] >= indent:
            stack.pop()
        stack.append((indent, m.group(2)))
        path = ".".join(k for _, k in stack)
        if path in ("hydra", "defaults"):
            skip_below, in_defaults = indent, path == "defaults"
            continue
        path = prefix + path
        if m.group(4):
            keys[path] = m.group(4).strip()
            last = (path, line.index("#", m.end(3) if m.group(3) else m.end(2)))
    return keys, groups


def _field_comments(cls: type, prefix: str) -> dict[str, str]:
    """The ``name: type = default  #: comment`` descriptions in ``cls``'s source."""
    import inspect

    found = re.findall(r"^\s+(\w+):[^=\n]*=.*?#:\s*(.+)$", inspect.getsource(cls), re.M)
    return {prefix + name: doc.strip() for name, doc in found}


def option_docs(config_dir: Any) -> tuple[dict[str, str], dict[str, str]]:
    """``({option: description}, {group: description})`` of the training's options: the
    comments of ``configs/sac.yaml`` and of its groups' files (``env/``, ``logger/``; the
    default option's first), then the ``#:`` comments of this module's dataclasses."""
    config_dir = Path(config_dir)
    docs, groups = yaml_comments((config_dir / "sac.yaml").read_text())
    for group, default in (("env", "paper"), ("logger", "wandb")):
        files = sorted((config_dir / group).glob("*.yaml"), key=lambda p: p.stem != default)
        for path in files:
            for k, v in yaml_comments(path.read_text(), f"{group}.")[0].items():
                docs.setdefault(k, v)
    default = TrainConfig()
    sections = [(f.name, type(getattr(default, f.name))) for f in dataclasses.fields(default)]
    sections = [(n, c) for n, c in sections if dataclasses.is_dataclass(c) and n != "env"]
    for name, cls in [*sections, ("", TrainConfig)]:
        prefix = "env." if name == "env_runtime" else f"{name}." if name else ""
        for k, v in _field_comments(cls, prefix).items():
            docs.setdefault(k, v)
    return docs, groups


def _leaves(node: Any, prefix: str = "") -> Iterator[tuple[str, Any]]:
    for k, v in node.items():
        if isinstance(v, Mapping):
            yield from _leaves(v, f"{prefix}{k}.")
        else:
            yield f"{prefix}{k}", v


def help_text(values: Mapping, config_dir: Any) -> str:
    """Hydra's help template for ``train/sac.py``: its config groups (Hydra fills in
    ``$APP_CONFIG_GROUPS``) and every option of the composed config ``values`` (the ``hydra``
    node left out) as ``key=value  description``."""
    docs, groups = option_docs(config_dir)
    shown = [(k, v) for k, v in _leaves(values) if k.split(".")[0] not in NOT_OPTIONS]
    shown = [(f"{k}={v if isinstance(v, str) else json.dumps(v)}", k) for k, v in shown]
    width = min(44, max(len(text) for text, _ in shown) + 2)
    out = [
        "train/sac.py: multi-agent SAC on the UAV-IRS environment (configs/sac.yaml, README.md)",
        "",
        "  python train/sac.py [group=option ...] [key=value ...]",
        "  python train/sac.py -m seed=0,1,2 [hydra/launcher=submitit_slurm|ray]   # a sweep",
        "  python train/sac.py [overrides] --cfg job    # the whole composed configuration",
        "",
        "== Config groups (group=option) ==",
        "$APP_CONFIG_GROUPS",
        *(f"  {g}: {d}" for g, d in groups.items()),
        "",
        "== Options (key=value as composed with the overrides given; description) ==",
    ]
    for text, k in shown:  # a long key=value on its own line, its description below
        sep = "" if len(text) < width else "\n"
        out.append(
            f"{text:<{width}}{sep}{'' if not sep else ' ' * width}  {docs.get(k, UNDOCUMENTED)}"
        )
    out += ["", "Hydra's own options (launchers, sweepers, run directories): --hydra-help"]
    return "\n".join(out).replace("$", "$$").replace("$$APP_CONFIG_GROUPS", "$APP_CONFIG_GROUPS")
