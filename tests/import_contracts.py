"""An import-linter contract type: no module imports another module's private names.

``lint-imports`` runs it (``[tool.importlinter]`` in ``pyproject.toml``). A private name is one
with a leading underscore (``_helper``, ``marl_irs.x._module``); a module may use its own, and a
package's ``__init__`` may re-export its sub-modules' (none does). What other modules need is
public in the module that owns it (docs/architecture.md).
"""

from __future__ import annotations

import ast
import importlib.machinery
import sys
from pathlib import Path

from importlinter import Contract, ContractCheck, fields, output


def _private(name: str) -> bool:
    return name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


def _source(module: str) -> tuple[Path, bool] | None:
    """The file of ``module`` and whether it is a package, found without importing anything."""
    root, *rest = module.split(".")
    spec = importlib.machinery.PathFinder.find_spec(root, sys.path)
    if spec is None or not spec.submodule_search_locations:
        return None
    base = Path(list(spec.submodule_search_locations)[0]).joinpath(*rest)
    if (base / "__init__.py").is_file():
        return base / "__init__.py", True
    path = base.with_suffix(".py")
    return (path, False) if path.is_file() else None


def _resolve(importer: str, is_package: bool, node: ast.ImportFrom) -> str:
    """The absolute module of a ``from ... import`` (relative imports resolved)."""
    if not node.level:
        return node.module or ""
    parts = importer.split(".")
    base = parts if is_package else parts[:-1]
    base = base[: len(base) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


class PrivateImportsContract(Contract):
    """Fails on ``from a import _x``, ``import a._m`` or ``from a import _m`` between two
    different modules of ``containers``."""

    containers = fields.ListField(subfield=fields.StringField())

    def check(self, graph, verbose: bool) -> ContractCheck:  # noqa: ARG002 - the API
        roots = tuple(str(c) for c in self.containers)
        broken = []
        for module in sorted(graph.modules):
            if not module.startswith(roots):
                continue
            found = _source(module)
            if found is None:
                continue
            path, is_package = found
            tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
            for node in ast.walk(tree):
                if isinstance(node, ast.ImportFrom):
                    source = _resolve(module, is_package, node)
                    names = [a.name for a in node.names]
                    paths = [source] + [f"{source}.{n}" for n in names]
                elif isinstance(node, ast.Import):
                    source, names, paths = "", [], [a.name for a in node.names]
                else:
                    continue
                if not any(p.startswith(roots) for p in paths) or source == module:
                    continue
                bad = [n for n in names if _private(n)]
                bad += [p for p in paths if any(_private(part) for part in p.split("."))]
                if bad:
                    broken.append(f"{module}:{node.lineno} imports {', '.join(sorted(set(bad)))}")
        return ContractCheck(kept=not broken, metadata={"broken": broken})

    def render_broken_contract(self, check: ContractCheck) -> None:
        for line in check.metadata["broken"]:
            output.print_error(line)
            output.new_line()
