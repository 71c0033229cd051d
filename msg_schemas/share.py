"""Where the cell's shipped files live: ``params/`` and ``msg_schemas/`` of a source tree, or of an install.

A source checkout (editable install, or running from the repository) uses its own top-level
folders; a wheel installs the same files under ``<prefix>/share/facet0_cell`` (the ament share
layout), found through ``sys.prefix``. The topic contract is also package data of ``msg_schemas``,
read from beside this module.
"""
from __future__ import annotations

import sys
from pathlib import Path

PACKAGE_SHARE = "facet0_cell"
_MARKER = Path("msg_schemas") / "topics.yaml"


def share_dir() -> Path:
    """The folder holding ``params/`` and ``msg_schemas/``.

    Raises:
        FileNotFoundError: if neither the source tree nor the install has them.
    """
    source = Path(__file__).resolve().parents[1]
    installed = Path(sys.prefix) / "share" / PACKAGE_SHARE
    for candidate in (source, installed):
        if (candidate / _MARKER).is_file() and (candidate / "params").is_dir():
            return candidate
    raise FileNotFoundError(f"no msg_schemas/topics.yaml and params/ in {source} or {installed}: "
                            "reinstall facet0-cell (pip install .) so that its share files are installed")


def params_dir() -> Path:
    """The shipped ROS 2 parameter files, one per node, and the cell description ``cell.yaml``."""
    return share_dir() / "params"


def contract_path() -> Path:
    """The topic contract, ``msg_schemas/topics.yaml``: package data of this package, in a source tree or a wheel."""
    return Path(__file__).resolve().with_name(_MARKER.name)
