"""Dead reckoning aligned to position fixes (GPS or survey), window by window.

In each window the fixes are fitted by a similarity transform of the dead-reckoned antenna
track, linear in its four parameters::

    p_fix = p0 + A (d(t) + Rz(psi(t)) a),   A = [[a, -b], [b, a]] = s Rz(theta)

with d, psi the dead-reckoned position and heading and a the antenna's horizontal lever arm
(body x right, y forward). ``s = |A|`` is true distance per metre the speed sensor reads, so the
speed sensor's scale error is ``1/s - 1``; ``theta`` turns the gyro heading into absolute yaw.
"""

from dataclasses import dataclass

import numpy as np

from kalnav_cli.calibration.lsq import fit_linear
from kalnav_cli.calibration.motion import DeadReckoning, interpolate
from kalnav_cli.calibration.observability import MIN_WINDOW_DISTANCE_M


@dataclass(frozen=True)
class Alignment:
    """The used windows of an alignment; arrays of shape (w,) unless stated.

    Attributes
    ----------
    start_s, end_s : window spans (s), from the first to the last fix used.
    scale, scale_sigma : ``s = |A|`` and its sigma.
    rotation_rad : ``theta`` (rad): absolute yaw = dead-reckoned heading + theta.
    distance_m : distance travelled in each window (m, as the speed sensor reads it).
    fixes, rejected : int; fixes used and fix coordinates rejected as outliers.
    residual_sigma_m : float; rms misfit of a fix coordinate (m), fix noise plus track error.
    build : callable ``lag_s -> (design, observed, valid)``: all windows' fits in one block
        design, the track taken at ``t + lag`` (for the GPS time offset).
    kept : numpy.ndarray of bool; the rows of ``build`` the window fits kept.
    """

    start_s: np.ndarray
    end_s: np.ndarray
    scale: np.ndarray
    scale_sigma: np.ndarray
    rotation_rad: np.ndarray
    distance_m: np.ndarray
    fixes: int
    rejected: int
    residual_sigma_m: float
    build: object
    kept: np.ndarray

    def heading_at(self, t_s: np.ndarray, dr: DeadReckoning) -> tuple:
        """Absolute yaw (rad, not wrapped) at ``t_s`` inside the used windows: ``(yaw, valid)``."""
        window = np.searchsorted(self.end_s, t_s, side="left")
        clipped = np.minimum(window, len(self.end_s) - 1)
        valid = (window < len(self.end_s)) & (t_s >= self.start_s[clipped]) & (t_s >= dr.t[0]) & (t_s <= dr.t[-1])
        return np.interp(t_s, dr.t, dr.heading_rad) + self.rotation_rad[clipped], valid


def _rows(t_fix, xy_fix, dr: DeadReckoning, lever_arm_m, lag_s: float) -> tuple:
    """Design (2k, 4) and observations (2k,) of the fixes (x rows then y rows interleaved)."""
    t = t_fix + lag_s
    d, valid = interpolate(dr.t, dr.position_m, t)
    psi = np.interp(t, dr.t, dr.heading_rad)
    ax, ay = lever_arm_m
    # antenna = d + Rz(psi) a
    ex = d[:, 0] + ax * np.cos(psi) - ay * np.sin(psi)
    ey = d[:, 1] + ax * np.sin(psi) + ay * np.cos(psi)
    one, zero = np.ones_like(ex), np.zeros_like(ex)
    # x = p0x + a ex - b ey ;  y = p0y + b ex + a ey
    design = np.stack((np.column_stack((one, zero, ex, -ey)), np.column_stack((zero, one, ey, ex))), axis=1)
    return design.reshape(-1, 4), xy_fix.reshape(-1), np.repeat(valid, 2)


def align(t_fix, xy_fix, dr: DeadReckoning, lever_arm_m, window_s: float, min_fixes: int) -> "Alignment | None":
    """Align ``dr`` to fixes ``(t_fix (n,), xy_fix (n, 2))`` in windows of ``window_s`` seconds.

    A window is used when it holds ``min_fixes`` fixes on the track and the vehicle travels
    MIN_WINDOW_DISTANCE_M in it. Returns None when no window is usable (also when the dead
    reckoning has fewer than two samples, or there are no fixes: a log too short to align).
    """
    if dr.t.size < 2 or t_fix.size == 0:
        return None
    window = np.floor((t_fix - t_fix.min(initial=0.0)) / window_s).astype(np.int64) if np.isfinite(window_s) \
        else np.zeros(len(t_fix), dtype=np.int64)
    fits, pieces = [], []
    for w in np.unique(window):
        mine = np.flatnonzero(window == w)
        design, observed, valid = _rows(t_fix[mine], xy_fix[mine], dr, lever_arm_m, 0.0)
        on_track = mine[valid[::2]]
        if on_track.size < min_fixes:
            continue
        span = np.interp(t_fix[on_track[[0, -1]]], dr.t, dr.distance_m)
        if span[1] - span[0] < MIN_WINDOW_DISTANCE_M:
            continue
        design, observed, _ = _rows(t_fix[on_track], xy_fix[on_track], dr, lever_arm_m, 0.0)
        fit = fit_linear(design, observed, np.zeros(len(observed), dtype=np.int64))
        fits.append((t_fix[on_track[0]], t_fix[on_track[-1]], fit, span[1] - span[0]))
        pieces.append((on_track, fit.kept))
    if not fits:
        return None
    a, b = (np.array([f.params[k] for _, _, f, _ in fits]) for k in (2, 3))
    scale = np.hypot(a, b)
    # ds = (a da + b db) / s
    gradient = np.column_stack((a, b)) / scale[:, None]
    scale_sigma = np.array([np.sqrt(g @ f.covariance[2:, 2:] @ g) for g, (_, _, f, _) in zip(gradient, fits)])
    n_kept = sum(int(k.sum()) for _, k in pieces)
    rss = sum(f.residual_sigma**2 * max(int(f.kept.sum()) - 4, 1) for _, _, f, _ in fits)
    return Alignment(
        start_s=np.array([f[0] for f in fits]),
        end_s=np.array([f[1] for f in fits]),
        scale=scale,
        scale_sigma=scale_sigma,
        rotation_rad=np.arctan2(b, a),
        distance_m=np.array([f[3] for f in fits]),
        fixes=sum(len(rows) for rows, _ in pieces),
        rejected=sum(int((~k).sum()) for _, k in pieces),
        residual_sigma_m=float(np.sqrt(rss / max(n_kept - 4 * len(fits), 1))),
        build=_block_build(t_fix, xy_fix, dr, lever_arm_m, [rows for rows, _ in pieces]),
        kept=np.concatenate([k for _, k in pieces]),
    )


def _block_build(t_fix, xy_fix, dr, lever_arm_m, windows):
    """``lag -> (design, observed, valid)`` of every window's fixes, 4 block columns per window."""
    def build(lag):
        parts = [_rows(t_fix[rows], xy_fix[rows], dr, lever_arm_m, lag) for rows in windows]
        design = np.zeros((sum(len(p[1]) for p in parts), 4 * len(parts)))
        start = 0
        for w, (block, _, _) in enumerate(parts):
            design[start: start + len(block), 4 * w: 4 * w + 4] = block
            start += len(block)
        return design, np.concatenate([p[1] for p in parts]), np.concatenate([p[2] for p in parts])
    return build


def combined_scale(alignment: Alignment) -> tuple:
    """Weighted mean of the window scales and its sigma, ``(s, sigma_s)``.

    ``s = sum(w s_w) / sum(w)``, ``w = 1 / sigma_w^2``; the sigma ``sqrt(1 / sum w)`` is scaled by
    the Birge ratio ``sqrt(chi^2 / (W - 1))`` when the windows scatter more than their sigmas.
    """
    weight = 1.0 / alignment.scale_sigma**2
    mean = float(np.sum(weight * alignment.scale) / np.sum(weight))
    sigma = float(np.sqrt(1.0 / np.sum(weight)))
    if len(weight) > 1:
        # chi^2 = sum w (s_w - s)^2
        chi2 = float(np.sum(weight * (alignment.scale - mean) ** 2))
        sigma *= max(1.0, np.sqrt(chi2 / (len(weight) - 1)))
    return mean, sigma
