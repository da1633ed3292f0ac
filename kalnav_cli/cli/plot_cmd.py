"""``kalnav plot RUN_DIR``: plots.make_plots, then one line per note and the result."""

import click

from kalnav_cli.cli.options import force_option


@click.command()
@click.argument("run_dir", type=click.Path(file_okay=False))
@click.option("--truth", "truth_path", type=click.Path(dir_okay=False), default=None,
              help="Truth table (kalnav simulate's truth.parquet): adds the truth overlay, errors and NEES.")
@click.option("--out", "out_dir", type=click.Path(file_okay=False), default=None,
              help="Plot folder (default: RUN_DIR/plots; must be empty or new).")
@force_option
@click.option("--format", "fmt", type=click.Choice(["png", "svg", "pdf"]), default="png", show_default=True,
              help="Figure file format (report.html embeds PNG).")
@click.option("--ellipse-probability", "probability", type=click.FloatRange(0.0, 1.0, min_open=True, max_open=True),
              default=0.95, show_default=True, help="Probability of the position error ellipses.")
@click.option("--ellipse-every", "every_m", type=click.FloatRange(0.0, min_open=True), default=None, metavar="M",
              help="Metres of travelled path between ellipses (default: 30 to 60 ellipses).")
def plot(run_dir, truth_path, out_dir, force, fmt, probability, every_m):
    """Draw the figures of a run folder (Kelly 1994 fig. 17.2-17.9 and diagnostics) and report.html.

    Notes on anything missing (a sensor without readings, no GPS, a disabled sensor) go to
    stdout and into the figures and the report.
    """
    from kalnav_cli.plots import make_plots

    written = make_plots(run_dir, truth_path, out_dir, fmt, probability, every_m, force,
                         on_note=lambda note: click.echo(f"kalnav: note: {note}"))
    click.echo(f"kalnav: wrote {len(written) - 1} figures and {written[-1].name} to {written[-1].parent}")
