"""The ``kalnav`` command group: click only, thin over library functions.

Exit status: 0 success, 1 a data, config or runtime error (one-line message naming the file,
row or key), 2 a usage error (click's own).
"""

import gc
import signal
import sys
import traceback

import click

from kalnav_cli import __version__
from kalnav_cli.errors import KalnavError


class KalnavGroup(click.Group):
    """Maps :class:`KalnavError` to a one-line message and exit status 1; keeps the argv given."""

    def parse_args(self, ctx, args):
        # the arguments as given, for the manifest (sys.argv is not them when called in-process)
        ctx.meta["kalnav.argv"] = list(args)
        return super().parse_args(ctx, args)

    def invoke(self, ctx):
        try:
            return super().invoke(ctx)
        except KalnavError as err:
            if ctx.obj and ctx.obj.get("debug"):
                traceback.print_exc()
            click.echo(f"kalnav: error: {err}", err=True)
            sys.exit(1)


@click.group(cls=KalnavGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="kalnav")
@click.option("--debug", is_flag=True, help="Show a traceback with errors.")
@click.pass_context
def cli(ctx, debug):
    """Replay vehicle sensor logs through Kelly's navigation Kalman filter (CMU-RI-TR-94-19)."""
    ctx.obj = {"debug": debug}


def main():
    """The ``kalnav`` console script and ``python -m kalnav_cli``: :func:`cli`, ending the process.

    Before the interpreter's teardown, the objects still alive are frozen out of the garbage
    collector (:func:`gc.freeze`): they are freed by reference counting all the same, and the
    collector's passes over them at exit took 0.3 s of a 3 s replay (1-hour bench log; README:
    Performance). Called in-process (tests), use :func:`cli`: it leaves the collector alone.

    A termination signal (SIGTERM, as ``kill`` and job schedulers send) ends the command as
    Ctrl-C does, by an exception: the run folder being written is removed with its staging
    folder (killed outright, the staging folders were left behind). Exit status 128 + 15.
    """
    signal.signal(signal.SIGTERM, _terminate)
    try:
        cli()
    finally:
        gc.freeze()


def _terminate(signum, _frame):
    """SIGTERM handler of :func:`main`: unwind the command (its ``finally`` and ``with`` blocks
    clean up), then exit with 128 + the signal number."""
    click.echo("kalnav: terminated", err=True)
    sys.exit(128 + signum)


def _register():
    from kalnav_cli.cli.audit_cmd import audit
    from kalnav_cli.cli.bench_cmd import bench
    from kalnav_cli.cli.calibrate_cmd import calibrate
    from kalnav_cli.cli.check_cmd import check
    from kalnav_cli.cli.config_cmd import config
    from kalnav_cli.cli.evaluate_cmd import evaluate
    from kalnav_cli.cli.geo_cmd import geo
    from kalnav_cli.cli.plot_cmd import plot
    from kalnav_cli.cli.replay_cmd import replay
    from kalnav_cli.cli.simulate_cmd import simulate

    for command in (replay, config, simulate, check, plot, bench, audit, calibrate, evaluate, geo):
        cli.add_command(command)


_register()
