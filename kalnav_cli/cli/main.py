"""The ``kalnav`` command group: click only, thin over library functions.

Exit status: 0 success, 1 a data, config or runtime error (one-line message naming the file,
row or key), 2 a usage error (click's own).
"""

import os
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

    The process ends with :func:`os._exit` once the command has returned and stdout and stderr
    are flushed, skipping the interpreter's teardown: the command has closed its files and
    joined its writer threads by then, and the teardown only cost time (the garbage
    collector's passes took 0.3 s of a 3 s replay of the 1-hour bench log; README: Performance)
    and, now and then, the exit status: pyarrow's thread pool torn down at exit while one of
    its threads still ran aborted the process (``terminate called without an active
    exception``, exit status 134, about 1 run in 30 of a refused log on a loaded machine; a
    known pyarrow problem, apache/arrow#34314). Called in-process (tests), use :func:`cli`.

    A termination signal (SIGTERM, as ``kill`` and job schedulers send) or an interrupt (SIGINT,
    Ctrl-C) ends the command by an exception: the run folder being written is removed with its
    staging folder. Further signals are ignored while that clean-up runs (a second one cut it
    short, leaving the staging folder, and could crash the interpreter at exit while a writer
    thread was still running). Exit status 128 + the signal number (143, 130).
    """
    signal.signal(signal.SIGTERM, _terminate)
    signal.signal(signal.SIGINT, _terminate)
    try:
        cli()
        status = 0
    except SystemExit as done:
        status = _exit_status(done.code)
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(status)


def _exit_status(code) -> int:
    """The process exit status of ``SystemExit(code)``, as the interpreter would make it (a
    message is printed on stderr, status 1)."""
    if code is None:
        return 0
    if isinstance(code, int):
        return code
    print(code, file=sys.stderr)
    return 1


def _terminate(signum, _frame):
    """SIGTERM and SIGINT handler of :func:`main`: ignore both from now on, unwind the command
    (its ``finally`` and ``with`` blocks clean up), then exit with 128 + the signal number."""
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    click.echo("kalnav: interrupted" if signum == signal.SIGINT else "kalnav: terminated", err=True)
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
