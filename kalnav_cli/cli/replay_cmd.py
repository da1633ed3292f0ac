"""``kalnav replay LOG... --out DIR``: pipeline.replay, then pipeline.write_outputs."""

import sys
import time

import click

from kalnav_cli.cli.options import config_option, force_option, format_option, out_option, set_option


@click.command()
@click.argument("logs", nargs=-1, required=True, type=click.Path(dir_okay=False))
@config_option
@set_option
@out_option
@force_option
@format_option
@click.option("--sort", is_flag=True, help="Sort each file's rows by time (stable) instead of failing.")
@click.option("--quiet", "-q", is_flag=True, help="No progress indicator and no result line.")
@click.option("--strict", is_flag=True, help="Exit with status 1 when the health verdict is fail (outputs are still written).")
def replay(logs, config_path, overrides, out_dir, force, fmt, sort, quiet, strict):
    """Replay LOGS (CSV or Parquet) through the filter and write a run folder.

    The folder gets states, covariance and residuals tables, summary.json, summary.md and
    manifest.json. Events are processed in one total order: time, then sensor type priority,
    then sensor name, then file position on the command line, then row.
    """
    from kalnav_cli.errors import KalnavError
    from kalnav_cli.health import failures
    from kalnav_cli.pipeline import replay as run_replay
    from kalnav_cli.pipeline import write_outputs

    progress = ProgressBar() if not quiet and sys.stderr.isatty() else None
    result = run_replay(
        logs,
        config_path,
        overrides,
        sort=sort,
        command_line=["kalnav", *click.get_current_context().meta["kalnav.argv"]],
        progress=progress,
    )
    if progress is not None:
        progress.close()
    path = write_outputs(result, out_dir, fmt=fmt, force=force, input_paths=logs)
    if not quiet:
        s = result.summary
        click.echo(
            f"kalnav: {s['rows_read']} rows read; {s['measurement_components']} measurement components: "
            f"{s['accepted']} accepted, {s['rejected']} rejected; "
            f"{len(s['warnings'])} warning(s); wrote {path}"
        )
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
