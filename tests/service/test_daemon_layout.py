"""The Daemon's seams fit together: one definition per name, every declared call defined.

gradientd.service.daemon.Daemon is made of one mixin per seam over DaemonBase (see
gradientd/service/base.py). If two seams defined the same name, the order of the bases
would silently pick one; if a method of the seam interface (declared for the type checker
only) had no definition, the call would fail only when that path first runs.
"""

from __future__ import annotations

import ast
import inspect
from pathlib import Path

from gradientd.service import base
from gradientd.service.base import DaemonBase
from gradientd.service.daemon import Daemon

SEAMS = [c for c in Daemon.__mro__[1:] if c is not DaemonBase and issubclass(c, DaemonBase)]


def _own_names(cls: type) -> set[str]:
    return {n for n in vars(cls) if not (n.startswith("__") and n.endswith("__"))}


def _declared_interface() -> set[str]:
    """The methods under `if TYPE_CHECKING:` in DaemonBase's body."""
    tree = ast.parse(Path(inspect.getfile(base)).read_text())
    cls = next(n for n in tree.body if isinstance(n, ast.ClassDef) and n.name == "DaemonBase")
    blocks = [
        n for n in cls.body if isinstance(n, ast.If) and ast.unparse(n.test) == "TYPE_CHECKING"
    ]
    return {f.name for block in blocks for f in block.body if isinstance(f, ast.FunctionDef)}


def test_every_seam_is_a_base_of_the_daemon():
    assert [c.__name__ for c in SEAMS] == [
        "Lifecycle",
        "Reloader",
        "OutputSender",
        "EstimationLoop",
        "FrameIntake",
        "BusConnection",
    ]


def test_no_two_seams_define_the_same_name():
    seen: dict[str, str] = {}
    clashes = []
    for cls in [*SEAMS, DaemonBase, Daemon]:
        for name in _own_names(cls):
            if name in seen:
                clashes.append(f"{name}: {seen[name]} and {cls.__name__}")
            seen[name] = cls.__name__
    assert clashes == []


def test_every_method_of_the_seam_interface_is_defined_by_one_seam():
    declared = _declared_interface()
    assert len(declared) > 10  # the walk found the block
    owners = {name: [c.__name__ for c in SEAMS if name in vars(c)] for name in declared}
    assert {n: o for n, o in owners.items() if len(o) != 1} == {}
    assert not declared & set(vars(DaemonBase))  # for the type checker only
