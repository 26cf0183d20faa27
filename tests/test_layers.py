"""The layering of pyproject.toml's import-linter contracts holds, and a wrong import breaks it."""

import pathlib
import shutil
import subprocess
import sys
import warnings

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
LINT = shutil.which("lint-imports")


def _lint(root: pathlib.Path) -> subprocess.CompletedProcess:
    env = {"PATH": str(pathlib.Path(sys.executable).parent) + ":/usr/bin:/bin", "PYTHONPATH": str(root)}
    return subprocess.run([LINT, "--no-cache"], cwd=root, env=env, capture_output=True, text=True)


@pytest.mark.skipif(LINT is None, reason="import-linter is a dev dependency (pip install -e '.[dev]')")
def test_the_layering_contracts_are_kept():
    result = _lint(ROOT)
    assert result.returncode == 0, result.stdout + result.stderr
    assert "0 broken" in result.stdout


@pytest.mark.skipif(LINT is None, reason="import-linter is a dev dependency (pip install -e '.[dev]')")
def test_a_metric_that_reaches_the_world_breaks_the_contract_with_the_import_named(tmp_path):
    shutil.copytree(ROOT / "mapworld", tmp_path / "mapworld", ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copy(ROOT / "pyproject.toml", tmp_path)
    areas = tmp_path / "mapworld" / "metrics" / "areas.py"
    areas.write_text(areas.read_text() + "\n\ndef _world():\n    from ..data.world.generator import EmbeddedWorld\n\n"
                     "    return EmbeddedWorld\n")
    result = _lint(tmp_path)
    assert result.returncode != 0
    assert "the metrics import neither a data source" in result.stdout
    assert "mapworld.metrics.areas -> mapworld.data.world.generator" in result.stdout


def test_the_cli_module_imports_no_torch():
    code = "import sys, mapworld.cli; print(sorted(m for m in ('torch', 'numpy', 'lightning') if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


@pytest.mark.parametrize("old, name, new", [
    ("mapworld.data.world.geometry", "box_corners", "mapworld.core.geometry"),
    ("mapworld.data.world.raster", "Grid", "mapworld.core.raster"),
    ("mapworld.data.profiles", "get_profile", "mapworld.core.profiles"),
    ("mapworld.metrics.score", "reference_plan", "mapworld.metrics.reference"),
    ("mapworld.metrics.score", "score_planner", "mapworld.scoring"),
])
def test_an_old_import_path_still_works_and_names_the_new_one(old, name, new):
    import importlib

    module = importlib.import_module(old)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        value = getattr(module, name)
    assert value is getattr(importlib.import_module(new), name)
    deprecations = [w for w in caught if w.category is DeprecationWarning]
    assert [str(w.message) for w in deprecations] == [
        f"{old}.{name} moved to {new}.{name}; the old path goes in the next release"]
    assert deprecations[0].filename == __file__  # it points at the line that used the old path
