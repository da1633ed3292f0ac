"""The built-in scenarios (``urban``, ``hilly``, ``clean``, ``bench``, ``calibration``,
``poor_heading``) and the sample vehicle's sensors.

:data:`CALIBRATION` is the calibration test drive: full circles both ways, stops, and the known
errors of the calibration issue.

The sensor rates and noise of :data:`SAMPLE_SENSORS` are those of the sample vehicle in the
built-in default config (``kalnav_cli/config/default.toml``); a test keeps the two equal.
Stops are numbered from 0 in route order, the initial rest included.
"""

from dataclasses import replace

import numpy as np

from kalnav_cli.sim.route import Wave, stop, straight, turn
from kalnav_cli.sim.scenario import Scenario, SensorSpec, Vehicle

_DEG = np.pi / 180.0

#: The sample vehicle: wheelbase 2.7 m, GPS antenna 1.0 m ahead of and 1.5 m above the rear
#: axle, Doppler radar slanted 30 deg down.
SAMPLE_VEHICLE = Vehicle(wheelbase_m=2.7, gps_lever_arm_body_m=(0.0, 1.0, 1.5), doppler_slant_deg=30.0)

#: The sample vehicle's sensors without any error but noise (name -> spec). The offsets make
#: the streams asynchronous, except steering with encoder and GPS with both (tie-break order).
SAMPLE_SENSORS = {
    spec.name: spec
    for spec in (
        SensorSpec("encoder", rate_hz=20.0, sigma_si=(0.02,), sigma_scale_factor=0.01),
        SensorSpec("doppler", rate_hz=10.0, offset_s=0.010, sigma_si=(0.05,), sigma_scale_factor=0.02),
        SensorSpec("steering", rate_hz=10.0, sigma_si=(0.5 * _DEG,)),
        SensorSpec("gyro", rate_hz=20.0, offset_s=0.005, sigma_si=(0.3 * _DEG,)),
        SensorSpec("compass", rate_hz=5.0, offset_s=0.020, sigma_si=(2.0 * _DEG,)),
        SensorSpec("ahrs", rate_hz=10.0, offset_s=0.015, sigma_si=(0.5 * _DEG, 0.5 * _DEG, 1.5 * _DEG)),
        SensorSpec("gps", rate_hz=1.0, sigma_si=(1.5, 1.5, 3.0)),
        SensorSpec("survey", rate_hz=0.0, sigma_si=(0.05, 0.05, 0.05), at_stops=(1,)),
    )
}


def sensors_with(errors: dict) -> tuple:
    """The sample sensors with ``errors`` (name -> dict of SensorSpec changes) applied."""
    return tuple(replace(spec, **errors.get(name, {})) for name, spec in SAMPLE_SENSORS.items())


def _realistic_errors(**per_sensor) -> dict:
    """Per-sensor changes for a realistic drive: 1% dropouts on every periodic sensor, the usual
    outliers (GPS jumps of 15-40 m, encoder spikes of 1-4 m/s, compass jumps of 15-45 deg) and
    ``per_sensor`` (name -> dict of SensorSpec changes) on top."""
    outliers = {
        "gps": {"outlier_fraction": 0.005, "outlier_size_si": (15.0, 40.0)},
        "encoder": {"outlier_fraction": 0.002, "outlier_size_si": (1.0, 4.0)},
        "compass": {"outlier_fraction": 0.005, "outlier_size_si": (15.0 * _DEG, 45.0 * _DEG)},
    }
    return {
        name: {
            **({"dropout_fraction": 0.01} if spec.rate_hz > 0 else {}),
            **outliers.get(name, {}),
            **per_sensor.get(name, {}),
        }
        for name, spec in SAMPLE_SENSORS.items()
    }


URBAN = Scenario(
    name="urban",
    duration_s=600.0,
    legs=(
        stop(10.0),
        straight(260.0, 12.0),
        turn(90.0, 38.0, 5.0),
        straight(320.0, 13.0),
        stop(20.0),
        straight(220.0, 11.0),
        turn(-90.0, 38.0, 5.0),
        straight(420.0, 14.0),
        turn(35.0, 150.0, 10.0),
        straight(260.0, 13.0),
        turn(-90.0, 38.0, 5.0),
        straight(190.0, 10.0),
        stop(12.0),
        straight(300.0, 12.0),
        turn(-90.0, 38.0, 5.0),
        straight(380.0, 14.0),
        turn(-40.0, 160.0, 10.0),
        straight(220.0, 12.0),
        stop(25.0),
        straight(260.0, 12.0),
        turn(90.0, 38.0, 5.0),
        straight(320.0, 13.0),
        turn(90.0, 38.0, 5.0),
        straight(200.0, 11.0),
        stop(12.0),
        straight(300.0, 13.0),
        turn(-90.0, 38.0, 5.0),
        straight(400.0, 14.0),
        turn(90.0, 38.0, 5.0),
        straight(130.0, 12.0),
    ),
    pitch_waves=(Wave(1.5, 800.0), Wave(0.7, 270.0)),
    roll_waves=(Wave(0.3, 190.0),),
    vehicle=SAMPLE_VEHICLE,
    sensors=sensors_with(
        _realistic_errors(
            encoder={"scale_error": 0.005},
            doppler={"scale_error": -0.003},
            steering={"scale_error": 0.01, "bias_si": (0.2 * _DEG,)},
            gyro={"bias_si": (0.05 * _DEG,)},
            compass={"bias_si": (0.5 * _DEG,)},
            ahrs={"bias_si": (0.03 * _DEG, -0.03 * _DEG, -0.3 * _DEG)},
            survey={"at_stops": (1, 3)},
        )
    ),
)

HILLY = Scenario(
    name="hilly",
    duration_s=1200.0,
    legs=(
        stop(10.0),
        straight(600.0, 18.0),
        turn(60.0, 420.0, 17.0, bank_deg=5.0),
        straight(900.0, 20.0),
        turn(-75.0, 480.0, 17.0, bank_deg=6.0),
        straight(700.0, 19.0),
        turn(-90.0, 45.0, 6.0),
        straight(500.0, 15.0),
        stop(20.0),
        straight(800.0, 18.0),
        turn(45.0, 380.0, 16.0, bank_deg=4.0),
        straight(1300.0, 20.0),
        turn(-50.0, 400.0, 16.0, bank_deg=4.0),
        straight(900.0, 19.0),
        turn(90.0, 45.0, 6.0),
        straight(1000.0, 18.0),
        turn(70.0, 450.0, 17.0, bank_deg=5.0),
        straight(1400.0, 20.0),
        turn(-65.0, 420.0, 16.0, bank_deg=5.0),
        straight(1500.0, 19.0),
        turn(40.0, 350.0, 16.0, bank_deg=3.0),
        straight(1200.0, 18.0),
        stop(15.0),
        straight(1500.0, 20.0),
        turn(-80.0, 480.0, 17.0, bank_deg=6.0),
        straight(1800.0, 20.0),
        turn(55.0, 400.0, 16.0, bank_deg=4.0),
        straight(1000.0, 19.0),
        turn(-90.0, 45.0, 6.0),
        straight(400.0, 14.0),
    ),
    pitch_waves=(Wave(4.0, 1500.0), Wave(2.0, 520.0)),
    roll_waves=(Wave(0.5, 310.0),),
    vehicle=SAMPLE_VEHICLE,
    sensors=sensors_with(
        _realistic_errors(
            encoder={"scale_error": 0.004},
            doppler={"scale_error": -0.003},
            steering={"scale_error": -0.015, "bias_si": (-0.25 * _DEG,)},
            gyro={"bias_si": (-0.08 * _DEG,)},
            compass={"bias_si": (-0.6 * _DEG,)},
            ahrs={"bias_si": (-0.03 * _DEG, 0.03 * _DEG, 0.3 * _DEG)},
            gps={"outages_s": ((600.0, 720.0),)},
        )
    ),
)

CLEAN = Scenario(
    name="clean",
    duration_s=180.0,
    legs=(
        stop(5.0),
        straight(150.0, 10.0),
        turn(90.0, 38.0, 5.0),
        straight(220.0, 12.0),
        stop(15.0),
        straight(160.0, 10.0),
        turn(-90.0, 38.0, 5.0),
        straight(260.0, 12.0),
        turn(-30.0, 120.0, 9.0, bank_deg=2.0),
        straight(100.0, 12.0),
        turn(45.0, 140.0, 9.0, bank_deg=2.0),
        straight(80.0, 11.0),
    ),
    pitch_waves=(Wave(2.0, 600.0), Wave(1.0, 230.0)),
    roll_waves=(Wave(0.3, 170.0),),
    vehicle=SAMPLE_VEHICLE,
    sensors=sensors_with({}),
)

#: The performance benchmark's workload (issue: compiled replay loop): one hour of the hilly
#: route driven three times, with the reference C loop's streams (encoder 100 Hz, AHRS 50 Hz,
#: steering 20 Hz, GPS 1 Hz: about 616k readings). A 200 Hz grid keeps it quick to make.
BENCH = Scenario(
    name="bench",
    duration_s=3600.0,
    legs=HILLY.legs * 3,
    pitch_waves=HILLY.pitch_waves,
    roll_waves=HILLY.roll_waves,
    vehicle=SAMPLE_VEHICLE,
    sensors=tuple(
        replace(SAMPLE_SENSORS[name], rate_hz=rate, offset_s=offset)
        for name, rate, offset in (("encoder", 100.0, 0.0), ("steering", 20.0, 0.005),
                                   ("ahrs", 50.0, 0.01), ("gps", 1.0, 0.0))
    ),
    grid_rate_hz=200.0,
)

#: The calibration test drive (issue 5): a full circle each way, quarter turns both ways, three
#: stops, mild hills; encoder +3%, Doppler -2%, steering bias 1.5 deg, scale 0.95 and a cubic
#: -1.0/rad^2, compass bias 4 deg with a two-harmonic deviation, gyro bias 0.5 deg/s, AHRS
#: biases; the usual dropouts and outliers. A 200 Hz grid keeps it quick to make.
CALIBRATION = Scenario(
    name="calibration",
    duration_s=420.0,
    legs=(
        stop(20.0),
        straight(300.0, 12.0),
        turn(360.0, 180.0, 6.0),
        straight(250.0, 12.0),
        turn(90.0, 38.0, 5.0),
        straight(300.0, 13.0),
        stop(20.0),
        straight(250.0, 12.0),
        turn(-360.0, 180.0, 6.0),
        straight(300.0, 12.0),
        turn(-90.0, 38.0, 5.0),
        straight(300.0, 13.0),
        turn(35.0, 150.0, 10.0),
        straight(200.0, 12.0),
        stop(15.0),
        straight(300.0, 13.0),
        turn(-90.0, 38.0, 5.0),
        straight(250.0, 12.0),
    ),
    pitch_waves=(Wave(1.0, 700.0),),
    roll_waves=(Wave(0.3, 190.0),),
    vehicle=SAMPLE_VEHICLE,
    sensors=sensors_with(
        _realistic_errors(
            encoder={"scale_error": 0.03},
            doppler={"scale_error": -0.02},
            steering={"scale_error": -0.05, "bias_si": (1.5 * _DEG,), "cubic_error": -1.0},
            gyro={"bias_si": (0.5 * _DEG,)},
            compass={"bias_si": (4.0 * _DEG,), "deviation_si": (2.0 * _DEG, -1.5 * _DEG, 1.0 * _DEG, 0.8 * _DEG)},
            ahrs={"bias_si": (0.3 * _DEG, -0.2 * _DEG, 1.0 * _DEG)},
            survey={"at_stops": (1, 2)},
        )
    ),
    grid_rate_hz=200.0,
)

#: Built-in scenarios by name.
#: The report's finding on covariance coupling (seed 17; README: Linearised and extended mode):
#: a right turn onto a heading of about -60 deg, then 50 s straight at 10 m/s; encoder, gyro
#: and a poor compass (20 deg sigma), no GPS. Replayed with ``sensors.compass.sigma_deg=20`` and
#: ``filter.init=relative``, the position ellipse grows across the track with
#: ``filter.covariance_transition = "jacobian"`` and along it with ``"seed-6.3.3"``.
POOR_HEADING = Scenario(
    name="poor_heading",
    duration_s=60.0,
    legs=(stop(2.0), turn(-60.0, 60.0, 8.0), straight(600.0, 10.0)),
    sensors=(SAMPLE_SENSORS["encoder"], SAMPLE_SENSORS["gyro"],
             replace(SAMPLE_SENSORS["compass"], sigma_si=(20.0 * _DEG,))),
    vehicle=SAMPLE_VEHICLE,
    grid_rate_hz=200.0,
)

SCENARIOS = {scenario.name: scenario for scenario in (URBAN, HILLY, CLEAN, BENCH, CALIBRATION, POOR_HEADING)}
