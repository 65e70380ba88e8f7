"""The package's version: written once, in pyproject.toml, and read here from the installed
package's metadata (CITATION.cff is checked against it by tests/test_one_of_each.py). The
modules that record the version (result files, sweep stores, the CLI's ``--version``) import it
from here, never from the package's ``__init__``."""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("micromacro")
except PackageNotFoundError:  # the sources on sys.path without an installation
    __version__ = "0+unknown"

__all__ = ["__version__"]
