"""The package's directions: which module may import which.

``controller/`` sees pixels, joints and time: it imports numpy, scipy, OpenCV and the
package's ``interface``, ``config`` and ``errors`` only. ``world/`` is the only truth and
does not import the controller. ``tracker`` reads images and knows no truth. viser lives in
``viz/`` alone. Each rule is checked on the real source, and the checker itself is shown
to catch a broken direction.
"""

import ast
import sys
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parents[1] / "avs_viz"
STDLIB = set(sys.stdlib_module_names)


def imports_of(source: str, module: str) -> set[str]:
    """Absolute names imported by ``source``, the module ``module`` (e.g. ``avs_viz.controller.vstif``);
    relative imports resolved, ``from . import x`` giving ``package.x``."""
    package = module.rsplit(".", 1)[0] if not module.endswith("__init__") else module.rsplit(".", 1)[0]
    names = set()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)]
                root = ".".join(base + ([node.module] if node.module else []))
            else:
                root = node.module
            if node.module is None or node.level and not node.module:
                names.update(f"{root}.{a.name}" for a in node.names)
            else:
                names.add(root)
    names.discard("__future__")
    return names


def modules(sub: str | None = None):
    base = PKG if sub is None else PKG / sub
    for f in sorted(base.rglob("*.py") if sub else base.glob("*.py")):
        rel = f.relative_to(PKG.parent).with_suffix("")
        yield ".".join(rel.parts), f.read_text()


def violations(source: str, module: str, allowed_own: set[str], allowed_third: set[str]) -> set[str]:
    """Imports outside the allowed package modules (prefixes) and third-party roots."""
    bad = set()
    for name in imports_of(source, module):
        root = name.split(".")[0]
        if root == "avs_viz":
            if not any(name == a or name.startswith(a + ".") for a in allowed_own):
                bad.add(name)
        elif root not in STDLIB and root not in allowed_third:
            bad.add(name)
    return bad


CONTROLLER_OWN = {"avs_viz.controller", "avs_viz.interface", "avs_viz.config", "avs_viz.errors"}
CONTROLLER_THIRD = {"numpy", "scipy", "cv2"}
WORLD_OWN = {"avs_viz.world", "avs_viz.interface", "avs_viz.config", "avs_viz.errors", "avs_viz.tracker"}
WORLD_THIRD = {"numpy", "scipy", "cv2", "pinocchio", "example_robot_data"}


@pytest.mark.parametrize("module,source", list(modules("controller")), ids=lambda v: v if "." in str(v)[:40] else "")
def test_controller_imports_only_the_contract_and_numerics(module, source):
    assert not violations(source, module, CONTROLLER_OWN, CONTROLLER_THIRD)


@pytest.mark.parametrize("module,source", list(modules("world")), ids=lambda v: v if "." in str(v)[:40] else "")
def test_world_never_imports_the_controller_or_the_demo(module, source):
    assert not violations(source, module, WORLD_OWN, WORLD_THIRD)


def test_tracker_and_interface_know_no_truth():
    for name, own in (
        ("tracker", {"avs_viz.errors"}),
        ("interface", {"avs_viz.errors"}),
        ("config", {"avs_viz.errors"}),
        ("errors", set()),
    ):
        source = (PKG / f"{name}.py").read_text()
        assert not violations(source, f"avs_viz.{name}", own, {"numpy", "cv2"}), name


def test_the_run_loop_reaches_the_world_through_its_factory_alone():
    """``sim`` talks to :class:`avs_viz.interface.World`: of ``avs_viz.world`` it imports the
    factory that builds the default world, nothing else (not the world, plant or sensors)."""
    world = {n for n in imports_of((PKG / "sim.py").read_text(), "avs_viz.sim") if n.startswith("avs_viz.world")}
    assert world == {"avs_viz.world.factory"}


def test_viser_is_imported_by_the_demo_alone_and_numba_nowhere():
    for module, source in list(modules()) + [m for sub in ("controller", "world", "viz") for m in modules(sub)]:
        roots = {n.split(".")[0] for n in imports_of(source, module)}
        assert "numba" not in roots, module
        if not module.startswith("avs_viz.viz"):
            assert "viser" not in roots, module


def test_the_checker_catches_a_broken_direction():
    """Each rule fails on a module that breaks it (so the tests above can fail)."""
    m = "avs_viz.controller.vstif"
    assert violations("from ..world.world import World\n", m, CONTROLLER_OWN, CONTROLLER_THIRD) == {
        "avs_viz.world.world"
    }
    assert violations("from .. import sim\n", m, CONTROLLER_OWN, CONTROLLER_THIRD) == {"avs_viz.sim"}
    assert violations("import numba\n", m, CONTROLLER_OWN, CONTROLLER_THIRD) == {"numba"}
    assert (
        violations("from .stereo import StereoRectifier\nimport numpy as np\n", m, CONTROLLER_OWN, CONTROLLER_THIRD)
        == set()
    )
    w = "avs_viz.world.world"
    assert violations("from ..controller.control import AVSController\n", w, WORLD_OWN, WORLD_THIRD) == {
        "avs_viz.controller.control"
    }
    assert violations("from ..interface import JointLimits\n", w, WORLD_OWN, WORLD_THIRD) == set()
    assert violations("import viser\n", w, WORLD_OWN, WORLD_THIRD) == {"viser"}
