"""The package's directions: which module may import which.

``controller/`` sees pixels, joints and time: it imports numpy, scipy, OpenCV and the
package's ``interface``, ``errors`` and ``settings`` (the declaration of a setting) only, and
its own part of the configuration (``controller.config``), not the world's or the run's.
``world/`` is the only truth and does not import the controller. ``tracker`` reads images
and knows no truth. The library (``interface``, ``config``, ``controller/``, ``world/``,
``tracker``, ``sim``, ...) never imports the command line, the experiments or the demo. viser
lives in ``viz/`` alone. The import graph has no circle. Each rule is checked on the real
source, and the checker itself is shown to catch a broken direction.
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


CONTROLLER_OWN = {"avs_viz.controller", "avs_viz.interface", "avs_viz.errors", "avs_viz.settings"}
CONTROLLER_THIRD = {"numpy", "scipy", "cv2"}
WORLD_OWN = {"avs_viz.world", "avs_viz.interface", "avs_viz.errors", "avs_viz.settings", "avs_viz.tracker"}
WORLD_THIRD = {"numpy", "scipy", "cv2", "pinocchio", "example_robot_data", "mujoco"}


@pytest.mark.parametrize("module,source", list(modules("controller")), ids=lambda v: v if "." in str(v)[:40] else "")
def test_controller_imports_only_the_contract_and_numerics(module, source):
    assert not violations(source, module, CONTROLLER_OWN, CONTROLLER_THIRD)


@pytest.mark.parametrize("module,source", list(modules("world")), ids=lambda v: v if "." in str(v)[:40] else "")
def test_world_never_imports_the_controller_or_the_demo(module, source):
    assert not violations(source, module, WORLD_OWN, WORLD_THIRD)


def test_tracker_and_interface_know_no_truth():
    for name, own in (
        ("tracker", {"avs_viz.errors", "avs_viz.settings"}),
        ("interface", {"avs_viz.errors"}),
        ("settings", {"avs_viz.errors"}),
        ("errors", set()),
    ):
        source = (PKG / f"{name}.py").read_text()
        assert not violations(source, f"avs_viz.{name}", own, {"numpy", "cv2"}), name


def test_the_run_loop_reaches_the_world_through_its_factory_alone():
    """``sim`` talks to :class:`avs_viz.interface.World`: it imports the factory that builds a
    world from the settings (``avs_viz.worlds``), nothing of ``avs_viz.world`` (not the world,
    plant or sensors)."""
    names = imports_of((PKG / "sim.py").read_text(), "avs_viz.sim")
    assert "avs_viz.worlds" in names and not {n for n in names if n.startswith("avs_viz.world.")}


def test_viser_is_imported_by_the_demo_alone_and_numba_nowhere():
    for module, source in list(modules()) + [m for sub in ("controller", "world", "viz") for m in modules(sub)]:
        roots = {n.split(".")[0] for n in imports_of(source, module)}
        assert "numba" not in roots, module
        if not module.startswith("avs_viz.viz"):
            assert "viser" not in roots, module


#: the library: what a user's own script or arm imports; it never needs the command line
LIBRARY = ("interface", "config", "settings", "assets", "scene", "errors", "jsonout", "tracker", "sim", "worlds")
LIBRARY_PACKAGES = ("controller", "world")
NOT_IN_LIBRARY = {"avs_viz.cli", "avs_viz.experiments", "avs_viz.viz"}


def library_modules():
    for name in LIBRARY:
        yield f"avs_viz.{name}", (PKG / f"{name}.py").read_text()
    for sub in LIBRARY_PACKAGES:
        yield from modules(sub)


@pytest.mark.parametrize("module,source", list(library_modules()), ids=lambda v: v if "." in str(v)[:40] else "")
def test_the_library_never_imports_the_command_line_the_experiments_or_the_demo(module, source):
    bad = {n for n in imports_of(source, module) if any(n == x or n.startswith(x + ".") for x in NOT_IN_LIBRARY)}
    assert not bad, module


def test_the_controller_reads_only_its_own_part_of_the_configuration():
    """Not ``avs_viz.config`` (the run's, with the world's plant presets in it): ``controller.config``."""
    for module, source in modules("controller"):
        assert not {n for n in imports_of(source, module) if n == "avs_viz.config" or n.startswith("avs_viz.world")}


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


def package_graph(sources: dict[str, str]) -> dict[str, set[str]]:
    """The import graph of a package's modules: ``sources`` maps each module's file name
    (``avs_viz.controller.control``, a package as ``avs_viz.controller.__init__``) to its source;
    each module points to the package modules it names in any import (inside functions too),
    an imported attribute standing for its module and ``a.b.__init__`` for the package ``a.b``."""
    names = {m.removesuffix(".__init__"): m for m in sources}
    graph = {}
    for name, file in names.items():
        edges = set()
        for imp in imports_of(sources[file], file):
            while imp and imp not in names:  # an attribute (a function, a class): its module
                imp = imp.rpartition(".")[0]
            if imp and imp != name:
                edges.add(imp)
        graph[name] = edges
    return graph


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """A circle of imports in ``graph`` (its modules in order, the first repeated at the end), or ``None``."""
    state: dict[str, int] = {}  # 1: on the current path, 2: done
    path: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        path.append(node)
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == 1:
                return path[path.index(nxt) :] + [nxt]
            if nxt not in state and (found := visit(nxt)):
                return found
        path.pop()
        state[node] = 2
        return None

    for node in sorted(graph):
        if node not in state and (found := visit(node)):
            return found
    return None


def test_no_module_of_the_package_imports_itself_through_others():
    """No circle in the package's import graph, lazy imports inside functions included."""
    sources = {m: s for m, s in modules()}
    for sub in sorted({p.parent for p in PKG.rglob("*.py")} - {PKG}):
        sources.update(modules(str(sub.relative_to(PKG))))
    assert len(sources) == len(list(PKG.rglob("*.py")))
    graph = package_graph(sources)
    assert "avs_viz.controller.control" in graph["avs_viz.sim"]  # the graph sees the imports
    cycle = find_cycle(graph)
    assert cycle is None, " -> ".join(cycle)


def test_the_cycle_finder_catches_a_circle_through_a_lazy_import():
    sources = {
        "avs_viz.controller.__init__": '"""the package"""\n',
        "avs_viz.controller.law": "import numpy as np\n",
        "avs_viz.controller.control": "from .law import servo_command\nfrom .dynamic_broyden import make\n",
        "avs_viz.controller.dynamic_broyden": "def f():\n    from .control import servo_command\n",
    }
    graph = package_graph(sources)
    assert graph["avs_viz.controller.control"] == {"avs_viz.controller.law", "avs_viz.controller.dynamic_broyden"}
    assert find_cycle(graph) == [
        "avs_viz.controller.control",
        "avs_viz.controller.dynamic_broyden",
        "avs_viz.controller.control",
    ]
    sources["avs_viz.controller.dynamic_broyden"] = "from .law import servo_command\n"
    assert find_cycle(package_graph(sources)) is None
    assert find_cycle({"a": {"a.b"}, "a.b": {"c"}, "c": {"a"}}) == ["a", "a.b", "c", "a"]
