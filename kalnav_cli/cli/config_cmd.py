"""``kalnav config show`` and ``kalnav config init PATH``."""

from pathlib import Path

import click

from kalnav_cli.cli.options import config_option, set_option
from kalnav_cli.errors import OutputError


@click.group()
def config():
    """Show or start a TOML config."""


@config.command("show")
@config_option
@set_option
def show(config_path, overrides):
    """Print the effective config (defaults filled in, overrides applied)."""
    from kalnav_cli.config import load_config

    click.echo(load_config(config_path, overrides).to_toml(), nl=False)


@config.command("init")
@click.argument("path", type=click.Path(dir_okay=False))
@click.option("--force", is_flag=True, help="Overwrite an existing file.")
def init(path, force):
    """Write a commented starting config (the built-in sample vehicle) to PATH."""
    from kalnav_cli.config import starter_toml
    from kalnav_cli.io.writers import write_text_atomically

    target = Path(path)
    if target.exists() and not force:
        raise OutputError(f"{path}: exists; use --force to overwrite")
    write_text_atomically(target, starter_toml())
    click.echo(f"kalnav: wrote {path}")
