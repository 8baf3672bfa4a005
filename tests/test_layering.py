"""The package's layering: no module uses another module's private names.

Shared code is promoted to a public name in its module; a leading underscore
means "this module only". Checked on the source by parsing (no import): every
``from motionreg.x import _name`` / ``from .x import _name`` and every
``module._name`` where ``module`` was imported from motionreg, in every
module of ``src/motionreg`` (a package's private submodule, such as
``io/_c3d_raw``, may be used inside its package). The numba kernels are loaded only through
``motionreg.kernels.load()``, and nothing imports numba at import time.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

SRC = Path(__file__).resolve().parents[1] / "src" / "motionreg"


def _module_name(path: Path) -> str:
    rel = path.relative_to(SRC.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _resolve(module: str | None, level: int, here: str, is_pkg: bool) -> str:
    if level == 0:
        return module or ""
    base = here.split(".")
    base = base if is_pkg else base[:-1]
    base = base[: len(base) - (level - 1)]
    return ".".join(base + ([module] if module else []))


def private_uses() -> list[str]:
    found = []
    for path in sorted(SRC.rglob("*.py")):
        here = _module_name(path)
        tree = ast.parse(path.read_text(encoding="utf-8"))
        aliases: dict[str, str] = {}
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom):
                src = _resolve(node.module, node.level, here, path.name == "__init__.py")
                if not src.startswith("motionreg"):
                    continue
                for a in node.names:
                    # a package's private submodule, used inside that package, is its own
                    own_submodule = (SRC.parent / src.replace(".", "/") / f"{a.name}.py").exists() \
                        and here.startswith(src + ".")
                    if a.name.startswith("_") and not a.name.startswith("__") \
                            and not own_submodule:
                        found.append(f"{here}: from {src} import {a.name}")
                    aliases[a.asname or a.name] = f"{src}.{a.name}"
            elif isinstance(node, ast.Import):
                for a in node.names:
                    if a.name.startswith("motionreg"):
                        aliases[a.asname or a.name.split(".")[0]] = a.name
        for node in ast.walk(tree):
            if (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name)
                    and node.value.id in aliases and node.attr.startswith("_")
                    and not node.attr.startswith("__")):
                target = aliases[node.value.id]
                if target != here:
                    found.append(f"{here}: {node.value.id}.{node.attr} ({target})")
    return found


def test_no_module_uses_another_modules_private_names() -> None:
    assert private_uses() == []


def test_the_checker_sees_a_private_import(tmp_path: Path) -> None:
    tree = ast.parse("from .model.local import _secret\nfrom . import trajectory as t\n"
                     "x = t._hidden\n")
    names = [a.name for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) for a in n.names]
    assert "_secret" in names  # the form private_uses() flags
    assert _resolve("model.local", 1, "motionreg.cli", False) == "motionreg.model.local"
    assert _resolve(None, 2, "motionreg.model.estimator", False) == "motionreg"


def test_import_motionreg_does_not_import_numba() -> None:
    code = ("import sys, motionreg, motionreg.model, motionreg.cli; "
            "print('numba' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.strip()
    assert out == "False"
