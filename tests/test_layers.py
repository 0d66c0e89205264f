"""The package reads as its architecture: no module imports a higher layer, and none imports the package
``__init__`` (docs/architecture.md, "Rules")."""

import ast
from pathlib import Path

import lerobot_contactguard

ROOT = Path(lerobot_contactguard.__file__).parent
LAYERS = (
    ("version", "configs", "run_only_config", "robots", "world_model"),
    ("attempts", "probe", "sim"),
    ("features",),
    ("guard", "train_predictor"),
    ("evaluation", "guarded", "path_check", "fit"),
    ("closed_loop", "demo", "bench"),
    ("scripts",),
)
"""Lowest first: a unit (a subpackage or a top-level module) may import its own layer and those below."""
SIDE = {"sim": {"robots", "run_only_config"}}
"""Units that may import only these lower units (the simulator knows its robot and lerobot's policy contract,
nothing of the guard)."""


def _unit(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "__init__"


def _imports(path: Path) -> set[str]:
    """Package modules ``path`` imports, as dotted names (relative imports resolved)."""
    module = ".".join(path.relative_to(ROOT.parent).with_suffix("").parts)
    package = module.removesuffix(".__init__") if path.name == "__init__.py" else module.rsplit(".", 1)[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names if a.name.startswith("lerobot_contactguard")}
        elif isinstance(node, ast.ImportFrom):
            base = package.split(".")[: len(package.split(".")) - node.level + 1] if node.level else []
            target = ".".join([*base, *([node.module] if node.module else [])])
            if target == "lerobot_contactguard":
                found |= {f"{target}.{a.name}" for a in node.names}
            elif target.startswith("lerobot_contactguard"):
                found.add(target)
    return found


def _layer(unit: str) -> int:
    return next(i for i, layer in enumerate(LAYERS) if unit in layer)


def test_every_unit_has_a_layer():
    modules = {p.stem for p in ROOT.glob("*.py")} - {"__init__"}
    packages = {p.parent.name for p in ROOT.glob("*/__init__.py")}
    units = modules | packages
    assert units == {u for layer in LAYERS for u in layer}


def test_no_module_imports_a_higher_layer_or_the_package_init():
    bad = []
    for path in sorted(ROOT.rglob("*.py")):
        own = _unit(".".join(path.relative_to(ROOT.parent).with_suffix("").parts))
        if own == "__init__":
            continue  # the facade registers the lerobot types
        for target in sorted(_imports(path)):
            unit = _unit(target)
            if unit == own:
                continue
            if unit == "__init__" or unit not in {u for layer in LAYERS for u in layer}:
                bad.append(f"{path.relative_to(ROOT)} imports the package __init__ ({target})")
            elif _layer(unit) > _layer(own) or (own in SIDE and unit not in SIDE[own]):
                bad.append(f"{path.relative_to(ROOT)} ({own}) imports {target} ({unit})")
    assert not bad, "\n".join(bad)
