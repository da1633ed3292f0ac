"""Exact kinematics of the simulated Ackermann car on the fine time grid (SPEC 1.2, 1.3).

The body reference point is the rear-axle centre, so the velocity is exactly along body y
(the principal motion assumption holds for translation). Attitude comes from the road: pitch
theta(s) and roll phi(s) are terrain functions of the distance travelled s, and yaw psi(s) is
the route heading. Their time derivatives follow by the chain rule, e.g. thetadot = V dtheta/ds,
so the body angular velocity w_b = E(theta, phi) @ [thetadot, phidot, psidot] is exact; the
state's yaw rate is its z component. Position is the integral of V R_b2n e_y.

References
----------
A. Kelly, CMU-RI-TR-94-19 (1994), sections 6.3.1 and 8.2.1; SPEC sections 1.2 and 1.3.
"""

from dataclasses import dataclass

import numpy as np

from kalnav_cli.sim.route import RoadGeometry, plan_speed, waves_and_slope


@dataclass(frozen=True)
class TruthGrid:
    """Ground truth on the fine grid; every array has shape (n,) unless stated.

    Attributes
    ----------
    t_s : time (s), ``arange(n) / grid_rate_hz``.
    distance_m : distance travelled s (m).
    speed_mps : forward speed V along body y (m/s).
    pitch_rad, roll_rad : Euler angles theta, phi (rad, small; not wrapped).
    yaw_rad : Euler angle psi (rad, continuous, not wrapped).
    angular_velocity_body_radps : shape (n, 3), body angular velocity w_b (rad/s; about body
        x right, y forward, z up); the state's yaw rate wz is column 2.
    position_nav_m : shape (n, 3), rear-axle centre in nav (m; x east, y north, z up).
    steer_rad : road-wheel steering angle alpha (rad).
    stops_s : (start, end) time of each stop leg (s), in route order.
    route_end_s : time the route is done (s); the car rests from then on.
    """

    t_s: np.ndarray
    distance_m: np.ndarray
    speed_mps: np.ndarray
    pitch_rad: np.ndarray
    roll_rad: np.ndarray
    yaw_rad: np.ndarray
    angular_velocity_body_radps: np.ndarray
    position_nav_m: np.ndarray
    steer_rad: np.ndarray
    stops_s: tuple
    route_end_s: float


def body_to_nav(pitch_rad, roll_rad, yaw_rad, vector_body: np.ndarray) -> np.ndarray:
    """Rotate body-frame vectors into nav: ``R_b2n(theta, phi, psi) @ a`` (SPEC 1.2).

    Parameters
    ----------
    pitch_rad, roll_rad, yaw_rad : numpy.ndarray, shape (n,)
        z-x-y Euler angles theta, phi, psi.
    vector_body : numpy.ndarray, shape (3,) or (n, 3)
        Body-frame vector(s) (x right, y forward, z up).

    Returns
    -------
    numpy.ndarray, shape (n, 3)
        The vectors in nav (x east, y north, z up).
    """
    cth, sth = np.cos(pitch_rad), np.sin(pitch_rad)
    cph, sph = np.cos(roll_rad), np.sin(roll_rad)
    cps, sps = np.cos(yaw_rad), np.sin(yaw_rad)
    a = np.broadcast_to(vector_body, (len(cth), 3))
    ax, ay, az = a[:, 0], a[:, 1], a[:, 2]
    # R_b2n = Rz(psi) Rx(theta) Ry(phi), written out in SPEC 1.2
    return np.column_stack(
        (
            (cps * cph - sps * sth * sph) * ax - sps * cth * ay + (cps * sph + sps * sth * cph) * az,
            (sps * cph + cps * sth * sph) * ax + cps * cth * ay + (sps * sph - cps * sth * cph) * az,
            -cth * sph * ax + sth * ay + cth * cph * az,
        )
    )


def euler_rates_to_body(pitch_rad, roll_rad, euler_rates: np.ndarray) -> np.ndarray:
    """Body angular velocity from z-x-y Euler rates: ``w_b = E(theta, phi) @ rates`` (SPEC 1.3).

    Parameters
    ----------
    pitch_rad, roll_rad : numpy.ndarray, shape (n,)
        theta and phi.
    euler_rates : numpy.ndarray, shape (n, 3)
        [thetadot, phidot, psidot] (rad/s, or rad per any common unit).

    Returns
    -------
    numpy.ndarray, shape (n, 3)
        w_b about body x, y, z, in the unit of ``euler_rates``.
    """
    cth, sth = np.cos(pitch_rad), np.sin(pitch_rad)
    cph, sph = np.cos(roll_rad), np.sin(roll_rad)
    theta_dot, phi_dot, psi_dot = euler_rates[:, 0], euler_rates[:, 1], euler_rates[:, 2]
    # E = [[cph, 0, -sph cth], [0, 1, sth], [sph, 0, cph cth]]
    return np.column_stack(
        (cph * theta_dot - sph * cth * psi_dot, phi_dot + sth * psi_dot, sph * theta_dot + cph * cth * psi_dot)
    )


def cumulative_trapezoid(rate: np.ndarray, step_s: float) -> np.ndarray:
    """Integral from the first sample of ``rate`` (shape (n, ...)) sampled every ``step_s``.

    The trapezoid rule's global error is about step^2 / 12 * (change of the rate's derivative),
    under a micrometre on the 1 kHz grid for car accelerations.
    """
    increments = (rate[1:] + rate[:-1]) * (step_s / 2.0)
    return np.concatenate((np.zeros_like(rate[:1]), np.cumsum(increments, axis=0)))


def truth_on_grid(scenario) -> TruthGrid:
    """Integrate the exact kinematics of ``scenario`` on its fine grid.

    Parameters
    ----------
    scenario : kalnav_cli.sim.scenario.Scenario

    Returns
    -------
    TruthGrid
        From t = 0 to ``duration_s`` inclusive, every ``1 / grid_rate_hz`` seconds.
    """
    plan = plan_speed(scenario.legs, scenario.limits, scenario.duration_s)
    geometry = RoadGeometry.from_legs(scenario.legs, plan.leg_start_m)
    n = scenario.grid_steps(scenario.duration_s, "duration_s") + 1
    t_s = np.arange(n) / scenario.grid_rate_hz
    speed, distance = plan.speed_and_distance(t_s)
    yaw, curvature, bank, bank_slope = geometry.evaluate(distance)
    pitch, pitch_slope = waves_and_slope(scenario.pitch_waves, distance)
    crossfall, crossfall_slope = waves_and_slope(scenario.roll_waves, distance)
    roll = bank + crossfall
    # Euler rates per metre: d(theta, phi, psi)/ds; in time, thetadot = V dtheta/ds and so on.
    rates_per_m = np.column_stack((pitch_slope, bank_slope + crossfall_slope, curvature))
    # w_b = E(theta, phi) @ [thetadot, phidot, psidot]  (SPEC 1.3), here per metre travelled
    angular_velocity_per_m = euler_rates_to_body(pitch, roll, rates_per_m)
    angular_velocity = speed[:, None] * angular_velocity_per_m
    # r' = V R_b2n e_y = V [-sps cth, cps cth, sth]
    velocity_nav = speed[:, None] * body_to_nav(pitch, roll, yaw, np.array([0.0, 1.0, 0.0]))
    position = cumulative_trapezoid(velocity_nav, 1.0 / scenario.grid_rate_hz)
    # alpha = atan(L wz / V): bicycle model about the rear axle. With wz / V taken per metre from
    # the road geometry it is exact while moving and, at rest, the angle the driver holds.
    steer = np.arctan(scenario.vehicle.wheelbase_m * angular_velocity_per_m[:, 2])
    return TruthGrid(
        t_s=t_s,
        distance_m=distance,
        speed_mps=speed,
        pitch_rad=pitch,
        roll_rad=roll,
        yaw_rad=yaw,
        angular_velocity_body_radps=angular_velocity,
        position_nav_m=position,
        steer_rad=steer,
        stops_s=plan.stops_s,
        route_end_s=plan.route_end_s,
    )
