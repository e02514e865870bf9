"""cadquery and build123d integration: one method on Workplane, one function for build123d."""

from __future__ import annotations

import subprocess
import sys

import build123d
import cadquery as cq
import pytest


def test_importing_the_cadquery_plugin_adds_exactly_one_method() -> None:
    code = (
        "import cadquery as cq; before = set(dir(cq.Workplane)) | set(dir(cq.Shape));"
        "import facetize.cadquery; after = set(dir(cq.Workplane)) | set(dir(cq.Shape));"
        "print(sorted(after - before))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "['facetize']"


def test_workplane_facetize_chains() -> None:
    import facetize.cadquery  # noqa: F401

    base = cq.Workplane().box(40, 30, 20)
    proxy = base.facetize(resolution=32)
    assert isinstance(proxy, cq.Workplane)
    assert proxy.parent is base
    solid = proxy.val()
    assert isinstance(solid, cq.Solid) and solid.isValid()
    assert len(solid.Faces()) == 6
    assert solid.Volume() == pytest.approx(24000, rel=1e-9)
    # The chain goes on: the proxy is a normal cadquery solid.
    assert proxy.faces(">Z").workplane().hole(5).val().isValid()


def test_build123d_facetize_returns_a_solid() -> None:
    from facetize.build123d import facetize

    solid = facetize(build123d.Box(40, 30, 20), resolution=32)
    assert isinstance(solid, build123d.Solid) and solid.is_valid
    assert len(solid.faces()) == 6
    assert solid.volume == pytest.approx(24000, rel=1e-9)


def test_build123d_facetize_rejects_bad_options() -> None:
    from facetize import InputError
    from facetize.build123d import facetize

    with pytest.raises(InputError, match="resolution"):
        facetize(build123d.Box(4, 3, 2), resolution=2)
