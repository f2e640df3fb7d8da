"""Write the option tables of ``docs/commands.md`` from the command line itself.

Each table sits between ``<!-- options: walkintent CMD -->`` and ``<!-- /options -->`` and is
made from the same parameter objects that ``walkintent CMD --help`` prints (usage line, every
argument and option with its type, default, range and help), so the guide cannot disagree with
the program. ``tests/test_docs_commands.py`` fails when a table is stale or a command has none.

    python docs/cli_options.py           # rewrite the tables in place
    python docs/cli_options.py --check   # exit 1 if any table is out of date
"""

from __future__ import annotations

import re
import sys
from pathlib import Path
from typing import Any

GUIDE = Path(__file__).with_name("commands.md")
BLOCK = re.compile(r"(<!-- options: (?P<name>[^>]+?) -->\n)(?P<body>.*?)(<!-- /options -->)", re.S)


def leaf_commands() -> dict[str, Any]:
    """``{"walkintent synth": command, "walkintent data summary": command, ...}``."""
    import typer.main
    from walkintent_cli.main import app

    found: dict[str, Any] = {}

    def walk(command: Any, path: str) -> None:
        children = getattr(command, "commands", None)
        if children:
            for name, child in children.items():
                walk(child, f"{path} {name}")
        else:
            found[path] = command

    walk(typer.main.get_command(app), "walkintent")
    return found


def _cell(text: str) -> str:
    return " ".join(text.split()).replace("|", "\\|").replace("<", "&lt;").replace(">", "&gt;")


def render(path: str, commands: dict[str, Any] | None = None) -> str:
    """The usage line and the parameter table of one command, as ``--help`` gives them."""
    commands = leaf_commands() if commands is None else commands
    command = commands.get(path)
    if command is None:
        return f"*`{path}` is not a command of this version.*\n"
    ctx = command.make_context(path, [], resilient_parsing=True)
    lines = ["```text", command.get_usage(ctx), "```", "", "| argument / option | meaning |"]
    lines.append("| --- | --- |")
    for param in command.get_params(ctx):
        record = param.get_help_record(ctx)
        if record is None or "--help" in getattr(param, "opts", ()):
            continue
        names, help_text = record
        lines.append(f"| `{names.replace('|', '/')}` | {_cell(help_text)} |")
    return "\n".join(lines) + "\n"


def update(text: str, commands: dict[str, Any] | None = None) -> str:
    """``text`` with every options block re-rendered."""
    commands = leaf_commands() if commands is None else commands

    def replace(match: re.Match[str]) -> str:
        return match.group(1) + render(match.group("name").strip(), commands) + match.group(4)

    return BLOCK.sub(replace, text)


def documented(text: str) -> list[str]:
    """The command paths that have an options block in ``text``."""
    return [m.group("name").strip() for m in BLOCK.finditer(text)]


def main(argv: list[str]) -> int:
    text = GUIDE.read_text(encoding="utf-8")
    new = update(text)
    if "--check" in argv:
        if new != text:
            print(f"{GUIDE} is out of date: run python docs/cli_options.py", file=sys.stderr)
            return 1
        return 0
    if new != text:
        GUIDE.write_text(new, encoding="utf-8")
        print(f"updated {GUIDE}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
