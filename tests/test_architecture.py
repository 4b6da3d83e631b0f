"""The import graph matches ARCHITECTURE.md: data flows one way, and the planner is domain-free.

Every module under ``src/wam`` is parsed (no import runs), and every ``import``/``from ... import``
in it, at module level or inside a function, is an edge. The layer order is written once, here.
"""

from __future__ import annotations

import ast
from pathlib import Path

SRC = Path(__file__).resolve().parents[1] / "src"

# Lowest first. A module may import its own layer and the layers below it, never one above.
# Packages on one rank do not depend on each other's order (datagen may use an adapter to write
# its samples; geometry and io are independent leaves).
LAYERS: tuple[tuple[str, ...], ...] = (
    ("wam.errors", "wam.progress"),
    ("wam.geometry", "wam.io"),
    ("wam.schemas",),
    ("wam.datagen", "wam.adapters", "wam.interop"),
    ("wam.datasets", "wam.check"),
    ("wam.train", "wam.release"),
    ("wam.plan",),
    ("wam.export",),
    ("wam.cli", "wam.reproduce"),
)

# The package root only defines ``__version__`` eagerly (its public names load lazily), so any
# layer may read the version from it.
ROOT = "wam"

# Planner modules that must work on any domain through wam.plan.protocol.PlanningEnv. The others
# are MinSlope-bound by definition: Table V's test episodes (evaluate), the proposal model's
# behaviour data (proposal_data) and the SAC baseline's gym environment (sac).
DOMAIN_FREE_PLAN = ("admissibility", "closed_loop", "diffusion", "geometric", "lookahead", "policies",
                    "proposal_net", "proposals", "protocol", "seeding", "table_v")

# A simulated domain may start from another's pile generator (the particle domains and the field-log
# simulator dig MinSlope piles), never reach into its simulator's internals. What the particle domains
# share (wam.datagen.particle_piles, particle_paths, repose, warp_env) lives beside them, in no domain.
DATAGEN_DOMAINS = ("wam.datagen.minslope", "wam.datagen.mpm", "wam.datagen.field_sim", "wam.datagen.dem",
                   "wam.datagen.pybullet")
PILE_SOURCE = ("wam.datagen.minslope", "wam.datagen.minslope.env", "wam.datagen.minslope.piles",
               "wam.datagen.minslope.materials")


def _modules() -> dict[str, Path]:
    out = {}
    for path in sorted((SRC / "wam").rglob("*.py")):
        parts = path.relative_to(SRC).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        out[name] = path
    return out


def _imports(name: str, path: Path, known: set[str]) -> set[str]:
    """The wam modules ``name`` imports (``from pkg import sub`` counts as ``pkg.sub`` where that
    is a module of ``known``)."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)]
                target = ".".join([*base, node.module] if node.module else base)
            else:
                target = node.module or ""
            found.add(target)
            found.update(f"{target}.{a.name}" for a in node.names if f"{target}.{a.name}" in known)
    return {m for m in found if m == ROOT or m.startswith(ROOT + ".")}


def _rank(module: str) -> int | None:
    for rank, packages in enumerate(LAYERS):
        if any(module == p or module.startswith(p + ".") for p in packages):
            return rank
    return None


def _edges() -> list[tuple[str, str]]:
    modules = _modules()
    known = set(modules)
    return [(name, target) for name, path in modules.items()
            for target in sorted(_imports(name, path, known)) if target != name]


def test_every_package_has_a_layer():
    unplaced = sorted({name for name in _modules() if name != ROOT and _rank(name) is None})
    assert not unplaced, f"modules outside the layer table of tests/test_architecture.py: {unplaced}"


def test_no_lower_layer_imports_a_higher_one():
    bad = []
    for src, dst in _edges():
        if dst == ROOT:
            continue
        rs, rd = _rank(src), _rank(dst)
        if rs is not None and rd is not None and rd > rs:
            bad.append(f"{src} -> {dst}")
    assert not bad, "imports against the layer order:\n" + "\n".join(bad)


def test_root_package_imports_nothing_eagerly():
    tree = ast.parse((SRC / "wam" / "__init__.py").read_text())
    top = [n for n in tree.body if isinstance(n, ast.Import | ast.ImportFrom) and n.module != "__future__"]
    assert not top, "wam/__init__.py must load its public names lazily"


def test_planner_core_is_domain_free():
    bad = [f"{s} -> {d}" for s, d in _edges()
           if s.rpartition(".")[2] in DOMAIN_FREE_PLAN and s.startswith("wam.plan.")
           and d.startswith("wam.datagen")]
    assert not bad, "planner modules importing a domain (use wam.plan.protocol.PlanningEnv):\n" + "\n".join(
        bad)


def test_simulated_domains_share_only_the_pile_source():
    bad = []
    for src, dst in _edges():
        home = next((d for d in DATAGEN_DOMAINS if src == d or src.startswith(d + ".")), None)
        other = next((d for d in DATAGEN_DOMAINS if dst == d or dst.startswith(d + ".")), None)
        if home and other and home != other and dst not in PILE_SOURCE:
            bad.append(f"{src} -> {dst}")
    assert not bad, "a domain reaching into another domain's internals:\n" + "\n".join(bad)


def test_the_checker_sees_a_violation(tmp_path):
    # The checker itself: a geometry module importing the planner is reported.
    path = tmp_path / "bad.py"
    path.write_text("def f():\n    from wam.plan.policies import make_policy\n")
    targets = _imports("wam.geometry.bad", path, {"wam.plan.policies"})
    assert "wam.plan.policies" in targets and _rank("wam.plan.policies") > _rank("wam.geometry.bad")
