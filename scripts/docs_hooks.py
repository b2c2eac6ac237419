"""MkDocs hooks: the parts of the docs that are generated from the code at build time.

``mkdocs.yml`` names this file under ``hooks:``. Two pages hold a marker that is replaced here,
so that they cannot drift from what they describe:

- ``docs/api/index.md``: ``<!-- public-api -->`` becomes a table of every name of
  ``grare_sim.__all__`` (the public API), linked to the docs of the module that defines it today,
  the public constants with their values, and the mkdocstrings blocks of the classes and
  functions that no module page of ``docs/api/`` holds.
- ``docs/cli.md``: ``<!-- cli-reference -->`` becomes the ``--help`` text of ``grare-sim`` and of
  each of its subcommands, as ``grare_sim.cli.build_parser()`` builds them.
"""

from __future__ import annotations

import argparse
import contextlib
import inspect
import io
import os
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # document this checkout's package
PUBLIC_MARKER = "<!-- public-api -->"
CLI_MARKER = "<!-- cli-reference -->"
HELP_COLUMNS = "100"  # argparse wraps help text to $COLUMNS; fixed so the page does not depend on a terminal


def _target(name: str) -> tuple[str, str]:
    """(module, attribute) where the public name ``grare_sim.<name>`` is defined today."""
    import grare_sim

    where = getattr(grare_sim, "_PUBLIC", {}).get(name)
    if where is None:
        return "grare_sim", name
    return where if isinstance(where, tuple) else (where, name)


#: modules with a reference page of their own under docs/api/; public names defined there link to it
MODULE_PAGES = ("grare_sim.gym_env.pick_env", "grare_sim.detectors.base", "grare_sim.orders.base",
                "grare_sim.robots.spec", "grare_sim.types", "grare_sim.sim.suites", "grare_sim.errors")


def _short(value) -> str:
    text = repr(value)
    return f"`{text}`" if len(text) <= 40 else f"a `{type(value).__name__}`"


def _summary(value) -> str:
    doc = value.__doc__ or ""
    if inspect.isclass(value) and doc.startswith(f"{value.__name__}("):  # a dataclass's generated signature
        doc = ""
    doc = inspect.cleandoc(doc)
    first = doc.strip().split("\n\n")[0].replace("\n", " ").replace("|", "\\|")
    return first


def public_api() -> str:
    """Markdown for every name of ``grare_sim.__all__``: one table, then the docs of each class and
    function that no module page of docs/api/ holds."""
    import grare_sim

    constants, rows, blocks = [], [], []
    for name in grare_sim.__all__:
        module, attr = _target(name)
        value = getattr(grare_sim, name)
        if not (inspect.isclass(value) or inspect.isfunction(value)):
            constants.append(f"| `grare_sim.{name}` | {_short(value)} | `{module}` |")
            continue
        defined = f"{value.__module__}.{value.__qualname__}"
        rows.append(f"| [`grare_sim.{name}`][{defined}] | {'class' if inspect.isclass(value) else 'function'} | "
                    f"{_summary(value)} |")
        if value.__module__ not in MODULE_PAGES:
            blocks.append(f"::: {defined}\n    options:\n      heading: \"grare_sim.{name}\"\n"
                          f"      toc_label: \"{name}\"\n")
    out = ["## Classes and functions", "", "| name | kind | summary |", "|---|---|---|", *rows, "",
           "## Constants", "", "| name | value | defined in |", "|---|---|---|", *constants, "",
           "## Reference", "", "The classes and functions of the public API that the module pages "
           "(`grare_sim.gym_env.pick_env`, `grare_sim.detectors.base`, `grare_sim.orders.base`, "
           "`grare_sim.robots.spec`, `grare_sim.types`, `grare_sim.sim.suites`, `grare_sim.errors`) do not "
           "hold.", "", *blocks]
    return "\n".join(out)


def _help(parser: argparse.ArgumentParser) -> str:
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        parser.print_help()
    return buf.getvalue().rstrip()


def cli_reference() -> str:
    """Markdown with the help of ``grare-sim`` and of each subcommand, in the parser's order."""
    old = os.environ.get("COLUMNS")
    os.environ["COLUMNS"] = HELP_COLUMNS
    try:
        from grare_sim.cli import build_parser

        parser = build_parser()
        out = ["### `grare-sim`", "", "```text", _help(parser), "```", ""]
        subs = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
        for sub in subs:
            for name, p in sub.choices.items():
                out += [f"### `grare-sim {name}`", "", "```text", _help(p), "```", ""]
        return "\n".join(out)
    finally:
        if old is None:
            os.environ.pop("COLUMNS", None)
        else:
            os.environ["COLUMNS"] = old


def on_page_markdown(markdown: str, page, config, files) -> str:
    if PUBLIC_MARKER in markdown:
        markdown = markdown.replace(PUBLIC_MARKER, public_api())
    if CLI_MARKER in markdown:
        markdown = markdown.replace(CLI_MARKER, cli_reference())
    return markdown
