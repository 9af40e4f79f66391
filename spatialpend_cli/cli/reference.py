"""The click command behind ``spatialpend``, as the docs' command-line reference reads it (mkdocs-click
documents click commands; typer builds this one from cli.app)."""

from __future__ import annotations

import typer

from . import app

command = typer.main.get_command(app)
