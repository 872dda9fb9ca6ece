"""The package's layering (docs/design.md): every import of a handplanner
module, at the top of a file or inside a function, goes to a module of a
lower or the same layer, the imports form no circle, and importing the
planner loads neither the simulator nor the viewer (nor MuJoCo or meshcat)."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

PACKAGE = Path(__file__).resolve().parent.parent / "handplanner"

#: Layers, bottom first (docs/design.md's table).
LAYERS = [
    ["errors"],
    ["_kernels", "_mesh_kernels", "_distance_kernels", "_reach_kernels"],
    ["contacts", "wrench", "quality", "ows", "tws", "forces", "force_solvers", "noise", "approach"],
    ["mesh_io", "stable_poses", "objects", "generated", "world"],
    ["urdf", "description", "fingertips", "describe", "hand_ref", "fingers", "geometry_kinematics", "hand",
     "distance", "clearance"],
    ["closing", "reach", "proposals"],
    ["grasp"],
    ["execution", "candidates", "starts", "robustness", "planner"],
    ["decomposition", "mujoco_scene", "simulate_workers", "simulate"],
    ["viz", "plots", "paper"],
    ["batch", "db_schema", "database"],
    ["cli", "__init__"],
]
LAYER = {m: i for i, names in enumerate(LAYERS) for m in names}


def _imports(path: Path) -> set[str]:
    """The handplanner modules a file imports, anywhere in it."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom):
            if node.level == 1:
                names = [node.module] if node.module else [a.name for a in node.names]
            elif node.module and node.module.startswith("handplanner"):
                names = [node.module.partition(".")[2] or a.name for a in node.names] if node.module == "handplanner" \
                    else [node.module.split(".")[1]]
            else:
                continue
            out.update(n.split(".")[0] for n in names)
        elif isinstance(node, ast.Import):
            out.update(a.name.split(".")[1] for a in node.names if a.name.startswith("handplanner."))
    return out


def test_every_module_is_in_a_layer():
    modules = {p.stem for p in PACKAGE.glob("*.py")}
    assert modules == set(LAYER), (sorted(modules - set(LAYER)), sorted(set(LAYER) - modules))


def test_no_module_imports_one_above_it_and_no_circle():
    graph = {}
    for p in PACKAGE.glob("*.py"):
        deps = {d for d in _imports(p) if d in LAYER} - {p.stem, "__version__"}
        graph[p.stem] = deps
        above = sorted(d for d in deps if LAYER[d] > LAYER[p.stem])
        assert not above, f"{p.name} imports {above}, above its layer"
    # no circle: a topological order exists
    done: set[str] = set()
    while len(done) < len(graph):
        ready = [m for m, deps in graph.items() if m not in done and deps <= done]
        assert ready, f"import circle among {sorted(set(graph) - done)}"
        done.update(ready)


def test_the_planner_loads_neither_the_simulator_nor_the_viewer():
    code = ("import sys, handplanner.planner; "
            "print(sorted(m for m in ('mujoco', 'meshcat', 'coacd', 'handplanner.simulate', 'handplanner.viz') "
            "if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


def test_the_design_document_names_every_module():
    """docs/design.md's module table lists exactly the package's modules."""
    import re

    design = (PACKAGE.parent / "docs" / "design.md").read_text()
    table = design.split("## Modules")[1].split("```mermaid")[0]
    assert set(re.findall(r"`(\w+)\.py`", table)) == set(LAYER)
