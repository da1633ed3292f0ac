"""``kalnav check RUN_DIR --baseline DIR``: golden regression check of a run folder.

Exit status: 0 pass (exact or within tolerances; also after --update), 1 regression, 2 the
check could not be made (bad option, unreadable run, baseline or tolerance file).
"""

import click


@click.command()
@click.argument("run_dir", type=click.Path(exists=True, file_okay=False))
@click.option("--baseline", "baseline_dir", type=click.Path(file_okay=False), required=True,
              help="Baseline folder (golden.json and the decimated states table).")
@click.option("--tolerances", "tolerances_path", type=click.Path(dir_okay=False), default=None,
              help="TOML file overriding the built-in tolerances (README: Regression checks).")
@click.option("--truth", "truth_path", type=click.Path(exists=True, dir_okay=False), default=None,
              help="Truth table (kalnav simulate's truth.parquet): compare, or with --update record, accuracy.")
@click.option("--update", is_flag=True, help="Rewrite the baseline from RUN_DIR (on purpose: the run becomes the reference).")
@click.pass_context
def check(ctx, run_dir, baseline_dir, tolerances_path, truth_path, update):
    """Check a run folder against a golden baseline.

    Byte-identical output files pass; otherwise every states column is compared at the
    baseline's times, and each sensor's accepted and rejected counts, mean NIS and innovation
    RMS (with --truth, the accuracy too), within tolerances. Prints what moved and by how much,
    worst first. Exit status: 0 pass, 1 regression, 2 the check could not be made.
    """
    from pathlib import Path

    from kalnav_cli.check import GOLDEN_FILE, check_report, compare_run, load_tolerances, write_baseline
    from kalnav_cli.errors import KalnavError

    try:
        tolerances = load_tolerances(tolerances_path)
        if update:
            existed = (Path(baseline_dir) / GOLDEN_FILE).is_file()
            if existed:
                _report_previous(run_dir, baseline_dir, tolerances, truth_path)
            write_baseline(run_dir, baseline_dir, truth_path)
            accuracy = f" with accuracy against {truth_path}" if truth_path else ""
            click.echo(f"kalnav check: --update: baseline {baseline_dir} {'rewritten' if existed else 'written'} "
                       f"from {run_dir}{accuracy}")
            return
        result = compare_run(run_dir, baseline_dir, tolerances, truth_path)
    except KalnavError as err:
        click.echo(f"kalnav: error: {err}", err=True)
        ctx.exit(2)
    click.echo(check_report(result, run_dir, baseline_dir), nl=False)
    ctx.exit(0 if result.passed else 1)


def _report_previous(run_dir, baseline_dir, tolerances, truth_path):
    """What the update changes: the check against the baseline about to be rewritten."""
    from kalnav_cli.check import check_report, compare_run
    from kalnav_cli.errors import KalnavError

    try:
        click.echo(check_report(compare_run(run_dir, baseline_dir, tolerances, truth_path), run_dir, baseline_dir),
                   nl=False)
    except KalnavError as err:
        click.echo(f"kalnav check: the previous baseline could not be compared: {err}")
