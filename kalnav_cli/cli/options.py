"""Options shared by several commands, defined once."""

import click

config_option = click.option(
    "--config",
    "config_path",
    type=click.Path(dir_okay=False),
    default=None,
    help="TOML sensor/noise config (default: the built-in sample-vehicle config).",
)
set_option = click.option(
    "--set",
    "overrides",
    multiple=True,
    metavar="KEY.PATH=VALUE",
    help="Override a config key, e.g. --set sensors.gps.sigma_m=[2,2,4] (repeatable).",
)
out_option = click.option(
    "--out", "out_dir", type=click.Path(file_okay=False), required=True, help="Output folder (must be empty or new)."
)
force_option = click.option("--force", is_flag=True, help="Replace a non-empty output folder.")
format_option = click.option(
    "--format", "fmt", type=click.Choice(["parquet", "csv"]), default="parquet", show_default=True, help="Table format."
)
