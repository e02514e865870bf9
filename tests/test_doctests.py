"""The examples in the public docstrings run and give what they say."""

from __future__ import annotations

import doctest
import importlib

import pytest

MODULES = [
    "facetize.core",
    "facetize.voxel",
    "facetize.surface",
    "facetize.segment",
    "facetize.io",
    "facetize.ct",
    "facetize.egi.model",
]


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples(name: str) -> None:
    module = importlib.import_module(name)
    failures, tried = doctest.testmod(module)
    assert tried > 0 and failures == 0
