"""``kalnav simulate --scenario NAME --seed N --out DIR``: a log with ground truth."""

import click

from kalnav_cli.cli.options import force_option, format_option, out_option


def _scenario_names():
    from kalnav_cli.sim import SCENARIOS

    return sorted(SCENARIOS)


@click.command()
@click.option("--scenario", required=True, help="Scenario name (an unknown name lists the known ones).", metavar="NAME")
@click.option("--seed", type=int, default=0, show_default=True, help="Random seed.")
@out_option
@force_option
@format_option
def simulate(scenario, seed, out_dir, force, fmt):
    """Simulate an Ackermann car and write log, truth and scenario.json to a folder."""
    from kalnav_cli.io.writers import write_run
    from kalnav_cli.sim import simulate as run_simulation

    names = _scenario_names()
    if scenario not in names:
        raise click.BadParameter(f"unknown scenario '{scenario}' (known: {', '.join(names)})", param_hint="--scenario")
    result = run_simulation(scenario, seed)
    path = write_run(
        out_dir,
        {"log": result.log, "truth": result.truth},
        {"scenario.json": result.metadata},
        fmt=fmt,
        force=force,
    )
    click.echo(f"kalnav: simulated '{scenario}' (seed {seed}): {len(result.log['t'])} log rows; wrote {path}")
