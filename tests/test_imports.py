"""The package's import graph (ast over src/aermani): no cycle between modules, no import of a higher layer.

The layers follow the pipeline (docs/design.md §1: simulate -> collect -> window -> train -> predict online ->
score), each looking only backwards: the shared leaf modules, then sim, then control and models side by side (a
controller never sees a model class, a model never sees the simulator), data (which labels flights with the
controllers and windows them for the models), runtime, eval, training and the entry points. accel (the speed wing:
faster forms of the diffusion models' layers and reverse process) sits above models and below data, and is reached
only through its seams (ACCEL_SEAMS): the models call its layer factory (SEAMS, the one import against the road),
the runtime and what comes after it its Sampler.
"""

from __future__ import annotations

import ast
import graphlib
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "src"
# subpackages; an import must go to a lower number, and packages on one number (control, models) may not import
# each other. A top-level module (conventions.py, errors.py, ...) sits just above what it imports: the gaps of 10
# leave room for helpers below a layer (one that imports nothing sits at 0, below them all). accel, the speed wing,
# sits above the models whose layers it rewrites and below everything that runs them.
LAYERS = {"sim": 10, "control": 20, "models": 20, "accel": 25, "data": 30, "runtime": 40, "eval": 50, "training": 60}
# accel's seams, the only modules of it that code outside accel imports: the layer factory the models train through
# and the Sampler the runtime infers through
ACCEL_SEAMS = {"aermani.accel.layers", "aermani.accel.sampler"}
# and its switch (accel=auto|off), read by the config schemas and applied by the entry points
SWITCH, SWITCH_READERS = "aermani.accel.switch", {"aermani.config_schemas", "aermani.apps"}
# the modules a lower layer may import from a higher one: the models' layer factory
SEAMS = {"aermani.accel.layers"}


def modules(src: Path, package: str = "aermani") -> dict[str, Path]:
    out = {}
    for f in sorted((src / package).rglob("*.py")):
        parts = f.relative_to(src).with_suffix("").parts
        out[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = f
    return out


def import_edges(src: Path, package: str = "aermani") -> dict[str, set[str]]:
    """Module -> the package modules it imports anywhere in its body (function-level imports included)."""
    mods = modules(src, package)
    edges: dict[str, set[str]] = {m: set() for m in mods}
    for name, path in mods.items():
        here = name if path.name == "__init__.py" else name.rpartition(".")[0]  # what `from .` means here
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    up = here.split(".")[: len(here.split(".")) - node.level + 1]
                    base = ".".join(up + ([base] if base else []))
                targets = [base] + [f"{base}.{a.name}" for a in node.names]
            else:
                continue
            edges[name] |= {t for t in targets if t in mods and t not in (name, package)}
    return edges


def layers(edges: dict[str, set[str]]) -> dict[str, int | None]:
    """Layer of every module: its subpackage's (None: not in LAYERS), or for a top-level module one above the
    highest it imports (0 for a leaf)."""
    out: dict[str, int | None] = {}

    def of(m: str, seen=()) -> int | None:
        if m not in out:
            parts = m.split(".")
            if len(parts) > 2 or m + ".__init__" in edges or (len(parts) == 2 and parts[1] in LAYERS):
                out[m] = LAYERS.get(parts[1]) if len(parts) > 1 else None
            elif len(parts) == 1 or m in seen:  # the root package; a cycle (reported by test_no_import_cycle)
                out[m] = None
            else:
                below = [of(t, (*seen, m)) for t in edges[m]]
                out[m] = 1 + max((x for x in below if x is not None), default=-1)
        return out[m]

    for m in edges:
        of(m)
    return out


def unplaced(edges: dict[str, set[str]]) -> list[str]:
    return sorted({m.split(".")[1] for m, v in layers(edges).items() if "." in m and v is None})


def upward(edges: dict[str, set[str]]) -> list[str]:
    lay = layers(edges)
    return sorted(f"{a} -> {b}" for a, bs in edges.items() for b in bs
                  if lay[a] is not None and lay[b] is not None and a.split(".")[1] != b.split(".")[1]
                  and lay[b] >= lay[a] and b not in SEAMS)


def _inside(module: str, package: str) -> bool:
    return module == package or module.startswith(package + ".")


def past_the_seams(edges: dict[str, set[str]]) -> list[str]:
    """The imports of accel's internals from outside accel, one line each."""
    return sorted(f"{a} -> {b}" for a, bs in edges.items() for b in bs
                  if not _inside(a, "aermani.accel") and _inside(b, "aermani.accel") and b not in ACCEL_SEAMS
                  and not (b == SWITCH and a in SWITCH_READERS))


def cycle(edges: dict[str, set[str]]) -> list[str] | None:
    """One import cycle as a closed path of modules, or None."""
    try:
        graphlib.TopologicalSorter(edges).prepare()
    except graphlib.CycleError as e:
        return e.args[1]
    return None


@pytest.fixture(scope="module")
def edges():
    return import_edges(SRC)


def test_every_subpackage_has_a_layer(edges):
    assert not unplaced(edges), f"add {unplaced(edges)} to LAYERS in tests/test_imports.py (see its docstring)"


def test_no_import_of_a_higher_or_sibling_layer(edges):
    assert not upward(edges), "imports against the layering:\n" + "\n".join(upward(edges))


def test_accel_is_reached_only_through_its_seams(edges):
    assert not past_the_seams(edges), "imports of accel past its seams:\n" + "\n".join(past_the_seams(edges))
    # the check can fail: an import of a backend, of the package itself, from the runtime
    toy = {"aermani.runtime.online": {"aermani.accel.sampler", "aermani.accel.sampler.backends.native"},
           "aermani.models.diffusion": {"aermani.accel.layers", "aermani.accel"},
           "aermani.accel.sampler.draws": {"aermani.accel.sampler.fast", "aermani.models.diffusion"},
           "aermani.apps": {"aermani.accel.switch"}, "aermani.runtime.batch": {"aermani.accel.switch"}}
    assert past_the_seams(toy) == ["aermani.models.diffusion -> aermani.accel",
                                   "aermani.runtime.batch -> aermani.accel.switch",
                                   "aermani.runtime.online -> aermani.accel.sampler.backends.native"]


def test_no_import_cycle(edges):
    found = cycle(edges)
    assert found is None, "import cycle: " + " -> ".join(found)


def test_the_walker_finds_cycles_upward_and_relative_imports(tmp_path):
    """The checks above can fail: a toy package with a relative-import cycle and an upward import."""
    pkg = tmp_path / "aermani"
    for f, text in {"__init__.py": "", "sim/__init__.py": "", "models/__init__.py": "",
                    "sim/a.py": "from . import b\n", "sim/b.py": "def f():\n    from aermani.sim import a\n",
                    "models/m.py": "import aermani.sim.a\n", "sim/up.py": "from aermani.models.m import X\n"}.items():
        (pkg / f).parent.mkdir(parents=True, exist_ok=True)
        (pkg / f).write_text(text)
    e = import_edges(tmp_path)
    assert e["aermani.sim.a"] == {"aermani.sim", "aermani.sim.b"}  # `from . import b`: the package and b
    assert e["aermani.sim.b"] == {"aermani.sim", "aermani.sim.a"}  # a function-level import counts too
    assert upward(e) == ["aermani.sim.up -> aermani.models.m"]
    assert set(cycle(e)) == {"aermani.sim.a", "aermani.sim.b"}
    e["aermani.sim.b"].discard("aermani.sim.a")
    assert cycle(e) is None


def layer_groups(layers: dict[str, int]) -> list[set[str]]:
    """The subpackages bottom up, those on one number together: [{sim}, {control, models}, {data}, ...]."""
    return [{name for name, n in layers.items() if n == level} for level in sorted(set(layers.values()))]


def readme_road(text: str) -> list[set[str]]:
    """The README's road sentence ("The road is one way: sim -> control | models -> ...") as groups in order."""
    m = re.search(r"The road is one way: ((?:\w+(?:\s*\|\s*\w+)*\s*->\s*)+\w+)", text)
    assert m, "the README has no road sentence (`The road is one way: a -> b | c -> ...`)"
    return [{name.strip() for name in step.split("|")} for step in m.group(1).split("->")]


def test_the_readme_road_lists_the_layers_in_the_enforced_order():
    assert readme_road((ROOT / "README.md").read_text()) == layer_groups(LAYERS)
    # the sentence the README had (models above data, eval beside training) is told from the layering
    old = "The road is one way: sim -> control -> data -> models -> runtime -> eval / training; ..."
    parsed = readme_road(old)
    assert parsed == [{"sim"}, {"control"}, {"data"}, {"models"}, {"runtime"}, {"eval"}] != layer_groups(LAYERS)
    assert readme_road("The road is one way: sim -> models | control -> data;") == layer_groups(
        {"sim": 1, "control": 2, "models": 2, "data": 3})
