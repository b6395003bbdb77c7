"""The repository's scripts (``docs/*.py``, ``tests/golden/make_golden.py``) as modules."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from types import ModuleType

ROOT = Path(__file__).resolve().parents[1]


def load_script(path: str | Path) -> ModuleType:
    """Execute the script at ``path`` (relative to the repository root) as a module.

    A script that puts its own folder on ``sys.path`` for its imports (the
    ``docs/`` scripts import each other) leaves ``sys.path`` as it found it.
    """
    path = ROOT / path
    saved = list(sys.path)
    spec = importlib.util.spec_from_file_location(path.stem, path)
    mod = importlib.util.module_from_spec(spec)
    try:
        spec.loader.exec_module(mod)
    finally:
        sys.path[:] = saved
    return mod
