#!/usr/bin/env python3
"""List which of this environment's extension modules import, then check that numpy
computes through its bundled BLAS and that PyYAML's C loader works.

scripts/build-deb.sh runs it with the venv's interpreter before and after stripping the
shared objects: the two lists must be the same (stripping must not break a module), and
the checks must pass. Exit 1 with the failed check on its last line otherwise.
"""

from __future__ import annotations

import importlib
import importlib.machinery
import sysconfig
from pathlib import Path


def main() -> None:
    site = Path(sysconfig.get_path("purelib"))
    for so in sorted(site.rglob("*.so")):
        rel = so.relative_to(site)
        suffixes = importlib.machinery.EXTENSION_SUFFIXES
        suffix = next((s for s in suffixes if so.name.endswith(s)), None)
        if suffix is None or any(part.endswith(".libs") for part in rel.parts):
            continue  # a library that modules link to (auditwheel's *.libs/), not a module
        name = ".".join((*rel.parts[:-1], so.name[: -len(suffix)]))
        try:
            importlib.import_module(name)
            print("ok", name)
        except Exception as e:  # (the list is compared, before and after)
            print("fails", name, type(e).__name__)
    import numpy
    import yaml

    solved = numpy.linalg.solve(2 * numpy.eye(3), numpy.ones(3))
    assert numpy.allclose(solved, 0.5), f"numpy.linalg.solve gave {solved}"
    assert yaml.load("a: 1", Loader=yaml.CSafeLoader) == {"a": 1}, "yaml.CSafeLoader"
    print("numpy.linalg and yaml.CSafeLoader work")


if __name__ == "__main__":
    main()
