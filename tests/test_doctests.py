"""Every example in a docstring of the package runs and prints what it shows (doctest)."""

from __future__ import annotations

import doctest
import importlib
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "pneu_ros"
MODULES = sorted(".".join(("pneu_ros", *path.relative_to(PACKAGE).with_suffix("").parts))
                 for path in PACKAGE.rglob("*.py") if ">>> " in path.read_text())


def test_the_package_has_examples() -> None:
    assert len(MODULES) >= 3, MODULES


@pytest.mark.parametrize("name", MODULES)
def test_examples_run(name: str) -> None:
    module = importlib.import_module(name.removesuffix(".__init__"))
    result = doctest.testmod(module, optionflags=doctest.NORMALIZE_WHITESPACE, verbose=False)
    assert result.attempted > 0 and result.failed == 0, f"{name}: {result.failed} of {result.attempted} failed"
