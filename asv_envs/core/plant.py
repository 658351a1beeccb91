"""The plant and sensor stages of the sampled-data loop: RK4 of every vessel, then a pose measurement."""

from __future__ import annotations

from numba import njit

from .disturbances import sinusoid_force
from .dynamics import rk4_vessel
from .state import DIST_SINUSOID, DIST_WAVES
from .waves import wave_force_at

DIVERGENCE_SPEED = 100.0  # [m/s] or [rad/s]: a state beyond this is numerically diverged
DIVERGENCE_POSITION = 1e6  # [m]


@njit(cache=True, inline="always")
def plant_step(b, st, task, net, t, dt):
    """One RK4 step of every vessel of fleet b with tau and w held over dt [s]; True if it diverged.

    The plant receives st.tau_plant[b] (the applied force through any actuator fault).
    w = the scenario's time-varying disturbance at t (the same for every vessel), plus
    a current step (faults) when `net` is given, plus each vessel's slowly varying force
    st.bias[b, i]; the plant uses the true (possibly mismatched) parameters task.plant[b, i].
    A fleet with the waves kind adds each vessel's wave force (`asv_envs.core.waves`: first-order
    Froude-Krylov plus slowly varying drift of the sea task.waves[b]) at its true pose and time t,
    held over dt like the other forces (the waves' ~1 Hz against a 200 Hz control step).
    """
    if net is None:
        w0, w1, w2 = plant_force(t, task.dist_kind[b], task.dist_scale[b], None)
    else:
        w0, w1, w2 = plant_force(t, task.dist_kind[b], task.dist_scale[b], net.faults.current[b])
    if task.dist_kind[b] == DIST_WAVES:
        return rk4_fleet_waves(st.eta[b], st.nu[b], st.tau_plant[b], st.bias[b], task.plant[b], w0, w1, w2, dt,
                               task.waves[b], t)
    return rk4_fleet(st.eta[b], st.nu[b], st.tau_plant[b], st.bias[b], task.plant[b], w0, w1, w2, dt)


@njit(cache=True)
def plant_force(t, dist_kind, dist_scale, current):
    """w at t [N, N, N m], the same for every vessel: the scenario's disturbance plus a current step (or None)."""
    w0, w1, w2 = 0.0, 0.0, 0.0
    if dist_kind == DIST_SINUSOID:
        w0, w1, w2 = sinusoid_force(t, dist_scale)
    if current is not None:
        w0, w1, w2 = w0 + current[0], w1 + current[1], w2 + current[2]
    return w0, w1, w2


@njit(cache=True)
def rk4_fleet(eta, nu, tau, bias, plant, w0, w1, w2, dt):
    """RK4 of every vessel of one fleet with tau + w + bias held; True if a state diverged.

    (The worker of `plant_step`, on plain arrays: numba compiles a call with a few arrays
    much better than an inlined stage over the whole bundles.)
    """
    bad = False
    for i in range(eta.shape[0]):
        rk4_vessel(eta[i], nu[i], tau[i, 0] + w0 + bias[i, 0], tau[i, 1] + w1 + bias[i, 1],
                   tau[i, 2] + w2 + bias[i, 2], dt, plant[i])
        for d in range(3):
            if not (abs(nu[i, d]) < DIVERGENCE_SPEED and abs(eta[i, d]) < DIVERGENCE_POSITION):
                bad = True
    return bad


@njit(cache=True)
def rk4_fleet_waves(eta, nu, tau, bias, plant, w0, w1, w2, dt, wp, t):
    """`rk4_fleet` plus each vessel's wave force at its pose at the start of the step, held over dt.

    wp: (W,) the fleet's `Waves.vector`; t: time at the start of the step [s]. The wave force
    (X, Y, N) [N, N, N m] is in the body frame of eta[i] (`waves.wave_force_at`), like tau.
    """
    bad = False
    for i in range(eta.shape[0]):
        fx, fy, fn = wave_force_at(wp, t, eta[i, 0], eta[i, 1], eta[i, 2])
        rk4_vessel(eta[i], nu[i], tau[i, 0] + w0 + bias[i, 0] + fx, tau[i, 1] + w1 + bias[i, 1] + fy,
                   tau[i, 2] + w2 + bias[i, 2] + fn, dt, plant[i])
        for d in range(3):
            if not (abs(nu[i, d]) < DIVERGENCE_SPEED and abs(eta[i, d]) < DIVERGENCE_POSITION):
                bad = True
    return bad


@njit(cache=True)
def fleet_wave_forces(wp, t, eta, out):
    """out[i] = the wave force (X, Y, N) [N, N, N m] on vessel i at pose eta[i] (N, 3) and time t [s].

    The force `rk4_fleet_waves` applies over the step starting at t (ground truth for infos).
    """
    for i in range(eta.shape[0]):
        out[i, 0], out[i, 1], out[i, 2] = wave_force_at(wp, t, eta[i, 0], eta[i, 1], eta[i, 2])
    return out


@njit(cache=True, inline="always")
def measure(b, k, st, task, net, noise):
    """Pose measurement of fleet b after control step k: sample and hold every meas_every steps.

    noise is the pre-drawn (n_inner, B, N, 3) sensor noise, or an empty (0, B, N, 3) array.
    With faults (`net` given): a vessel in sensor dropout keeps its last measurement (a GNSS
    outage), an outlier adds its offset.
    """
    if net is None:
        st.meas_count[b] = measure_fleet(st.eta[b], st.eta_m[b], noise, k, b, st.meas_count[b], task.meas_every[b],
                                         None, None)
    else:
        st.meas_count[b] = measure_fleet(st.eta[b], st.eta_m[b], noise, k, b, st.meas_count[b], task.meas_every[b],
                                         net.faults.sensor_dropout[b], net.faults.outlier[b])


@njit(cache=True)
def measure_fleet(eta, eta_m, noise, k, b, count, every, dropout, outlier):
    """The worker of `measure` on fleet b's arrays; dropout (N,), outlier (N, 3) (faults) or None.

    Returns the new count of control steps since the last measurement.
    """
    count += 1
    if count < every:
        return count
    has_noise = noise.shape[0] > 0
    for i in range(eta.shape[0]):
        if dropout is not None:
            if dropout[i]:
                continue
        for d in range(3):
            eta_m[i, d] = eta[i, d] + (noise[k, b, i, d] if has_noise else 0.0)
        if outlier is not None:
            for d in range(3):
                eta_m[i, d] += outlier[i, d]
    return 0
