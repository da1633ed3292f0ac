"""``kalnav replay LOG... --out DIR``: pipeline.replay_to_folder (outputs streamed to the folder)."""

import sys
import time

import click

from kalnav_cli.cli.options import (
    alteration_options, config_option, force_option, format_option, note_first_compile, out_option, set_option,
)


@click.command()
@click.argument("logs", nargs=-1, required=True, type=click.Path(dir_okay=False))
@config_option
@set_option
@out_option
@force_option
@format_option
@click.option("--sort", is_flag=True, help="Sort each file's rows by time (stable) instead of failing.")
@click.option("--quiet", "-q", is_flag=True,
              help="No progress indicator, first-compile note or result line; warnings still go to stderr.")
@click.option("--strict", is_flag=True, help="Exit with status 1 when the health verdict is fail (outputs are still written).")
@alteration_options
def replay(logs, config_path, overrides, out_dir, force, fmt, sort, quiet, strict, **what_if):
    """Replay LOGS (CSV or Parquet) through the filter and write a run folder.

    The folder gets states, covariance and residuals tables, summary.json, summary.md and
    manifest.json. Events are processed in one total order: time, then sensor type priority,
    then sensor name, then file position on the command line, then row. The what-if options
    (--drop, --only, --outage, --decimate, --time-offset, --noise) change the run, not the log; the
    manifest and summary record what they changed.
    """
    from kalnav_cli.alterations import parse_alterations
    from kalnav_cli.errors import KalnavError
    from kalnav_cli.health import failures
    from kalnav_cli.pipeline import replay_to_folder

    alterations = parse_alterations(**what_if)
    if not quiet:
        note_first_compile()
    progress = ProgressBar() if not quiet and sys.stderr.isatty() else None
    try:
        result = replay_to_folder(
            logs,
            out_dir,
            config_path,
            overrides,
            sort=sort,
            command_line=["kalnav", *click.get_current_context().meta["kalnav.argv"]],
            progress=progress,
            alterations=alterations,
            fmt=fmt,
            force=force,
        )
    finally:
        if progress is not None:
            progress.close()
    path = out_dir
    s = result.summary
    for warning in s["warnings"]:
        click.echo(f"kalnav: warning: {warning}", err=True)
    if not quiet:
        click.echo(
            f"kalnav: {s['rows_read']} rows read; {s['measurement_components']} measurement components: "
            f"{s['accepted']} accepted, {s['rejected']} rejected; "
            f"{len(s['warnings'])} warning(s); wrote {path}"
        )
        if "alterations" in s:
            withheld = sum(c["withheld"] for c in s["alterations"]["sensors"].values())
            click.echo(f"kalnav: what-if run: {withheld} reading(s) withheld, "
                       f"{' '.join(s['alterations']['specs']) or 'time offsets of the config'}")
    health = result.summary["health"]
    if strict and health["overall"] == "fail":
        raise KalnavError(f"health verdict fail (--strict): {failures(health)} (details in {path}/summary.md)")


class ProgressBar:
    """A bar on stderr for replays that run longer than :attr:`DELAY_S` (short ones stay quiet).

    Wall-clock time decides only whether the bar is drawn; nothing of it reaches the outputs.
    """

    DELAY_S = 1.0
    WIDTH = 40

    def __init__(self):
        self.start = time.monotonic()
        self.shown = False

    def __call__(self, fraction):
        if not self.shown and time.monotonic() - self.start < self.DELAY_S:
            return
        self.shown = True
        filled = int(round(fraction * self.WIDTH))
        bar = "#" * filled + "." * (self.WIDTH - filled)
        click.echo(f"\rreplaying [{bar}] {fraction * 100:5.1f}%", err=True, nl=False)

    def close(self):
        """End the bar's line, if it was drawn."""
        if self.shown:
            click.echo("", err=True)
