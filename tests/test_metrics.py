"""asv_envs.metrics.episode_metrics: formation RMS by phase, sample counts, broken-edge steps.

Checked against independent loops over a synthetic episode whose clock accumulates
control_dt like the env's (so 20 s and 210 s read a few 1e-12 off), with large errors
planted on the window edges (a wrong comparison moves the RMS by far more than the
tolerance) and a vessel lost half way (NaN entries, left out).
"""

from __future__ import annotations

import math
import types

import numpy as np
import pytest

from asv_envs.config import STATIC_PHASE, TRANSIENT
from asv_envs.metrics import episode_metrics

DT, CONTROL_DT = 0.1, 0.005  # [s] agent step and inner control step


def _clock(n_steps):
    """t of the reset and of every agent step, summed control step by control step as the sim does."""
    t, out = 0.0, [0.0]
    for _ in range(n_steps):
        for _ in range(round(DT / CONTROL_DT)):
            t += CONTROL_DT
        out.append(t)
    return np.array(out)


def _scenario(edges=((0, 1), (1, 2)), R_bar_m=6.0):
    radii = types.SimpleNamespace(R=1.0, R_bar_m=R_bar_m)
    return types.SimpleNamespace(radii=radii, obstacles=(), edges=tuple(edges), u_s=0.01)


def _episode(duration, n=3, lost_from=None, seed=0, offset=0.0):
    rng = np.random.default_rng(seed)
    k = round(duration / DT)
    t = _clock(k)
    t[1:] += offset  # [s] a clock a little ahead or behind the nominal times
    err = rng.uniform(0.0, 0.5, size=(k + 1, n))
    # planted edges: step index i has nominal time i * DT
    for i, v in ((200, 50.0), (201, 7.0), (2100, 30.0), (2101, 90.0)):
        if i <= k:
            err[i] = v
    if lost_from is not None:
        err[round(lost_from / DT):, n - 1] = np.nan
    max_edge = rng.uniform(2.0, 5.0, size=k + 1)
    max_edge[[0, 5, 17, 18]] = 7.0  # the reset's (index 0) does not count as a broken step
    first = np.zeros(k + 1, bool)
    first[0] = True
    st = {"t": t, "theta": 0.01 * t, "formation_error": err, "min_pair": np.full(k + 1, 2.0),
          "min_clear": np.full(k + 1, np.inf), "max_edge": max_edge, "saturation": np.zeros(k + 1),
          "effort": np.ones(k + 1), "diverged": np.zeros(k + 1, bool), "first": first}
    return st, err


def _rms_loop(err, lo, hi):
    """RMS over finite entries of the steps with index lo < i <= hi (nominal times i * DT)."""
    s, c = 0.0, 0
    for i in range(err.shape[0]):
        if lo < i <= hi:
            for e in err[i]:
                if math.isfinite(e):
                    s += e * e
                    c += 1
    return (math.sqrt(s / c) if c else math.nan), c


def test_window_constants():
    assert TRANSIENT == 20.0 and STATIC_PHASE == 210.0


@pytest.mark.parametrize("lost_from, offset", [(None, 0.0), (150.0, 0.0), (215.0, 0.0), (None, 1e-8), (150.0, -1e-8)])
def test_formation_rms_by_phase_matches_loops(lost_from, offset):
    st, err = _episode(250.0, lost_from=lost_from, offset=offset)
    assert abs(st["t"][200] - 20.0) < 2e-8 and abs(st["t"][2100] - 210.0) < 2e-8  # the edges sit on steps 200, 2100
    m = episode_metrics(st, _scenario(), DT, terminated=False)
    i_tr, i_st, i_end = 200, 2100, len(st["t"]) - 1  # step 200 is t = 20 s, step 2100 is t = 210 s
    mid, _ = _rms_loop(err, i_tr, i_st)
    static, _ = _rms_loop(err, i_st, i_end)
    after, n_after = _rms_loop(err, i_tr, i_end)
    assert m["formation_rms_mid"] == pytest.approx(mid, rel=1e-12)
    assert m["formation_rms_static"] == pytest.approx(static, rel=1e-12)
    assert m["formation_rms"] == pytest.approx(after, rel=1e-12)
    assert m["formation_n"] == n_after
    # the planted edges: 20 s (50 m) is in no window, 210 s (30 m) in the middle one, 210.1 s (90 m) in the static one
    assert m["formation_rms_mid"] < 30.0 and m["formation_rms_static"] < 90.0
    wrong_mid, _ = _rms_loop(err, i_tr - 1, i_st)  # 20 s included
    assert abs(wrong_mid - mid) > 1e-3
    # pooled identity: the mean square of the whole post-transient window from the two phases
    _, n_mid = _rms_loop(err, i_tr, i_st)
    pooled = math.sqrt((n_mid * m["formation_rms_mid"] ** 2 + (n_after - n_mid) * m["formation_rms_static"] ** 2) / n_after)
    assert pooled == pytest.approx(m["formation_rms"], rel=1e-12)


def test_lost_vessel_excluded_and_counted():
    st, err = _episode(250.0, lost_from=100.0)
    m = episode_metrics(st, _scenario(), DT, terminated=False)
    n_steps_after = len(st["t"]) - 1 - 200
    # vessels 0, 1 on every step after 20 s, vessel 2 on steps 201..999 only
    assert m["formation_n"] == 2 * n_steps_after + (999 - 200)
    kept = np.concatenate([err[201:, :2].ravel(), err[201:1000, 2]])  # the samples that count
    assert m["formation_rms"] == pytest.approx(float(np.sqrt(np.mean(kept ** 2))), rel=1e-12)
    assert m["formation_rms_static"] == pytest.approx(float(np.sqrt(np.mean(err[2101:, :2] ** 2))), rel=1e-12)


def test_short_episode_has_no_static_window():
    st, _ = _episode(100.0)  # the random case's duration
    m = episode_metrics(st, _scenario(), DT, terminated=False)
    assert math.isnan(m["formation_rms_static"])
    assert m["formation_rms_mid"] == pytest.approx(m["formation_rms"], rel=1e-12)
    st, _ = _episode(15.0)  # ends before the transient: nothing after it
    m = episode_metrics(st, _scenario(), DT, terminated=True)
    assert m["formation_n"] == 0 and math.isnan(m["formation_rms_mid"]) and math.isnan(m["formation_rms_static"])
    assert math.isnan(m["formation_rms"])


def test_window_all_lost_is_nan():
    st, _ = _episode(250.0)
    st["formation_error"][2101:] = np.nan  # every vessel lost in the static phase
    m = episode_metrics(st, _scenario(), DT, terminated=False)
    assert math.isnan(m["formation_rms_static"])
    assert math.isfinite(m["formation_rms_mid"])


def test_broken_edge_steps():
    st, _ = _episode(30.0)
    m = episode_metrics(st, _scenario(), DT, terminated=False)
    assert m["broken_edge_steps"] == 3  # steps 5, 17, 18; the reset (index 0) is not a step
    assert "edge" in m["failure"].split("+")
    assert episode_metrics(st, _scenario(R_bar_m=8.0), DT, terminated=False)["broken_edge_steps"] == 0
    assert episode_metrics(st, _scenario(edges=()), DT, terminated=False)["broken_edge_steps"] == 0
