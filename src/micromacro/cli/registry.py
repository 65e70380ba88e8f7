"""Sub-commands that other packages plug into ``micromacro``: the entry-point group
:data:`GROUP`, each entry point a function ``add_parser(subparsers)`` that adds its sub-command
(and sets ``func``, as the core's command modules do). The browser viewer registers ``view``
there (``pyproject.toml``), so that the core never imports it; a plugin is loaded only when the
parser is built."""

from __future__ import annotations

import argparse
from importlib.metadata import EntryPoint, entry_points

from ..exceptions import MicromacroError

GROUP = "micromacro.commands"


def plugin_commands() -> dict[str, EntryPoint]:
    """The registered sub-commands, by name (nothing is imported)."""
    return {ep.name: ep for ep in entry_points(group=GROUP)}


def add_plugin(sub: argparse._SubParsersAction, name: str) -> bool:
    """Add the registered sub-command ``name`` to ``sub``; False when none is registered. A
    plugin that is registered but cannot be loaded (a missing dependency) becomes a sub-command
    that fails with one line saying why."""
    ep = plugin_commands().get(name)
    if ep is None:
        return False
    try:
        add = ep.load()
    except Exception as e:  # an ImportError, or any error of the plugin's own import
        add_unavailable(sub, name, f"the {name!r} command ({ep.value}) cannot be loaded: {type(e).__name__}: {e}")
        return True
    add(sub)
    return True


def add_unavailable(sub: argparse._SubParsersAction, name: str, reason: str, summary: str | None = None) -> None:
    """A sub-command ``name`` that takes any arguments and fails with ``reason`` (one line,
    printed by :func:`micromacro.cli.main` as ``micromacro NAME: error: REASON``, exit status 2)."""
    # no option prefix: every argument, ``--help`` included, is collected and ignored
    p = sub.add_parser(name, help=summary or f"(unavailable) {reason}", prefix_chars="\0", add_help=False)
    p.add_argument("ignored", nargs="*")
    p.set_defaults(func=_Unavailable(reason))


class _Unavailable:
    def __init__(self, reason: str) -> None:
        self.reason = reason

    def __call__(self, args: argparse.Namespace) -> int:
        raise MicromacroError(self.reason)
