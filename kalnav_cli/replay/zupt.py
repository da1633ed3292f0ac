"""Zero-velocity (zup) mode of the replay loop: entered and left on measurements only (seed
16.1.2; SPEC 11.5).

The speed sensors vote: a reading whose |speed| is below its sensor's threshold is *quiet*.
Zup mode is entered by the quiet reading that ends ``dwell_s`` seconds of quiet readings (of
every speed sensor, none above its threshold in between), and left by the first speed reading
above its threshold, which is then applied as usual; with ``max_silence_s`` > 0 also by the
first event more than that after the last speed reading (:func:`end_silent`: the speed sensors
fell silent). The filter state never enters into it, so there is always a way out (seed).

The state is propagated up to the reading that enters, which applies the zero-velocity
pseudo-measurement (:mod:`kalnav_cli.core.zupt`). In zup mode the loop holds the state (no
propagation, no Q) and withholds the encoder, Doppler and steering readings. At the reading
that leaves, the span since the last quiet reading, held until then, is propagated: the car
moved off somewhere in it.

The pseudo-measurement is applied once per stop, not at every speed reading: with the state
held, each further application would count the same knowledge again, and P_vv would shrink
without limit (after a 15 s stop to a sigma of 0.5 mm/s) while the car creeps below the
thresholds before it is seen to move: on the clean simulated drive's 20-run Monte Carlo the mean
NEES is 7.21 with it once per stop (6.71 without zero-velocity updates), 44.2 applied at every
reading."""

import math

from kalnav_cli.core.jit import jit, jit_cold
from kalnav_cli.replay import records
from kalnav_cli.replay.supervision import add_record

#: Slots of the zup state vector: in zup mode (1.0) or not, time of the first reading of the
#: current quiet run (NaN when none), time zup mode was entered, time of the last speed reading.
Z_ON, Z_QUIET_SINCE, Z_SINCE, Z_LAST_VOTE = range(4)
N_ZUPT = 4

#: What a speed reading did to the mode (:func:`zupt_vote`).
ZUPT_KEPT, ZUPT_ENTERED, ZUPT_LEFT = range(3)


@jit_cold
def zupt_vote(zupt, speed, threshold, t, s, e, dwell_s, rec_i, rec_f, carry, slot):
    """Count the speed reading ``speed`` (m/s, >= 0) of sensor ``s`` (event ``e``) at time ``t``.

    Updates ``zupt`` and writes a ``zupt_start`` or ``zupt_end`` record when the mode changes;
    returns :data:`ZUPT_ENTERED`, :data:`ZUPT_LEFT` or :data:`ZUPT_KEPT`. Called, not
    inlined: the loop handles the common case itself, a reading above its threshold while not
    in zup mode (:func:`moving`).
    """
    zupt[Z_LAST_VOTE] = t
    if speed < threshold:
        if math.isnan(zupt[Z_QUIET_SINCE]):
            zupt[Z_QUIET_SINCE] = t
        if zupt[Z_ON] == 0.0 and t - zupt[Z_QUIET_SINCE] >= dwell_s:
            zupt[Z_ON] = 1.0
            zupt[Z_SINCE] = t
            add_record(rec_i, rec_f, carry, slot, records.ZUPT_START, s, -1, e, 0, 0, t,
                       zupt[Z_QUIET_SINCE], speed, math.nan, math.nan, math.nan, math.nan)
            return ZUPT_ENTERED
        return ZUPT_KEPT
    moving(zupt, t)
    if zupt[Z_ON] == 1.0:
        zupt[Z_ON] = 0.0
        add_record(rec_i, rec_f, carry, slot, records.ZUPT_END, s, -1, e, 0, 0, t,
                   zupt[Z_SINCE], speed, math.nan, math.nan, math.nan, math.nan)
        return ZUPT_LEFT
    return ZUPT_KEPT


@jit_cold
def end_silent(zupt, t, e, rec_i, rec_f, carry, slot):
    """Leave zup mode at event ``e`` (time ``t``): no speed reading for longer than
    ``max_silence_s`` since the last one (``zupt[Z_LAST_VOTE]``); a ``zupt_end`` record without
    a sensor, cause :data:`~kalnav_cli.replay.records.CAUSE_SILENT`. Called, not inlined."""
    zupt[Z_ON] = 0.0
    zupt[Z_QUIET_SINCE] = math.nan
    add_record(rec_i, rec_f, carry, slot, records.ZUPT_END, -1, -1, e, records.CAUSE_SILENT, 0, t,
               zupt[Z_SINCE], math.nan, zupt[Z_LAST_VOTE], math.nan, math.nan, math.nan)


@jit
def moving(zupt, t):
    """A speed reading above its threshold at ``t``: the end of any quiet run."""
    zupt[Z_LAST_VOTE] = t
    zupt[Z_QUIET_SINCE] = math.nan
