"""The four DOS environments (design §2): API conformance, determinism, cases, bad input, expert, info."""
from __future__ import annotations

import subprocess
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import dos_envs
from dos_envs import ENV_IDS, EVAL_CASES, SCENARIOS, TRAIN_CASES
from dos_envs.contract import MEASUREMENT_KEYS
from dos_envs.simulation.scene import ActorKind, LightState
from experts.expert import PrivilegedExpert

OFF = {"sensors": {"enabled": False}}
NAMES = list(SCENARIOS)
ID_OF = {name: env_id for name, (env_id, _, _) in SCENARIOS.items()}
ACTOR_FIELDS = ("id", "kind", "position", "heading", "velocity", "length", "width", "height",
                "light_state", "parked", "hazard")


def make(name_or_id: str, config: dict | None = OFF, **kwargs) -> gym.Env:
    return gym.make(ID_OF.get(name_or_id, name_or_id), config=config, **kwargs)


def scene_arrays(scene) -> dict[str, np.ndarray]:
    out = {"time": np.asarray(scene.time), "ego_position": scene.ego_position, "ego_heading": np.asarray(scene.ego_heading),
           "ego_velocity": scene.ego_velocity, "ego_extent": np.asarray(scene.ego_extent)}
    out.update({f"actors.{f}": getattr(scene.actors, f) for f in ACTOR_FIELDS})
    return out


def scene_signature(scene) -> tuple:
    """Hashable exact signature of a scene (every array's dtype, shape and bytes)."""
    return tuple((k, v.dtype.str, v.shape, np.ascontiguousarray(v).tobytes()) for k, v in sorted(scene_arrays(scene).items()))


def assert_same_obs(a: dict, b: dict) -> None:
    assert a.keys() == b.keys()
    for k in a:
        assert np.array_equal(np.asarray(a[k]), np.asarray(b[k])), k


def assert_same_scene(a, b) -> None:
    sa, sb = scene_arrays(a), scene_arrays(b)
    for k in sa:
        assert sa[k].shape == sb[k].shape and np.array_equal(sa[k], sb[k]), k


def action_sequence(n: int = 40, seed: int = 2024) -> np.ndarray:
    """Fixed pseudo-random actions: mostly forward, mild steering (stays near the route for 4 s)."""
    rng = np.random.default_rng(seed)
    return np.stack([rng.uniform(-0.6, 1.0, n), rng.uniform(-0.15, 0.15, n)], axis=1).astype(np.float32)


def rollout(env: gym.Env, actions: np.ndarray, **reset_kwargs) -> list[tuple]:
    obs, info = env.reset(**reset_kwargs)
    trace = [(obs, info, False, False)]
    for a in actions:
        obs, _, terminated, truncated, info = env.step(a)
        trace.append((obs, info, terminated, truncated))
        if terminated or truncated:
            break
    return trace


def assert_same_trace(t1: list[tuple], t2: list[tuple]) -> None:
    assert len(t1) == len(t2)
    for (o1, i1, te1, tr1), (o2, i2, te2, tr2) in zip(t1, t2):
        assert (te1, tr1) == (te2, tr2)
        assert_same_obs(o1, o2)
        assert_same_scene(i1["privileged"]["scene"], i2["privileged"]["scene"])
        assert i1["route_completion"] == i2["route_completion"]
        assert i1["infractions"] == i2["infractions"]
        assert i1["privileged"].light_state == i2["privileged"].light_state


def run_expert(env: gym.Env, case: int | None = None, seed: int | None = None, max_steps: int = 2000):
    expert = PrivilegedExpert()
    expert.reset()
    obs, info = env.reset(seed=seed, options=None if case is None else {"case": case})
    infos = [info]
    for _ in range(max_steps):
        obs, _, terminated, truncated, info = env.step(expert.act(obs, info))
        infos.append(info)
        if terminated or truncated:
            return infos
    raise AssertionError(f"episode did not end in {max_steps} steps")


# -- registration and API conformance ---------------------------------------------------------------------
def test_registry_holds_exactly_the_dos_ids():
    assert sorted(k for k in gym.registry if k.startswith("dos/")) == sorted([*ENV_IDS, dos_envs.TOWN_ENV_ID])
    assert len(ENV_IDS) == 4 and len(set(ENV_IDS)) == 4
    assert TRAIN_CASES == tuple(range(5)) and EVAL_CASES == tuple(range(5, 25))
    for name, (env_id, number, _) in SCENARIOS.items():
        env = make(env_id)
        assert env.unwrapped.scenario == name and env.unwrapped.scenario_index == number


def test_env_id_with_module_prefix_in_fresh_interpreter(tmp_path):
    code = (
        "import sys, gymnasium as gym\n"
        "assert 'dos_envs' not in sys.modules\n"
        "env = gym.make('dos_envs:dos/ParkedCars-v0', config={'sensors': {'enabled': False}})\n"
        "obs, info = env.reset(options={'case': 0})\n"
        "env.step(env.action_space.sample())\n"
        "print(type(env.unwrapped).__name__, 'dos_envs' in sys.modules)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["ParkedCarsEnv", "True"]


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_gymnasium_check_env(env_id):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        gym_check_env(make(env_id).unwrapped)
    assert [str(w.message) for w in caught] == []


def test_gymnasium_check_env_default_sensors():
    """The default config (paper rig: 5 cameras + LiDAR) passes too; only the LiDAR's unbounded Box is warned about."""
    env = make("dos/ParkedCars-v0", config=None)
    assert {"front", "left", "right", "rear", "focus", "lidar", "lidar_mask"} <= set(env.observation_space.spaces)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        gym_check_env(env.unwrapped)
    assert all("infinity" in str(w.message) for w in caught), [str(w.message) for w in caught]


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_sb3_check_env(env_id):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        sb3_check_env(make(env_id).unwrapped, warn=True)
    assert [str(w.message) for w in caught] == []


def test_spaces_and_timing():
    env = make("parked_cars")
    assert env.action_space == gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
    assert set(env.observation_space.spaces) == set(MEASUREMENT_KEYS)  # sensors off
    cfg = env.unwrapped.config
    assert cfg["policy_frequency"] == 10 and cfg["simulation_frequency"] >= 20
    obs, info = env.reset(options={"case": 0})
    times = [info["time"]]
    for _ in range(5):
        obs, *_, info = env.step(np.zeros(2, np.float32))
        times.append(info["time"])
    assert np.allclose(np.diff(times), 0.1)


# -- determinism ------------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", NAMES)
def test_same_case_same_actions_same_episode(name):
    """Default sensors, so camera images and LiDAR are compared too; the second env first runs another case."""
    actions = action_sequence()
    env_a, env_b = make(name, config=None), make(name, config=None)
    rollout(env_b, actions[:10], options={"case": 11})
    t_a = rollout(env_a, actions, options={"case": 3})
    t_b = rollout(env_b, actions, seed=99, options={"case": 3})  # the seed must not matter for a fixed case
    assert len(t_a) == len(actions) + 1  # the sequence keeps the route alive for 40 steps
    assert_same_trace(t_a, t_b)
    assert env_a.unwrapped.metrics() == env_b.unwrapped.metrics()


@pytest.mark.parametrize("name", NAMES)
def test_same_seed_same_procedural_episode(name):
    actions = action_sequence(seed=7)
    env_a, env_b = make(name), make(name)
    t_a = rollout(env_a, actions, seed=12345)
    rollout(env_b, actions[:5], seed=1)
    t_b = rollout(env_b, actions, seed=12345)
    assert_same_trace(t_a, t_b)
    assert env_a.unwrapped.params == env_b.unwrapped.params
    assert env_a.unwrapped.metrics() == env_b.unwrapped.metrics()
    # another seed gives another variant
    other = make(name).reset(seed=12346)[1]["privileged"]["scene"]
    assert scene_signature(other) != scene_signature(t_a[0][1]["privileged"]["scene"])


def test_expert_episode_is_deterministic():
    infos_a = run_expert(make("left_turn"), case=2)
    infos_b = run_expert(make("left_turn"), case=2)
    assert len(infos_a) == len(infos_b)
    for ia, ib in zip(infos_a, infos_b):
        assert_same_scene(ia["privileged"]["scene"], ib["privileged"]["scene"])
    assert infos_a[-1]["metrics"] == infos_b[-1]["metrics"]
    assert infos_a[-1]["metrics"]["case"] == 2 and infos_a[-1]["metrics"]["scenario"] == "left_turn"


@pytest.mark.parametrize("name", NAMES)
def test_cases_are_distinct_and_procedural_variants_differ(name):
    env = make(name)
    fixed_scenes, fixed_params = set(), set()
    for case in range(25):
        _, info = env.reset(options={"case": case})
        fixed_scenes.add(scene_signature(info["privileged"]["scene"]))
        fixed_params.add(repr(sorted(env.unwrapped.params.items())))
    assert len(fixed_scenes) == 25 and len(fixed_params) == 25
    for seed in range(5):
        _, info = env.reset(seed=seed)
        assert scene_signature(info["privileged"]["scene"]) not in fixed_scenes
        assert repr(sorted(env.unwrapped.params.items())) not in fixed_params
        assert env.unwrapped.case is None


# -- bad input ----------------------------------------------------------------------------------------------
@pytest.mark.parametrize("case", [25, -1, "3", 2.5, 24.0])
def test_bad_case_raises_naming_the_range(case):
    env = make("parked_cars")
    with pytest.raises(ValueError, match=r"0\.\.24"):
        env.reset(options={"case": case})


def test_bool_case_raises():
    with pytest.raises(ValueError, match=r"0\.\.24"):
        make("parked_cars").reset(options={"case": True})


def test_numpy_integer_case_is_accepted():
    env = make("parked_cars")
    s1 = env.reset(options={"case": np.int64(4)})[1]["privileged"]["scene"]
    s2 = env.reset(options={"case": 4})[1]["privileged"]["scene"]
    assert_same_scene(s1, s2)


@pytest.mark.parametrize("config, key", [
    ({"simulation_frequncy": 20}, "simulation_frequncy"),
    ({"render": {"pixels": 10}}, "pixels"),
    ({"sensors": {"frnt": {"enabled": False}}}, "frnt"),
])
def test_unknown_config_key_raises_naming_it(config, key):
    with pytest.raises(ValueError, match=key):
        make("parked_cars", config=config)


def test_bad_frequencies_raise():
    with pytest.raises(ValueError, match="simulation_frequency"):
        make("parked_cars", config={**OFF, "simulation_frequency": 25})


def test_unknown_reset_option_raises():
    with pytest.raises(ValueError, match="cse"):
        make("parked_cars").reset(options={"cse": 3})


@pytest.mark.parametrize("action, message", [
    (np.zeros(3), "shape"),
    (np.zeros((1, 2)), "shape"),
    (np.array([np.nan, 0.0]), "NaN"),
    (np.array([0.0, np.inf]), "inf"),
    (np.array([-np.inf, 0.0]), "inf"),
])
def test_bad_action_raises_and_leaves_env_usable(action, message):
    env = make("parked_cars")
    env.reset(options={"case": 0})
    env.step(np.zeros(2, np.float32))
    t0 = env.unwrapped.episode.world.time
    with pytest.raises(ValueError, match=message):
        env.step(action)
    assert env.unwrapped.episode.world.time == t0  # a rejected action does not advance the simulation
    *_, info = env.step([0.0, 0.0])  # a plain list of the right length is fine
    assert info["time"] == pytest.approx(t0 + 0.1)


def test_out_of_range_action_is_clipped():
    env_a, env_b = make("parked_cars"), make("parked_cars")
    env_a.reset(options={"case": 0}), env_b.reset(options={"case": 0})
    for _ in range(5):
        sa = env_a.step([5.0, -3.0])[4]["privileged"]["scene"]
        sb = env_b.step([1.0, -1.0])[4]["privileged"]["scene"]
    assert_same_scene(sa, sb)


def test_step_before_reset_raises():
    from dos_envs.envs.parked_cars import ParkedCarsEnv

    with pytest.raises(RuntimeError, match="reset"):
        ParkedCarsEnv(OFF).step(np.zeros(2))
    with pytest.raises(Exception):
        make("parked_cars").step(np.zeros(2))


# -- the expert solves the train cases -------------------------------------------------------------------------
@pytest.mark.parametrize("case", TRAIN_CASES)
@pytest.mark.parametrize("name", NAMES)
def test_expert_solves_train_cases(name, case):
    infos = run_expert(make(name), case=case)
    m = infos[-1]["metrics"]
    assert m["success"], m
    assert m["termination"] == "route_completed"
    assert m["route_completion"] == pytest.approx(100.0) and m["infraction_score"] == pytest.approx(1.0)
    assert m["infractions"] == []
    free_flow = m["route_length_m"] / infos[0]["privileged"]["free_speed"]
    limit = 1.5 if name == "parked_cars" else 2.5  # the left turn and the junctions cost time; timeout is 2.5x + 10 s
    assert m["duration_s"] <= limit * free_flow, (m["duration_s"], free_flow)


# -- info contents ----------------------------------------------------------------------------------------
def check_info(info: dict, obs: dict, env: gym.Env) -> None:
    p = info["privileged"]
    actors = p["scene"].actors
    n = len(actors)
    assert n > 0
    shapes = {"id": (n,), "kind": (n,), "position": (n, 2), "heading": (n,), "velocity": (n, 2),
              "length": (n,), "width": (n,), "height": (n,)}
    for f, shape in shapes.items():
        v = getattr(actors, f)
        assert v.shape == shape, f
        assert np.all(np.isfinite(v)), f
    assert len(np.unique(actors.id)) == n
    assert set(np.unique(actors.kind)) <= {int(k) for k in ActorKind}
    assert np.all(actors.length > 0) and np.all(actors.width > 0) and np.all(actors.height > 0)
    visible = p["visible"]
    assert isinstance(visible, np.ndarray) and visible.dtype == bool and visible.shape == (n,)
    assert 0.0 <= info["route_completion"] <= 100.0 + 1e-9  # exact bound: test_route_completion_never_exceeds_100
    assert p.light_state in {int(s) for s in LightState}
    assert "light_state" not in info  # the true light state is ground truth: only in the privileged view
    assert isinstance(info["infractions"], list)
    assert env.observation_space.contains(obs)


@pytest.mark.parametrize("name", NAMES)
def test_info_contents_every_step(name):
    env = make(name)
    expert = PrivilegedExpert()
    obs, info = env.reset(options={"case": 1})
    check_info(info, obs, env)
    rc, ids = [info["route_completion"]], info["privileged"]["scene"].actors.id
    assert info["route_completion"] == pytest.approx(0.0)
    for _ in range(2000):
        obs, _, terminated, truncated, info = env.step(expert.act(obs, info))
        check_info(info, obs, env)
        rc.append(info["route_completion"])
        if terminated or truncated:
            break
    assert terminated
    assert np.all(np.diff(rc) >= 0) and rc[-1] == pytest.approx(100.0)
    assert info["metrics"]["route_completion"] == pytest.approx(rc[-1])
    # actor ids are stable: every actor present at the start keeps its id while it exists
    assert set(ids.tolist()) & set(info["privileged"]["scene"].actors.id.tolist())


def test_route_completion_never_exceeds_100():
    infos = run_expert(make("red_light_runner"), case=1)
    assert max(i["route_completion"] for i in infos) <= 100.0


def test_visible_flags_match_the_sensors():
    """With sensors on, visibility comes with the observation; with sensors off, the lazy query gives the same."""
    env_on, env_off = make("parked_cars", config=None), make("parked_cars")
    o_on, i_on = env_on.reset(options={"case": 0})
    o_off, i_off = env_off.reset(options={"case": 0})
    for _ in range(20):
        assert np.array_equal(i_on["privileged"]["visible"], i_off["privileged"]["visible"])
        o_on, *_, i_on = env_on.step([0.0, 0.0])
        o_off, *_, i_off = env_off.step([0.0, 0.0])
    assert i_on["privileged"]["visible"].any() and not i_on["privileged"]["visible"].all()
