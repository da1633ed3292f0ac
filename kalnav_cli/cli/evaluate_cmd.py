"""``kalnav evaluate RUN_DIR --reference FILE``: evaluate.evaluate, then Markdown or JSON."""

import click


@click.command()
@click.argument("run_dir", type=click.Path(file_okay=False))
@click.option("--reference", "reference_path", required=True, type=click.Path(dir_okay=False),
              help="Reference trajectory (CSV/Parquet): t and x, y (nav metres) or lat, lon (deg); optional valid.")
@click.option("--window", default=None, metavar="T0-T1", help="Score only the reference rows with T0 <= t <= T1 (s).")
@click.option("--probability", type=click.FloatRange(0.0, 1.0, min_open=True, max_open=True), default=0.95,
              show_default=True, help="Probability of the error ellipse of the coverage.")
@click.option("--checkpoint-m", "checkpoint_m", type=click.FloatRange(0.0, min_open=True), default=100.0,
              show_default=True, metavar="M", help="Distance travelled between error checkpoints (m).")
@click.option("--time-offset", "time_offset_s", type=float, default=0.0, show_default=True, metavar="S",
              help="Added to the reference's times (s): the offset that puts its clock on the run's (the "
                   "time_offset_s of the sensor it was recorded with).")
@click.option("--json", "as_json", is_flag=True, help="Print the report as JSON instead of Markdown.")
def evaluate(run_dir, reference_path, window, probability, checkpoint_m, time_offset_s, as_json):
    """Score the horizontal track of RUN_DIR against a reference trajectory.

    The track is interpolated linearly in time to each reference time inside its span; no
    rigid-body fit is made (the nav frame is absolute). Reports RMS, max, final error, error
    per distance travelled, errors at distance checkpoints and the error-ellipse coverage.
    """
    import json

    from kalnav_cli.alterations import parse_window
    from kalnav_cli.evaluate import evaluate as evaluate_run
    from kalnav_cli.evaluate import markdown

    report = evaluate_run(run_dir, reference_path, None if window is None else parse_window("--window", window),
                          probability, checkpoint_m, time_offset_s)
    click.echo(json.dumps(report, indent=2, sort_keys=True, allow_nan=False) if as_json else markdown(report),
               nl=as_json)
