"""``kalnav calibrate LOG... --config C --out calibrated.toml``: batch calibration fits of the
logs, written as a new config (and ``--report DIR``)."""

import click

from kalnav_cli.cli.options import config_option, note_first_compile, set_option, signals_held


@click.command()
@click.argument("logs", nargs=-1, required=True, type=click.Path(exists=True, dir_okay=False))
@config_option
@set_option
@click.option("--out", "out_path", type=click.Path(dir_okay=False), required=True,
              help="The calibrated config to write (never an input file).")
@click.option("--report", "report_dir", type=click.Path(file_okay=False), default=None,
              help="Folder for report.md and the fit plots.")
@click.option("--reference", "reference_path", type=click.Path(exists=True, dir_okay=False), default=None,
              help="Truth or states table (t and the 8 states) as the fits' independent reference.")
@click.option("--sort", is_flag=True, help="Sort out-of-order rows by time.")
@click.option("--filter/--no-filter", "augmented", default=True, show_default=True,
              help="Also replay the logs with calibration states in the filter and report their estimates.")
@click.option("--odometry-window-s", "odometry_window_s", type=float, default=None,
              help="Window length of the gyro-free odometry fit (s; default 40): the dead-reckoning horizon the "
                   "steering and speed calibration is held to with one start pose per window.")
@click.option("--force", is_flag=True, help="Replace an existing --out file and --report folder.")
def calibrate(logs, config_path, overrides, out_path, report_dir, reference_path, sort, augmented, odometry_window_s,
              force):
    """Fit encoder, Doppler and steering scale and bias, gyro and AHRS biases, compass deviation
    and time offsets from LOG(s); write a config with the determined values, each commented with
    its sigma and method. What the logs cannot determine is reported, not written. The augmented
    filter's estimates (calibration states, seed 5) are reported beside the fits."""
    from kalnav_cli.calibrate import calibrate as run_calibration
    from kalnav_cli.calibrate import check_config_output, write_calibrated_config, write_report
    from kalnav_cli.io.writers import check_output_folder
    from kalnav_cli.pipeline import input_files
    from kalnav_cli.config import load_config

    window = {} if odometry_window_s is None else {"odometry_window_s": odometry_window_s}
    config = load_config(config_path, overrides)
    # both outputs are refused before the fits, not after them
    inputs = input_files(logs, config.source, reference_path)
    check_config_output(out_path, inputs, force)
    if report_dir:
        check_output_folder(report_dir, force, inputs + [out_path])
    if augmented:
        note_first_compile("kalnav calibrate")
    run = run_calibration(logs, config, reference_path, sort=sort, augmented=augmented, **window)
    estimates = run.calibration.estimates
    determined = sum(e.determined for e in estimates)
    for warning in run.calibration.warnings:
        click.echo(f"kalnav calibrate: warning: {warning}", err=True)
    if run.filter is not None:
        from kalnav_cli.augmentation import Augmentation

        for name, e in run.filter.estimates.items():
            click.echo(f"kalnav calibrate: filter: {name} = {e['value']:.4g} +- {e['sigma']:.2g} {e['unit']}")
        for warning in Augmentation.warnings(run.filter.estimates):
            click.echo(f"kalnav calibrate: warning: filter: {warning}", err=True)
    images = None
    if report_dir:
        from kalnav_cli.plots.calibration import report_images

        images = report_images(run.figures, run.filter)
    # the figures are drawn before anything is written, and an interrupt (Ctrl-C, SIGTERM) waits
    # for both writes: it leaves both outputs or neither
    with signals_held():
        path = write_calibrated_config(run, out_path, force=force)
        report = None if images is None else write_report(run, report_dir, images, force=force, protected=(path,))
    if report is not None:
        click.echo(f"kalnav calibrate: report in {report}")
    click.echo(f"kalnav calibrate: {determined} of {len(estimates)} parameters determined; wrote {path}")
