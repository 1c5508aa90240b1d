"""The shape of the code (docs/architecture.md): no import cycles, the layers and the plugin groups.

The layer contracts themselves are checked by import-linter (``lint-imports``, run by ``make test``);
these tests check what it does not: cycles between single modules, the entry points of every part
group, ``__all__`` in every public module, and that reading a scene stays cheap.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from importlib.metadata import entry_points
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

#: The built-in parts of each group, as the issue that made the registry lists them.
BUILT_IN = {
    "dlsm_plugin.pulses": {"half-sine", "sine", "ricker", "tabulated"},
    "dlsm_plugin.boundaries": {
        "free",
        "roller",
        "fixed",
        "viscous",
        "periodic",
        "fixed-x",
        "fixed-y",
        "fixed-z",
        "fixed-xy",
        "fixed-xz",
        "fixed-yz",
    },
    "dlsm_plugin.bond_laws": {"dlsm"},
    "dlsm_plugin.joint_laws": {"linear"},
    "dlsm_plugin.lattices": {"cubic"},
    "dlsm_plugin.regions": {"particles", "coupled"},
    "dlsm_plugin.scene_sections": {"fem"},
}


def _modules(package: str) -> list[Path]:
    return sorted(p for p in (ROOT / package).rglob("*.py") if "__pycache__" not in p.parts)


@pytest.mark.parametrize("group", sorted(BUILT_IN))
def test_every_group_lists_its_built_in_parts_and_they_load(group):
    eps = {ep.name: ep for ep in entry_points(group=group)}
    assert BUILT_IN[group] <= set(eps), f"{group} lacks {BUILT_IN[group] - set(eps)}"
    for name in BUILT_IN[group]:
        assert eps[name].load() is not None, f"{group}:{name} names nothing"


def test_no_import_cycle_between_modules():
    """A module never imports (directly or through others) a module that imports it back,
    function-level imports included."""
    grimp = pytest.importorskip("grimp")
    graph = grimp.build_graph("dlsm_plugin", "coupling")
    cycles = []
    for m in sorted(graph.modules):
        for n in sorted(graph.find_modules_directly_imported_by(m)):
            if n != m and not m.startswith(n + ".") and graph.chain_exists(importer=n, imported=m):
                cycles.append(" -> ".join(graph.find_shortest_chain(importer=n, imported=m) or (n, m)) + f" -> {n}")
    assert not cycles, "import cycles:\n" + "\n".join(cycles[:20])


@pytest.mark.parametrize("package", ["dlsm_plugin", "coupling"])
def test_every_public_module_declares_its_api(package):
    """``__all__`` in every module that is not private (``_name.py``) or a ``__main__``."""
    missing = []
    for path in _modules(package):
        if path.name.startswith("_") and path.name != "__init__.py":
            continue
        tree = ast.parse(path.read_text())
        if path.name == "__init__.py" and not tree.body[1:]:  # an empty package marker (docstring only)
            continue
        names = {
            t.id
            for node in tree.body
            if isinstance(node, (ast.Assign, ast.AnnAssign))
            for t in (node.targets if isinstance(node, ast.Assign) else [node.target])
            if isinstance(t, ast.Name)
        }
        if "__all__" not in names:
            missing.append(str(path.relative_to(ROOT)))
    assert not missing, "no __all__ in: " + ", ".join(missing)


@pytest.mark.parametrize("scene", ["examples/single_joint.toml", "examples/coupled_jointed_core.toml"])
def test_reading_a_scene_loads_no_kernels(scene):
    """Parsing a TOML scene (a box scene, a coupled one) imports neither Numba nor dolfinx."""
    code = (
        "import sys; from dlsm_plugin.scene import load_scene; load_scene(sys.argv[1]); "
        "print(sorted(m for m in ('numba', 'llvmlite', 'dolfinx') if m in sys.modules))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code, str(ROOT / scene)], capture_output=True, text=True, timeout=120, check=True
    ).stdout.strip()
    assert out == "[]", f"loading {scene} imported {out}"


def test_a_foreign_coupling_package_is_refused(tmp_path):
    """Another package named ``coupling`` ahead of ours on sys.path is named, not loaded as ours."""
    (tmp_path / "coupling").mkdir()
    (tmp_path / "coupling" / "__init__.py").write_text("")  # someone else's coupling
    code = (
        "from dlsm_plugin import registry\n"
        "try:\n    registry.get(registry.SCENE_SECTIONS, 'fem', 'fem')\n"
        "except RuntimeError as exc:\n    print(exc)\n"
    )
    env = {**__import__("os").environ, "PYTHONPATH": str(tmp_path)}
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, env=env, cwd=tmp_path, check=True
    ).stdout
    assert "is not dlsm-plugin's" in out and str(tmp_path / "coupling") in out
