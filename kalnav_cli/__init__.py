"""kalnav: replay time-stamped vehicle sensor logs through Kelly's navigation Kalman filter.

The filter is the 8-state body-frame EKF of A. Kelly, "A 3D State Space Formulation of a
Navigation Kalman Filter for Autonomous Vehicles", CMU-RI-TR-94-19 (1994).

The library entry point is :func:`kalnav_cli.replay` (see :mod:`kalnav_cli.pipeline`).
"""

__version__ = "0.1.0"


def replay(*args, **kwargs):
    """Run a replay; see :func:`kalnav_cli.pipeline.replay` (imported lazily)."""
    from kalnav_cli.pipeline import replay as _replay

    return _replay(*args, **kwargs)


__all__ = ["__version__", "replay"]
