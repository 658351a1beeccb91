"""Gymnasium and PettingZoo adapters (asv_envs.envs): API checkers, determinism, output feedback,
input validation, infos, rendering, the residual env against the reference policy, divergence."""

import copy
import math
import subprocess
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from pettingzoo.test import parallel_api_test
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import asv_envs
from asv_envs.control import ObserverBackstepping
from asv_envs.adapters.envs import ASVFormationEnv, ASVFormationParallelEnv, EpisodeEndedError

ENV_IDS = {False: "ASVFormation-v0", True: "ASVFormationResidual-v0"}
SCENARIOS = ["peng2020", "peng2020-saturated", "random"]
NOISY = dict(sensor_noise=(0.01, 0.005), disturbance="gauss_markov")


@pytest.fixture(autouse=True)
def _quiet_env_warnings():
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*render_mode='human' needs a display.*")
        warnings.filterwarnings("ignore", message=".*ignoring unknown reset option.*")
        warnings.filterwarnings("ignore", message=".*not in the possible render_modes.*")
        yield


def make(api, residual=False, **kwargs):
    if api == "gym":
        return gym.make(ENV_IDS[residual], **kwargs)
    return asv_envs.parallel_env(residual=residual, **kwargs)


def n_agents(env):
    return env.unwrapped.n_vessels


def random_action(api, env, rng, scale=1.0):
    n = n_agents(env)
    a = (scale * rng.uniform(-1, 1, (n, 3))).astype(np.float32)
    if api == "gym":
        return a.reshape(-1)
    return {f"asv_{i}": a[i] for i in range(n)}


def assert_same(x, y, path="root"):
    """Exact, recursive equality of nested dicts / arrays / scalars."""
    if isinstance(x, dict):
        assert isinstance(y, dict) and set(x) == set(y), path
        for k in x:
            assert_same(x[k], y[k], f"{path}.{k}")
    elif isinstance(x, (list, tuple)):
        assert isinstance(y, (list, tuple)) and len(x) == len(y), path
        for k, (a, b) in enumerate(zip(x, y)):
            assert_same(a, b, f"{path}[{k}]")
    elif isinstance(x, np.ndarray):
        np.testing.assert_array_equal(x, np.asarray(y), err_msg=path)
    else:
        assert x == y or (isinstance(x, float) and math.isnan(x) and math.isnan(y)), path


def sim_state(env):
    """Everything that defines an env's future: the simulator arrays, the episode flag, the RNG."""
    u = env.unwrapped
    out = u.sim.arrays()
    out["_ended"] = u._ended
    out["rng"] = copy.deepcopy((u._rng() if hasattr(u, "_rng") else u.np_random).bit_generator.state)
    out["agents"] = list(getattr(u, "agents", []))
    out["scenario"] = id(u.scenario)
    return out


def step(api, env, action):
    """Uniform (obs, reward, done, info) over both APIs."""
    if api == "gym":
        obs, r, term, trunc, info = env.step(action)
        return obs, r, term or trunc, info
    obs, r, term, trunc, info = env.step(action)
    return obs, r, any(term.values()) or any(trunc.values()), info


# ----------------------------------------------------------------------------- API checkers

# every env (Gymnasium id or PettingZoo residual flag) x its main scenario kwarg
CHECK_CASES = [(api, residual, sc) for api in ("gym", "pettingzoo") for residual in (False, True) for sc in SCENARIOS]


@pytest.mark.parametrize("api, residual, scenario", CHECK_CASES,
                         ids=[f"{a}-{'residual' if r else 'pure'}-{s}" for a, r, s in CHECK_CASES])
def test_api_checkers(api, residual, scenario):
    if api == "gym":
        gym_check_env(make("gym", residual, scenario=scenario).unwrapped)
        sb3_check_env(make("gym", residual, scenario=scenario).unwrapped, warn=True)
    else:
        parallel_api_test(make("pettingzoo", residual, scenario=scenario), num_cycles=1000)


@pytest.mark.parametrize("env_id", list(ENV_IDS.values()))
def test_gym_make_by_module_path_in_a_fresh_interpreter(env_id):
    code = (
        "import sys, gymnasium as gym\n"
        "assert 'asv_envs' not in sys.modules\n"
        f"env = gym.make('asv_envs:{env_id}')\n"
        "obs, info = env.reset(seed=0)\n"
        "obs, r, term, trunc, info = env.step(env.action_space.sample())\n"
        "print(obs.shape, info['eta'].shape)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert "(5, 3)" in out.stdout


# ----------------------------------------------------------------------------- determinism

def rollout(api, residual, scenario, seed, n_steps=200):
    env = make(api, residual, scenario=scenario, **NOISY)
    act_rng = np.random.default_rng(99)  # the same action sequence for every rollout
    obs, info = env.reset(seed=seed)
    trace = [(obs, info)]
    for _ in range(n_steps):
        obs, r, done, info = step(api, env, random_action(api, env, act_rng, scale=0.5))
        trace.append((obs, r, info))
        if done:
            trace.append(env.reset())  # continues the seeded stream
    return trace


@pytest.mark.parametrize("api, residual, scenario", CHECK_CASES,
                         ids=[f"{a}-{'residual' if r else 'pure'}-{s}" for a, r, s in CHECK_CASES])
def test_seeded_rollouts_are_reproducible(api, residual, scenario):
    a = rollout(api, residual, scenario, seed=7)
    b = rollout(api, residual, scenario, seed=7)
    c = rollout(api, residual, scenario, seed=8)
    assert len(a) >= 201
    assert_same(a, b)
    with pytest.raises(AssertionError):
        assert_same(a, c)
    # the noise really enters: measured and true poses differ
    last_info = a[-1][-1]
    info0 = last_info if api == "gym" else last_info["asv_0"]
    assert np.abs(np.asarray(info0["eta_meas"]) - np.asarray(info0["eta"])).max() > 1e-4


# ----------------------------------------------------------------------------- output feedback

@pytest.mark.parametrize("api", ["gym", "pettingzoo"])
@pytest.mark.parametrize("residual", [False, True], ids=["pure", "residual"])
def test_reset_observation_does_not_depend_on_initial_velocities(api, residual):
    env = make(api, residual)
    obs0, info0 = env.reset(seed=3)
    nu = np.random.default_rng(0).uniform(-0.5, 0.5, (5, 3))
    obs1, info1 = env.reset(seed=3, options={"nu": nu})
    np.testing.assert_array_equal(env.unwrapped.sim.state.nu[0], nu)  # the option took effect
    assert_same(obs0, obs1)


@pytest.mark.parametrize("residual", [False, True], ids=["pure", "residual"])
def test_observation_function_reads_no_velocity_or_disturbance(residual):
    """Recompute the observation after overwriting true velocities and disturbance states."""
    env = make("gym", residual, **NOISY)
    env.reset(seed=1)
    rng = np.random.default_rng(2)
    for _ in range(10):
        obs, *_ = env.step(random_action("gym", env, rng, 0.3))
    sim = env.unwrapped.sim
    before = sim.obs.copy()
    sim.state.nu[:] = rng.uniform(-2, 2, sim.state.nu.shape)
    sim.state.bias[:] = rng.uniform(-2, 2, sim.state.bias.shape)
    sim._observe()
    np.testing.assert_array_equal(sim.obs, before)
    np.testing.assert_array_equal(obs, before[0].reshape(-1).astype(np.float32))


# ----------------------------------------------------------------------------- bad input


def _ready(api, residual, scenario="peng2020", steps=3, **kw):
    env = make(api, residual, scenario=scenario, **kw)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    for _ in range(steps):
        step(api, env, random_action(api, env, rng, 0.3))
    return env


def _gym_bad_actions(n):
    """name -> (action, message the ValueError must carry)."""
    good = np.zeros(3 * n, np.float32)
    nan, inf, ninf = good.copy(), good.copy(), good.copy()
    nan[4], inf[0], ninf[-1] = np.nan, np.inf, -np.inf
    return {"nan": (nan, "NaN or infinite"), "inf": (inf, "NaN or infinite"), "-inf": (ninf, "NaN or infinite"),
            "too-long": (np.zeros(3 * n + 1), "shape"), "n-by-2": (np.zeros((n, 2)), "shape"),
            "batched": (np.zeros((1, n, 3)), "shape"), "scalar": (np.float32(0.0), "shape")}


def _pz_bad_actions(n):
    good = {f"asv_{i}": np.zeros(3, np.float32) for i in range(n)}
    return {
        "nan": ({**good, "asv_1": np.array([0.0, np.nan, 0.0], np.float32)}, "NaN or infinite"),
        "inf": ({**good, "asv_2": np.array([np.inf, 0.0, 0.0], np.float32)}, "NaN or infinite"),
        "wrong-shape": ({**good, "asv_0": np.zeros(2, np.float32)}, r"asv_0 .*shape \(3,\)"),
        "unknown-agent": ({**good, "asv_9": np.zeros(3, np.float32)}, "unknown agent.*asv_9"),
        "missing-agent": ({k: v for k, v in good.items() if k != "asv_3"}, "missing.*asv_3"),
        "not-a-dict": (np.zeros((n, 3), np.float32), "dict"),
    }


BAD_ACTION_CASES = ([("gym", k) for k in _gym_bad_actions(5)] + [("pettingzoo", k) for k in _pz_bad_actions(5)])


@pytest.mark.parametrize("api, case", BAD_ACTION_CASES, ids=[f"{a}-{c}" for a, c in BAD_ACTION_CASES])
@pytest.mark.parametrize("residual", [False, True], ids=["pure", "residual"])
def test_bad_actions_raise_and_leave_the_state_unchanged(api, case, residual):
    env = _ready(api, residual)
    action, message = (_gym_bad_actions if api == "gym" else _pz_bad_actions)(5)[case]
    before = sim_state(env)
    with pytest.raises(ValueError, match=message):
        env.unwrapped.step(action)  # the env's own checks, not a wrapper's
    assert_same(sim_state(env), before)
    step(api, env, random_action(api, env, np.random.default_rng(0)))  # still usable


@pytest.mark.parametrize("api", ["gym", "pettingzoo"])
def test_stepping_after_the_episode_ended_raises(api):
    env = make(api, scenario_overrides={"duration": 0.2})
    with pytest.raises(EpisodeEndedError):  # never reset
        env.unwrapped.step(random_action(api, env, np.random.default_rng(0)))
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    _, _, done1, _ = step(api, env, random_action(api, env, rng))
    _, _, done2, info = step(api, env, random_action(api, env, rng))
    assert not done1 and done2
    before = sim_state(env)
    with pytest.raises(EpisodeEndedError) as err:
        env.unwrapped.step(random_action(api, env, rng))
    assert isinstance(err.value, ValueError) and "reset" in str(err.value)
    assert_same(sim_state(env), before)
    env.reset()
    step(api, env, random_action(api, env, rng))  # usable again after reset


@pytest.mark.parametrize("api", ["gym", "pettingzoo"])
@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(scenario="peng2021"), "unknown scenario"),
        (dict(scenario=3), "scenario"),
        (dict(scenario="peng2020", n_vessels=4), "n_vessels"),
        (dict(actuator_limits=(2.0, 2.0)), "actuator_limits"),
        (dict(actuator_limits=(2.0, 0.0, 1.5)), "actuator_limits"),
        (dict(actuator_limits=(-2.0, 2.0, 1.5)), "actuator_limits"),
        (dict(actuator_limits=(math.nan, 2.0, 1.5)), "actuator_limits"),
        (dict(actuator_limits=(math.inf, 2.0, 1.5)), "actuator_limits"),
        (dict(actuator_limits="huge"), "actuator_limits"),
        (dict(actuator_limits=("a", "b", "c")), "actuator_limits"),
        (dict(dt=0.0123), "multiple of control_dt"),
        (dict(dt=0.001), "multiple of control_dt"),
        (dict(dt=0.1, control_dt=0.03), "multiple of control_dt"),
        (dict(dt=0.0), "dt"),
        (dict(dt=math.nan), "dt"),
        (dict(control_dt=-0.005), "control_dt"),
        (dict(render_mode="ascii"), "render_mode"),
        (dict(residual=True, residual_scale=(0.5, -0.5, 0.5)), "residual_scale must be three non-negative"),
        (dict(sensor_period=0.0123), "sensor period"),
        (dict(disturbance="tsunami"), "disturbance"),
        (dict(max_vessels=0), "max_vessels"),
        (dict(max_obstacles=-10), "max_obstacles"),
        (dict(max_obstacles=-1), "max_obstacles"),
    ],
    ids=lambda v: v if isinstance(v, str) else ",".join(f"{k}={w!r}" for k, w in v.items()),
)
def test_bad_constructor_arguments_raise(api, kwargs, message):
    with pytest.raises((ValueError, TypeError), match=message):
        make(api, **kwargs)


def test_pettingzoo_spaces_of_unknown_agents_raise():
    env = make("pettingzoo")
    assert env.observation_space("asv_4").shape == (env.unwrapped.obs_dim,)
    for fn in (env.observation_space, env.action_space):
        with pytest.raises(ValueError, match="unknown agent"):
            fn("asv_5")


def _overlapping_eta():
    eta = np.array([[2, 2.5, 0], [0, 0.5, 0], [5, 0, 0], [-1, 5, 0], [7, -2, 0]], dtype=float)
    eta[1, :2] = eta[0, :2] + [0.5, 0.0]
    return eta


def _far_eta():
    eta = _overlapping_eta()
    eta[1, :2] = [-20.0, -20.0]  # edge (0, 1) broken
    return eta


BAD_RESET_OPTIONS = {
    "eta-2dof": {"eta": np.zeros((5, 2))},
    "eta-4-vessels": {"eta": np.zeros((4, 3))},
    "eta-nan": {"eta": np.full((5, 3), np.nan)},
    "eta-overlapping": {"eta": _overlapping_eta()},
    "eta-edge-too-long": {"eta": _far_eta()},
    "nu-2dof": {"nu": np.zeros((5, 2))},
    "nu-inf": {"nu": np.full((5, 3), np.inf)},
    "scenario-not-a-scenario": {"scenario": "peng2020"},
}


@pytest.mark.parametrize("case", list(BAD_RESET_OPTIONS))
@pytest.mark.parametrize("api", ["gym", "pettingzoo"])
@pytest.mark.parametrize("scenario", ["peng2020", "random"])
def test_bad_reset_options_raise_and_leave_the_state_unchanged(case, api, scenario):
    env = _ready(api, False, scenario=scenario)
    before = sim_state(env)
    with pytest.raises(ValueError):
        env.reset(options=BAD_RESET_OPTIONS[case])
    after = sim_state(env)
    before.pop("rng"), after.pop("rng")  # see the next test
    assert_same(after, before)
    step(api, env, random_action(api, env, np.random.default_rng(0)))  # the episode goes on


@pytest.mark.parametrize("scenario", [
    "peng2020",
    "random",
])
def test_a_rejected_reset_consumes_no_randomness(scenario):
    env = _ready("gym", False, scenario=scenario)
    state = copy.deepcopy(env.unwrapped.np_random.bit_generator.state)
    with pytest.raises(ValueError):
        env.reset(options=BAD_RESET_OPTIONS["eta-overlapping"])
    assert env.unwrapped.np_random.bit_generator.state == state


@pytest.mark.parametrize("api", ["gym", "pettingzoo"])
@pytest.mark.parametrize("residual", [False, True], ids=["pure", "residual"])
def test_out_of_range_actions_are_clipped(api, residual):
    e1, e2 = make(api, residual), make(api, residual)
    e1.reset(seed=4)
    e2.reset(seed=4)
    rng = np.random.default_rng(5)
    for _ in range(20):
        big = random_action(api, e1, rng, scale=4.0)
        clipped = ({k: np.clip(v, -1, 1) for k, v in big.items()} if api == "pettingzoo" else np.clip(big, -1, 1))
        out1, out2 = step(api, e1, big), step(api, e2, clipped)
        assert_same(out1, out2)
    assert np.any(np.abs(np.asarray(list(big.values()) if api == "pettingzoo" else big)) > 1)


def test_gym_accepts_vessel_major_matrix_actions():
    e1, e2 = make("gym"), make("gym")
    e1.reset(seed=0)
    e2.reset(seed=0)
    a = np.random.default_rng(0).uniform(-1, 1, (5, 3)).astype(np.float32)
    assert_same(e1.step(a.reshape(-1)), e2.step(a))


# ----------------------------------------------------------------------------- infos


@pytest.mark.parametrize("api", ["gym", "pettingzoo"])
@pytest.mark.parametrize("scenario", ["peng2020", "peng2020-saturated"])
def test_infos_carry_ground_truth_with_documented_shapes(spec, api, scenario):
    env = make(api, scenario=scenario)
    dt = env.unwrapped.dt
    obs, info = env.reset(seed=0)
    rng = np.random.default_rng(1)
    for k in range(31):
        if k:
            action = random_action(api, env, rng, scale=1.3)
            obs, r, done, info = step(api, env, action)
        infos = {"fleet": info} if api == "gym" else info
        for who, inf in infos.items():
            assert isinstance(inf["t"], float) and isinstance(inf["theta"], float)
            assert inf["t"] == pytest.approx(k * dt, abs=1e-9)
            shape = (5, 3) if api == "gym" else (3,)
            for key in ("eta", "nu", "tau", "eta_meas", "eta_des"):
                assert np.asarray(inf[key]).shape == shape, key
                assert np.all(np.isfinite(inf[key]))
            # eta_des = eta_0(theta) + eta_id(t), typed from the spec
            ref = spec.eta_des(inf["t"], inf["theta"])
            row = ref if api == "gym" else ref[int(who.split("_")[1])]
            np.testing.assert_allclose(inf["eta_des"], row, rtol=0, atol=1e-12)
            if k:
                # pure mode: tau = clip(action, -1, 1) * CyberShip II limits (the env's default limits)
                a = (action.reshape(5, 3) if api == "gym" else action[who])
                expected = np.clip(a.astype(np.float64), -1, 1) * np.array(spec.limits)
                np.testing.assert_allclose(inf["tau"], expected, rtol=1e-12, atol=1e-12)
    if api == "gym":
        assert info["theta"] == env.unwrapped.sim.state.theta[0] != 0.0
        np.testing.assert_array_equal(info["eta"], env.unwrapped.sim.state.eta[0])
        np.testing.assert_array_equal(info["nu"], env.unwrapped.sim.state.nu[0])
    else:
        fleet = env.unwrapped.sim
        for i in range(5):
            np.testing.assert_array_equal(info[f"asv_{i}"]["eta"], fleet.state.eta[0, i])


def test_pettingzoo_infos_agree_with_gym_infos():
    g, p = make("gym"), make("pettingzoo")
    _, gi = g.reset(seed=0)
    _, pi_ = p.reset(seed=0)
    rng = np.random.default_rng(0)
    for _ in range(5):
        a = random_action("pettingzoo", p, rng)
        _, _, _, pi_ = step("pettingzoo", p, a)
        _, _, _, gi = step("gym", g, np.concatenate([a[f"asv_{i}"] for i in range(5)]))
    for i in range(5):
        for key in ("eta", "nu", "tau", "eta_meas", "eta_des"):
            np.testing.assert_array_equal(pi_[f"asv_{i}"][key], gi[key][i])
        assert pi_[f"asv_{i}"]["t"] == gi["t"] and pi_[f"asv_{i}"]["theta"] == gi["theta"]


def test_sensor_period_samples_and_holds_the_poses():
    """sensor_period = 0.05 s at control_dt = dt = 0.005 s: a new measurement every 10th step."""
    env = make("gym", dt=0.005, sensor_period=0.05)
    _, info = env.reset(seed=0)
    rng = np.random.default_rng(0)
    history = [info["eta"]]
    for k in range(1, 36):
        _, _, _, _, info = env.step(random_action("gym", env, rng))
        history.append(info["eta"])
        np.testing.assert_array_equal(info["eta_meas"], history[10 * (k // 10)], err_msg=f"step {k}")
    assert np.abs(history[35] - history[30]).max() > 0  # the true poses did move in between


# ----------------------------------------------------------------------------- rendering and metadata


@pytest.mark.parametrize("api", ["gym", "pettingzoo"])
def test_rgb_array_rendering(api):
    env = make(api, render_mode="rgb_array")
    env.reset(seed=0)
    step(api, env, random_action(api, env, np.random.default_rng(0)))
    frame = env.render()
    assert isinstance(frame, np.ndarray) and frame.dtype == np.uint8
    assert frame.ndim == 3 and frame.shape[2] == 3 and frame.shape[0] > 50 and frame.shape[1] > 50
    assert frame.std() > 1.0  # not a blank image
    env.close()


@pytest.mark.parametrize("cls", [ASVFormationEnv, ASVFormationParallelEnv])
def test_each_env_owns_its_metadata(cls):
    class_meta = copy.deepcopy(cls.metadata)
    a, b = cls(dt=0.1), cls(dt=0.5)
    assert a.metadata is not b.metadata and a.metadata is not cls.metadata
    assert a.metadata["render_modes"] is not b.metadata["render_modes"]
    assert a.metadata["render_fps"] == 10 and b.metadata["render_fps"] == 2
    a.metadata["name"] = "mutated"
    a.metadata["render_modes"].append("ascii")
    assert b.metadata.get("name") != "mutated" and "ascii" not in b.metadata["render_modes"]
    assert cls.metadata == class_meta
    assert "ascii" not in cls(dt=0.1).metadata["render_modes"]


# ----------------------------------------------------------------------------- residual env vs reference policy


@pytest.mark.parametrize("observer_pose", [False, True], ids=["measured", "observer-pose"])
@pytest.mark.parametrize("api", ["gym", "pettingzoo"])
def test_zero_residual_equals_the_reference_policy_on_the_pure_env(api, observer_pose):
    """At dt = control_dt = 0.005 both run the law once per step; they differ only by the float32
    round trip of tau through the normalised action. observer-pose: both laws read their observer's
    pose estimates (the pure env has no law of its own; the policy brings its ControlParams)."""
    from asv_envs.control import ControlParams
    cp = ControlParams(observer_pose=observer_pose)
    kw = dict(scenario="peng2020-saturated", dt=0.005, control_dt=0.005)
    pure, res = make(api, False, **kw), make(api, True, control_params=cp, **kw)
    obs_p, info_p = pure.reset(seed=0)
    obs_r, info_r = res.reset(seed=0)
    policy = ObserverBackstepping(pure.unwrapped, cp)
    zero = random_action(api, res, np.random.default_rng(0), scale=0.0)
    sat = 0
    for _ in range(400):
        obs_p, _, done_p, info_p = step(api, pure, policy(obs_p, info_p))
        obs_r, _, done_r, info_r = step(api, res, zero)
        assert not done_p and not done_r
        sat += np.any(np.abs(res.unwrapped.sim.state.tau[0]) >= np.array([2.0, 2.0, 1.5]))
    sp, sr = pure.unwrapped.sim, res.unwrapped.sim
    assert sat > 50  # the limits are active for much of the run
    np.testing.assert_allclose(sp.state.eta, sr.state.eta, rtol=0, atol=1e-7)
    np.testing.assert_allclose(sp.state.nu, sr.state.nu, rtol=0, atol=1e-7)
    # the virtual leader's path update (eq. 27) is the env's: the pure env's reads q of the measured poses
    np.testing.assert_allclose(sp.state.theta, sr.state.theta, rtol=0, atol=1e-4 if observer_pose else 1e-7)
    np.testing.assert_allclose(policy.cs, sr.state.ctrl[0], rtol=0, atol=1e-6)
    assert np.abs(sp.state.eta - sp.scenarios[0].initial_eta).max() > 0.1  # they did move


# ----------------------------------------------------------------------------- divergence


@pytest.mark.parametrize("api", ["gym", "pettingzoo"])
@pytest.mark.parametrize("residual", [False, True], ids=["pure", "residual"])
def test_diverging_state_terminates_with_finite_observations(api, residual):
    env = make(api, residual, actuator_limits=(1e6, 1e6, 1e6), action_scale=(1e6, 1e6, 1e6),
               **({"residual_scale": 1.0} if residual else {}))
    obs, _ = env.reset(seed=0)
    n = n_agents(env)
    full = (np.ones(3 * n, np.float32) if api == "gym" else {f"asv_{i}": np.ones(3, np.float32) for i in range(n)})
    for _ in range(50):
        obs, r, done, info = step(api, env, full)
        if done:
            break
    assert done
    inf = info if api == "gym" else info["asv_0"]
    assert inf["diverged"] is True
    if api == "gym":
        assert np.all(np.isfinite(obs)) and math.isfinite(r)
    else:
        assert all(np.all(np.isfinite(o)) for o in obs.values())
        assert all(math.isfinite(x) for x in r.values())
        assert env.agents == []
    sim = env.unwrapped.sim
    assert np.all(np.isfinite(sim.state.eta)) and np.all(np.isfinite(sim.state.nu)) and np.all(np.isfinite(sim.obs))
    with pytest.raises(EpisodeEndedError):
        env.unwrapped.step(full)


def test_diverging_episode_is_a_termination_not_a_truncation():
    env = make("gym", actuator_limits=(1e6, 1e6, 1e6), action_scale=(1e6, 1e6, 1e6))
    env.reset(seed=0)
    _, _, term, trunc, info = env.step(np.ones(15, np.float32))
    assert term is True and trunc is False and info["diverged"] is True
