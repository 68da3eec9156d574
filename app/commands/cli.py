"""The `dbap` command. Each sub-command lives in app/commands/<name>.py and exposes
`register(app)`, so commands can be added without touching each other."""
from __future__ import annotations

import importlib

import typer

app = typer.Typer(no_args_is_help=True, add_completion=False, help="DBAP: demonstration-bootstrapped autonomous practicing.")

COMMANDS = ("demos", "practice", "serve", "reproduce", "token", "robot")

for _name in COMMANDS:
    importlib.import_module(f"app.commands.{_name}").register(app)


def main() -> None:
    app()
