"""``kalnav bench``: the performance benchmark (figures as ratios, never a pass/fail)."""

from pathlib import Path

import click


@click.command()
@click.option("--hours", type=click.FloatRange(min=0.01), default=1.0, show_default=True, help="Length of the workload.")
@click.option("--passes", type=click.IntRange(min=1), default=3, show_default=True, help="Timed loop passes.")
@click.option("--work", "work_dir", type=click.Path(file_okay=False), default=None,
              help="Folder for the workload and outputs (default: kalnav-bench in the temp folder).")
@click.option("--reference", "reference_dir", type=click.Path(file_okay=False), default="../shared/bench",
              show_default=True, help="Folder of the reference C loop (run-reference.sh); skipped if absent.")
@click.option("--json", "as_json", is_flag=True, help="Print the figures as JSON at the end.")
def bench(hours, passes, work_dir, reference_dir, as_json):
    """Measure the replay loop and whole replays on a simulated workload."""
    import json
    import tempfile

    from kalnav_cli.bench import run_bench

    work = Path(work_dir) if work_dir else Path(tempfile.gettempdir()) / "kalnav-bench"
    figures = run_bench(work, hours, passes, reference_dir, report=lambda line: click.echo(f"kalnav bench: {line}"))
    if as_json:
        click.echo(json.dumps(figures, indent=2))
