"""kalnav: replay time-stamped vehicle sensor logs through Kelly's navigation Kalman filter.

The filter is the 8-state body-frame EKF of A. Kelly, "A 3D State Space Formulation of a
Navigation Kalman Filter for Autonomous Vehicles", CMU-RI-TR-94-19 (1994).

The library entry point is ``kalnav_cli.pipeline.replay`` (what ``kalnav replay`` runs), with
``kalnav_cli.pipeline.write_outputs`` to write a run folder.
"""

__version__ = "0.1.0"
