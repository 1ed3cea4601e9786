"""The simulator must be independent of the estimator: it imports only itself, numpy, stdlib."""

import ast
import sys
from pathlib import Path

SIM = Path(__file__).resolve().parents[2] / "gradientd" / "sim"
ALLOWED_THIRD_PARTY = {"numpy"}


def _imports(path: Path) -> list[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    names = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names += [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            assert node.level == 0, f"{path.name}: use absolute imports"
            names.append(node.module or "")
    return names


def test_sim_imports_nothing_from_the_estimator_side():
    files = sorted(SIM.glob("*.py"))
    assert len(files) >= 7
    for f in files:
        for name in _imports(f):
            top = name.split(".")[0]
            if top == "gradientd":
                assert name.startswith("gradientd.sim"), f"{f.name} imports {name}"
            else:
                assert top in ALLOWED_THIRD_PARTY or top in sys.stdlib_module_names, (
                    f"{f.name} imports {name}"
                )
