"""The simulated car's route: legs, the speed plan over time and the road geometry over distance.

A route is a sequence of :class:`Leg` objects. A moving leg is a piece of road of a given length
driven at a cruise speed, straight or turning; a stop leg is a dwell at rest. The speed plan
(:class:`SpeedPlan`) strings the legs together in time with jerk-limited speed changes: the car
brakes at the end of a faster leg before a slower one (a corner, a stop) and accelerates at the
start of a faster leg after a slower one. Geometry (:class:`RoadGeometry`) is a function of the
distance travelled ``s`` only: heading change and road bank over each leg, plus terrain pitch and
roll undulations over the whole route.

All functions here are analytic and vectorised over time or distance (numpy arrays of shape (n,)).
"""

from dataclasses import dataclass

import numpy as np

from kalnav_cli.errors import ModelError


@dataclass(frozen=True)
class Leg:
    """One piece of the route; build it with :func:`straight`, :func:`turn` or :func:`stop`.

    Attributes
    ----------
    length_m : float
        Path length of a moving leg (m); 0 for a stop.
    speed_mps : float
        Cruise speed on a moving leg (m/s, > 0); 0 for a stop.
    turn_deg : float
        Heading change over the leg (deg), counter-clockwise (left) positive. The curvature
        rises and falls smoothly: kappa(u) = turn / length * (1 - cos(2 pi u)), u in [0, 1].
    bank_deg : float
        Peak road bank into the turn (deg, >= 0), with the shape (1 - cos(2 pi u)) / 2.
    dwell_s : float
        Time at rest of a stop leg (s, > 0); 0 for a moving leg.
    """

    length_m: float = 0.0
    speed_mps: float = 0.0
    turn_deg: float = 0.0
    bank_deg: float = 0.0
    dwell_s: float = 0.0

    @property
    def is_stop(self) -> bool:
        """True for a dwell at rest."""
        return self.dwell_s > 0.0


def straight(length_m: float, speed_mps: float) -> Leg:
    """A straight moving leg."""
    return Leg(length_m=length_m, speed_mps=speed_mps)


def turn(turn_deg: float, length_m: float, speed_mps: float, bank_deg: float = 0.0) -> Leg:
    """A turning leg (left for ``turn_deg`` > 0), optionally banked into the turn."""
    return Leg(length_m=length_m, speed_mps=speed_mps, turn_deg=turn_deg, bank_deg=bank_deg)


def stop(dwell_s: float) -> Leg:
    """A stop of ``dwell_s`` seconds."""
    return Leg(dwell_s=dwell_s)


def check_legs(legs) -> None:
    """Raise ModelError (naming ``legs[i]``) for a leg that is neither a valid move nor a stop."""
    if not legs:
        raise ModelError("legs: the route needs at least one leg")
    for i, leg in enumerate(legs):
        if leg.is_stop:
            if leg.length_m != 0.0 or leg.speed_mps != 0.0 or leg.turn_deg != 0.0 or leg.bank_deg != 0.0:
                raise ModelError(f"legs[{i}]: a stop (dwell_s > 0) must have zero length, speed, turn and bank")
        elif not (leg.length_m > 0.0 and leg.speed_mps > 0.0 and leg.dwell_s == 0.0):
            raise ModelError(
                f"legs[{i}]: a moving leg needs length_m > 0, speed_mps > 0 and dwell_s = 0 "
                f"(got {leg.length_m}, {leg.speed_mps}, {leg.dwell_s}); a stop needs dwell_s > 0"
            )
        if leg.bank_deg < 0.0:
            raise ModelError(f"legs[{i}].bank_deg: must be >= 0 (bank into the turn), got {leg.bank_deg}")


@dataclass(frozen=True)
class DriveLimits:
    """Limits of the jerk-limited speed changes.

    Attributes
    ----------
    accel_mps2, decel_mps2 : float
        Peak acceleration when speeding up and peak deceleration when braking (m/s^2, > 0).
    jerk_mps3 : float
        Peak jerk (m/s^3, > 0).
    """

    accel_mps2: float = 1.5
    decel_mps2: float = 2.0
    jerk_mps3: float = 2.0


def ramp_duration_s(v0_mps: float, v1_mps: float, limits: DriveLimits) -> float:
    """Duration of a cosine speed ramp from ``v0_mps`` to ``v1_mps`` within the limits.

    The ramp V = v0 + dV (1 - cos(pi tau / T)) / 2 has peak acceleration pi |dV| / (2 T) and
    peak jerk pi^2 |dV| / (2 T^2); T is the shortest duration meeting both limits.
    """
    dv = abs(v1_mps - v0_mps)
    accel = limits.accel_mps2 if v1_mps > v0_mps else limits.decel_mps2
    # T >= pi |dV| / (2 a_max)  and  T >= pi sqrt(|dV| / (2 j_max))
    return max(np.pi * dv / (2.0 * accel), np.pi * np.sqrt(dv / (2.0 * limits.jerk_mps3)))


@dataclass(frozen=True)
class SpeedPlan:
    """Speed over time as a sequence of phases, each a cosine ramp or a hold (v0 == v1).

    Attributes
    ----------
    start_s, duration_s : numpy.ndarray, shape (p,)
        Start time and duration of each phase (s); the last phase lasts past the end of the log.
    v0_mps, v1_mps : numpy.ndarray, shape (p,)
        Speed at the start and at the end of each phase (m/s).
    distance_start_m : numpy.ndarray, shape (p,)
        Distance travelled at the start of each phase (m).
    stops_s : tuple of (float, float)
        (start, end) time of each stop leg, in route order.
    leg_start_m : numpy.ndarray, shape (m,)
        Distance at which each moving leg starts (m), in route order.
    """

    start_s: np.ndarray
    duration_s: np.ndarray
    v0_mps: np.ndarray
    v1_mps: np.ndarray
    distance_start_m: np.ndarray
    stops_s: tuple
    leg_start_m: np.ndarray

    @property
    def route_end_s(self) -> float:
        """Time at which the route is done and the car rests (s); may be after the log's end."""
        return float(self.start_s[-1])

    def speed_and_distance(self, t_s: np.ndarray):
        """Speed V (m/s) and distance s (m) at times ``t_s`` (s, shape (n,)), both shape (n,)."""
        k = np.searchsorted(self.start_s, t_s, side="right") - 1
        tau = t_s - self.start_s[k]
        T = self.duration_s[k]
        v0 = self.v0_mps[k]
        dv = self.v1_mps[k] - v0
        # V = v0 + dV (1 - cos(pi tau / T)) / 2
        speed = v0 + dv * (1.0 - np.cos(np.pi * tau / T)) / 2.0
        # s = s0 + v0 tau + dV (tau / 2 - T / (2 pi) sin(pi tau / T))   (integral of V)
        distance = self.distance_start_m[k] + v0 * tau + dv * (tau / 2.0 - T / (2.0 * np.pi) * np.sin(np.pi * tau / T))
        return speed, distance


def plan_speed(legs, limits: DriveLimits, duration_s: float) -> SpeedPlan:
    """Build the speed plan of a route that starts and ends at rest.

    Parameters
    ----------
    legs : sequence of Leg
        The route (already checked by :func:`check_legs`).
    limits : DriveLimits
        Acceleration and jerk limits of the speed changes.
    duration_s : float
        Length of the log (s); after the route the car stays at rest until then.

    Raises
    ------
    ModelError
        When a moving leg is too short for the speed changes placed in it (names ``legs[i]``).
    """
    phases = []  # (duration_s, v0_mps, v1_mps)
    stop_index = []
    speeds = [0.0] + [leg.speed_mps for leg in legs] + [0.0]
    for i, leg in enumerate(legs):
        if leg.is_stop:
            stop_index.append(len(phases))
            phases.append((leg.dwell_s, 0.0, 0.0))
            continue
        v_in, v, v_out = speeds[i], speeds[i + 1], speeds[i + 2]
        ramps_in = [(ramp_duration_s(v_in, v, limits), v_in, v)] if v_in < v else []
        ramps_out = [(ramp_duration_s(v, v_out, limits), v, v_out)] if v_out < v else []
        ramp_m = sum(T * (a + b) / 2.0 for T, a, b in ramps_in + ramps_out)
        hold_m = leg.length_m - ramp_m
        if hold_m < 0.0:
            raise ModelError(
                f"legs[{i}]: length_m {leg.length_m} is too short for its speed changes "
                f"({v_in} -> {v} -> {v_out} m/s need {ramp_m:.1f} m)"
            )
        hold = [(hold_m / v, v, v)] if hold_m > 0.0 else []
        phases.extend(ramps_in + hold + ramps_out)
    durations = np.array([p[0] for p in phases])
    v0 = np.array([p[1] for p in phases])
    v1 = np.array([p[2] for p in phases])
    start = np.concatenate(([0.0], np.cumsum(durations)))
    distance_start = np.concatenate(([0.0], np.cumsum(durations * (v0 + v1) / 2.0)))
    # The car rests after the route until (past) the end of the log.
    rest_s = max(duration_s - start[-1], 0.0) + 1.0
    moving = [leg for leg in legs if not leg.is_stop]
    return SpeedPlan(
        start_s=start,
        duration_s=np.append(durations, rest_s),
        v0_mps=np.append(v0, 0.0),
        v1_mps=np.append(v1, 0.0),
        distance_start_m=distance_start,
        stops_s=tuple((float(start[k]), float(start[k + 1])) for k in stop_index),
        leg_start_m=np.concatenate(([0.0], np.cumsum([leg.length_m for leg in moving])))[:-1],
    )


@dataclass(frozen=True)
class Wave:
    """One sinusoidal terrain undulation over distance: amplitude_deg * sin(2 pi s / wavelength_m).

    It is zero at s = 0, so the route starts level.
    """

    amplitude_deg: float
    wavelength_m: float


def waves_and_slope(waves, distance_m: np.ndarray):
    """Sum of ``waves`` and its derivative over distance at ``distance_m``.

    Returns
    -------
    angle_rad, slope_rad_per_m : numpy.ndarray, shape (n,)
    """
    angle = np.zeros_like(distance_m)
    slope = np.zeros_like(distance_m)
    for wave in waves:
        k = 2.0 * np.pi / wave.wavelength_m
        amplitude = np.radians(wave.amplitude_deg)
        angle += amplitude * np.sin(k * distance_m)
        slope += amplitude * k * np.cos(k * distance_m)
    return angle, slope


@dataclass(frozen=True)
class RoadGeometry:
    """Heading, curvature and road bank of the moving legs as functions of distance.

    Attributes
    ----------
    start_m, length_m, turn_rad, bank_rad : numpy.ndarray, shape (m,)
        Start distance, length, heading change and signed bank (roll, right side down
        positive) of each moving leg.
    yaw_start_rad : numpy.ndarray, shape (m,)
        Heading at the start of each leg (rad, not wrapped; the route starts heading north).
    """

    start_m: np.ndarray
    length_m: np.ndarray
    turn_rad: np.ndarray
    bank_rad: np.ndarray
    yaw_start_rad: np.ndarray

    @classmethod
    def from_legs(cls, legs, leg_start_m: np.ndarray) -> "RoadGeometry":
        """Geometry of the moving legs of ``legs`` starting at ``leg_start_m`` (m)."""
        moving = [leg for leg in legs if not leg.is_stop]
        turn_rad = np.radians([leg.turn_deg for leg in moving])
        # A bank into a left turn lowers the left side: roll < 0 (positive roll = right side down).
        bank_rad = -np.sign(turn_rad) * np.radians([leg.bank_deg for leg in moving])
        return cls(
            start_m=leg_start_m,
            length_m=np.array([leg.length_m for leg in moving]),
            turn_rad=turn_rad,
            bank_rad=bank_rad,
            yaw_start_rad=np.concatenate(([0.0], np.cumsum(turn_rad)))[:-1],
        )

    def evaluate(self, distance_m: np.ndarray):
        """Road geometry at distances ``distance_m`` (m, shape (n,)).

        Returns
        -------
        yaw_rad : numpy.ndarray, shape (n,)
            Heading, psi(s) = psi_start + turn (u - sin(2 pi u) / (2 pi)), not wrapped.
        curvature_rad_per_m : numpy.ndarray, shape (n,)
            kappa(s) = dpsi/ds.
        bank_rad, bank_slope_rad_per_m : numpy.ndarray, shape (n,)
            Road bank (roll) and its derivative over distance.
        """
        j = np.clip(np.searchsorted(self.start_m, distance_m, side="right") - 1, 0, len(self.start_m) - 1)
        length = self.length_m[j]
        u = np.clip((distance_m - self.start_m[j]) / length, 0.0, 1.0)
        turn_rad = self.turn_rad[j]
        bank = self.bank_rad[j]
        phase = 2.0 * np.pi * u
        # psi = psi_start + turn (u - sin(2 pi u) / (2 pi))
        yaw = self.yaw_start_rad[j] + turn_rad * (u - np.sin(phase) / (2.0 * np.pi))
        # kappa = turn / L (1 - cos(2 pi u))
        curvature = turn_rad / length * (1.0 - np.cos(phase))
        # bank(s) = bank_peak (1 - cos(2 pi u)) / 2;  dbank/ds = bank_peak pi / L sin(2 pi u)
        bank_angle = bank * (1.0 - np.cos(phase)) / 2.0
        bank_slope = bank * np.pi / length * np.sin(phase)
        return yaw, curvature, bank_angle, bank_slope
