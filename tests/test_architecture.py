"""docs/architecture.md against the package: every module it lists exists, and every module
of the package is listed in it, in the folder (layer) that holds it."""

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "sphstudy"


def _listed() -> set[str]:
    text = (ROOT / "docs" / "architecture.md").read_text()
    table = text.split("## Modules", 1)[1].split("\n## ", 1)[0]
    return set(re.findall(r"^\| `([a-z_/]+)` \|", table, flags=re.MULTILINE))


def _modules() -> set[str]:
    out = set()
    for path in PACKAGE.rglob("*.py"):
        rel = path.relative_to(PACKAGE).with_suffix("")
        if rel.parts[0] in ("campaigns", "slurm"):  # package data, not code
            continue
        if rel.name == "__init__" and len(rel.parts) > 1 and rel.parts[0] != "scenes":
            continue  # a layer's __init__ holds only its docstring
        out.add("/".join(rel.parts))
    return out


def test_every_module_is_listed_in_the_architecture_and_every_listed_module_exists():
    # given the modules of the package and the table of docs/architecture.md
    listed, present = _listed(), _modules()
    # then they are the same set: nothing undocumented, nothing stale
    assert present - listed == set(), "modules missing from docs/architecture.md"
    assert listed - present == set(), "docs/architecture.md lists modules that do not exist"


def test_every_layer_folder_holds_only_its_docstring_in_its_init():
    # given the layer packages (scenes/ is a registry and keeps code in its __init__)
    for init in PACKAGE.glob("*/__init__.py"):
        if init.parent.name == "scenes":
            continue
        # then the __init__ imports nothing, so importing a layer costs nothing
        assert not re.search(r"^\s*(from|import) ", init.read_text(), flags=re.MULTILINE), init
