"""Where the DBC and the example configs that ship with gradientd are, in a checkout and installed.

The repository keeps each of them once, in `dbc/` and `configs/` at its top. A wheel or
sdist install carries copies of both folders in the package, as `gradientd/_data/dbc/` and
`gradientd/_data/configs/` (setup.py's build step copies them; nothing in the tree is a
second copy). An editable install or a plain checkout has no `_data/` and reads the
top-level folders, so the code finds the same files either way.

A config names a bundled DBC as `gradientd:NAME.dbc` (gradientd.can.can_section); commands
take a bundled config as `gradientd:NAME.yaml` (`gradientd check-config
gradientd:jaguar-xkr.yaml`).
"""

from __future__ import annotations

from pathlib import Path

PACKAGE_DIR = Path(__file__).resolve().parent
PREFIX = "gradientd:"


def _root() -> Path:
    installed = PACKAGE_DIR / "_data"
    if installed.is_dir():
        return installed
    return PACKAGE_DIR.parent  # a checkout (or an editable install of one)


def dbc_dir() -> Path:
    """The folder of the bundled DBC files (dbc/ of the repository)."""
    return _root() / "dbc"


def configs_dir() -> Path:
    """The folder of the bundled example configs (configs/ of the repository)."""
    return _root() / "configs"


def config_path(name: str) -> Path:
    """The bundled config NAME (e.g. `jaguar-xkr.yaml`)."""
    return configs_dir() / name


def resolve(value: str | Path) -> Path:
    """A command-line config path: `gradientd:NAME.yaml` names a bundled config, anything
    else is a path as given."""
    text = str(value)
    if text.startswith(PREFIX):
        return config_path(text[len(PREFIX) :])
    return Path(value)


def bundled_configs() -> list[str]:
    """Names of the bundled configs, sorted."""
    return sorted(p.name for p in configs_dir().glob("*.yaml"))
