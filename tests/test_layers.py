"""The import checker: the project's imports run down its floors, and the checker can see
an upward import, an import hidden in a function and a circle when there is one."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tools"))

from check_layers import check  # noqa: E402


def test_the_project_has_no_upward_import_hidden_import_or_circle():
    r = subprocess.run([sys.executable, str(ROOT / "tools" / "check_layers.py")], capture_output=True, text=True)
    assert r.returncode == 0, r.stdout
    assert r.stdout.strip().startswith("0 layer problems")


def _tree(root: Path, files: dict[str, str]) -> Path:
    for name, text in files.items():
        path = root / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    return root


def test_the_checker_reports_each_kind_of_problem(tmp_path):
    root = _tree(tmp_path, {
        "core/__init__.py": "",
        "core/types.py": "from baselines.base import SDFMethod\n",                      # upward
        "generators/__init__.py": "",
        "generators/plan.py": "def f():\n    from generators.sampling import g\n",       # hidden
        "generators/sampling.py": "from dataset.reader import x\n",                     # upward
        "dataset/__init__.py": "",
        "dataset/reader.py": "from generators import plan\n",
        "baselines/__init__.py": "",
        "baselines/base.py": "import core.types\n",
        "cli.py": "def main():\n    from benchmark.evaluate import run\n",              # top floor: allowed
    })
    problems = check(root)
    kinds = sorted(p.split()[0] for p in problems)
    assert kinds == ["circle", "circle", "hidden", "upward", "upward"], problems
    assert any("core.types (floor 1) imports baselines.base" in p for p in problems)
    assert any("generators <-> dataset" in p or "dataset <-> generators" in p for p in problems)


def test_a_clean_tree_has_no_problems(tmp_path):
    root = _tree(tmp_path, {"core/__init__.py": "", "core/types.py": "import numpy\n",
                            "dataset/__init__.py": "from dataset.reader import open_dataset\n",
                            "dataset/reader.py": "from core.types import IDEAL\n\ndef open_dataset():\n    import json\n"})
    assert check(root) == []


def test_the_checker_sees_an_import_by_name_and_a_circle_of_modules_within_a_folder(tmp_path):
    root = _tree(tmp_path, {
        "dataset/__init__.py": "",
        "dataset/reader.py": "import importlib\n\ndef torch():\n    return importlib.import_module('dataset.samples')\n",
        "dataset/samples.py": "import importlib\nnumpy = importlib.import_module('numpy')\n",   # not ours: allowed
        "benchmark/__init__.py": "",
        "benchmark/scene.py": "from benchmark.clearance import Field\n",
        "benchmark/clearance.py": "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from benchmark.scene import Track\n",
    })
    problems = check(root)
    assert sorted(p.split()[0] for p in problems) == ["circle", "dynamic"], problems
    assert any("dataset.reader imports dataset.samples by name" in p for p in problems)
    assert any("benchmark.clearance <-> benchmark.scene (modules)" in p for p in problems)
