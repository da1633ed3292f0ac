"""Options shared by several commands, defined once, and the helpers their commands share."""

import contextlib
import signal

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


def alteration_options(command):
    """The what-if options of a replay (:mod:`kalnav_cli.alterations`), as keyword arguments
    ``drop, only, outage, decimate, time_offset, noise`` (tuples of the strings given) and
    ``noise_seed`` (int or None)."""
    options = (
        click.option("--drop", multiple=True, metavar="SENSOR",
                     help="Withhold every reading of SENSOR (ledgered 'withheld'; repeatable)."),
        click.option("--only", multiple=True, metavar="SENSOR,...",
                     help="Withhold the readings of every sensor not listed (repeatable; the lists are joined)."),
        click.option("--outage", multiple=True, metavar="SENSOR:T0-T1",
                     help="Withhold SENSOR's readings with T0 <= t <= T1, in s of the log's time (repeatable)."),
        click.option("--decimate", multiple=True, metavar="SENSOR:N",
                     help="Keep every Nth reading of SENSOR from its first, withhold the rest."),
        click.option("--time-offset", "time_offset", multiple=True, metavar="SENSOR:SECONDS",
                     help="Add SECONDS to SENSOR's logged times (overrides sensors.SENSOR.time_offset_s)."),
        click.option("--noise", multiple=True, metavar="SENSOR:SIGMA",
                     help="Add Gaussian noise of SIGMA (converted units: m/s, rad, rad/s, m) to SENSOR's readings "
                          "and raise its sigma to sqrt(sigma^2 + SIGMA^2) (repeatable)."),
        click.option("--noise-seed", "noise_seed", type=int, default=None, metavar="N",
                     help="Seed of the --noise draws (default 0)."),
    )
    for option in reversed(options):
        command = option(command)
    return command


def note_first_compile(prog: str = "kalnav"):
    """Say on stderr, before a command replays, when the compiled replay loop is not cached yet:
    the first replay after an install or an upgrade compiles it for this machine (75-90 s on
    the bench machine) and caches it."""
    from kalnav_cli.core.jit import CACHE_DIR
    from kalnav_cli.replay.engine import loop_is_cached

    if not loop_is_cached():
        click.echo(f"{prog}: compiling the replay loop for this machine, once (about 1.5 minutes; "
                   f"cached in {CACHE_DIR})", err=True)



@contextlib.contextmanager
def signals_held():
    """Hold SIGINT and SIGTERM back while the block runs: one that arrives meanwhile is raised
    again, to its own handler, when the block ends. For the writes of outputs that belong
    together (a calibrated config and its report): an interrupt stops the command before both
    or after both, not between. (The handlers are swapped rather than the signals masked: a
    mask holds only the main thread's, and pyarrow's and numba's threads would take them.)
    Call it in the main thread."""
    caught = []
    previous = {signum: signal.signal(signum, lambda number, _frame: caught.append(number))
                for signum in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)
        for signum in dict.fromkeys(caught):
            signal.raise_signal(signum)
