"""The house rules that a reader relies on: the documented layers are the enforced ones, and
every library module has one job (a size limit)."""

from __future__ import annotations

from pathlib import Path

import pytest

tomllib = pytest.importorskip("tomllib")  # Python >= 3.11

ROOT = Path(__file__).resolve().parents[1]
MAX_LINES = 400


def _contract_layers() -> list[str]:
    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["importlinter"]
    (layers,) = [c["layers"] for c in cfg["contracts"] if c["type"] == "layers"]
    return layers


def test_architecture_doc_lists_the_enforced_layers():
    """docs/architecture.md's diagram (top to bottom) names exactly the contract's layers, in
    its order, with the scripts on top."""
    text = (ROOT / "docs" / "architecture.md").read_text()
    block = text.split("<!-- layers:", 1)[1].split("```", 2)[1]
    names = [line.split()[0] for line in block.strip().splitlines()]
    assert names[0] == "scripts"
    assert names[1:] == _contract_layers()
    for name in names[1:]:
        assert (ROOT / "marl_irs" / name).is_dir() or (ROOT / "marl_irs" / f"{name}.py").is_file()


def test_every_package_module_is_in_a_layer():
    """A new top-level module must be placed in the contract (else nothing checks it)."""
    layers = set(_contract_layers())
    top = {p.stem for p in (ROOT / "marl_irs").iterdir() if p.suffix == ".py" or p.is_dir()}
    top -= {"__init__", "__pycache__"}
    assert top == layers


def test_modules_have_one_job():
    """No library module over MAX_LINES lines."""
    sizes = {
        str(p.relative_to(ROOT)): len(p.read_text().splitlines())
        for p in (ROOT / "marl_irs").rglob("*.py")
    }
    big = {k: v for k, v in sizes.items() if v > MAX_LINES}
    assert not big, big


def test_private_import_contract_flags_cross_module_private_names(tmp_path, monkeypatch):
    """The private-name contract (tests/import_contracts.py) on a small package: another
    module's ``_x`` or ``_module`` breaks it, a module's own private names and dunders do not."""
    from types import SimpleNamespace

    from tests.import_contracts import PrivateImportsContract

    pkg = tmp_path / "pkgx"
    (pkg / "_inner").mkdir(parents=True)
    (pkg / "__init__.py").write_text("from pkgx.a import public\n")
    (pkg / "_inner" / "__init__.py").write_text("")
    (pkg / "a.py").write_text("def public(): ...\ndef _hidden(): ...\n_hidden()\n")
    (pkg / "b.py").write_text("from pkgx.a import public, __doc__\nfrom . import a\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    graph = SimpleNamespace(modules={"pkgx", "pkgx.a", "pkgx.b", "pkgx._inner"})

    def run() -> list[str]:
        contract = PrivateImportsContract(
            name="t", session_options={}, contract_options={"containers": ["pkgx"]}
        )
        return contract.check(graph, verbose=False).metadata["broken"]

    assert run() == []
    (pkg / "c.py").write_text("from pkgx.a import (\n    public,\n    _hidden,\n)\n")
    (pkg / "d.py").write_text("import pkgx._inner\n")
    graph.modules |= {"pkgx.c", "pkgx.d"}
    broken = run()
    assert len(broken) == 2
    assert broken[0].startswith("pkgx.c:1 imports _hidden")
    assert broken[1].startswith("pkgx.d:1 imports pkgx._inner")
