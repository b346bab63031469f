"""The gymnasium and PettingZoo environments (scn_mujoco.envs) on the real MuJoCo scenes."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

gymnasium = pytest.importorskip("gymnasium")
pettingzoo = pytest.importorskip("pettingzoo")

import scn_mujoco.envs as envs  # noqa: E402  (after the skips: the [rl] extra is optional)
from scn_mujoco.envs import CrowdNavEnv, RewardConfig, parallel_env  # noqa: E402
from scn_mujoco.errors import ConfigError  # noqa: E402

README = Path(__file__).resolve().parents[1] / "README.md"


def _to_goal(obs: dict, max_speed: float = 1.2, dt: float = 0.2) -> np.ndarray:
    """The straight-to-goal action (units of max_speed) from an observation."""
    g = obs["goal"].astype(np.float64)
    d = float(np.hypot(*g))
    return (g / max(d, 1e-9) * min(1.0, d / dt / max_speed)).astype(np.float32)


def test_ids_are_registered() -> None:
    assert set(envs.ENV_IDS) <= set(gymnasium.registry)
    env = gymnasium.make("scn_mujoco/Hallway-v0", n_agents=2, max_steps=3)
    assert env.unwrapped.episode.world.arena.name == "hallway"
    env.close()


def test_check_env_passes() -> None:
    from gymnasium.utils.env_checker import check_env

    env = gymnasium.make("scn_mujoco/Atrium-v0", n_agents=3, crowd="sf,orca", max_steps=12,
                         render_mode="rgb_array", render_size=(64, 48))
    check_env(env.unwrapped, skip_render_check=False)
    env.reset(seed=0)
    env.step(env.action_space.sample())
    frame = env.render()
    assert frame.shape == (48, 64, 3) and frame.dtype == np.uint8
    assert frame.std() > 1.0  # a picture, not a blank
    env.close()


def test_first_observation_is_in_the_robots_frame() -> None:
    env = CrowdNavEnv(n_agents=3, max_steps=5)
    obs, info = env.reset(seed=3)
    sc = env.episode.scenario
    dist = float(np.hypot(*(sc.goals[0] - sc.starts[0])))
    np.testing.assert_allclose(obs["position"], [0.0, 0.0], atol=1e-5)
    np.testing.assert_allclose(obs["goal"], [0.0, dist], atol=1e-4)  # the goal is straight up
    np.testing.assert_allclose(obs["velocity"], [0.0, 0.0], atol=1e-6)
    np.testing.assert_array_equal(obs["others_mask"], [1, 1])
    # Distances are frame-independent: the others' relative positions keep their lengths.
    world = np.linalg.norm(sc.starts[1:] - sc.starts[0], axis=1)
    np.testing.assert_allclose(np.linalg.norm(obs["others_position"], axis=1), world, rtol=1e-5)
    assert obs in env.observation_space


def test_driving_to_the_goal_terminates_with_the_documented_reward() -> None:
    env = CrowdNavEnv(arena="hallway", n_agents=2, crowd="orca")
    obs, _ = env.reset(seed=0)
    start_dist = float(np.hypot(*obs["goal"]))
    total, progress = 0.0, 0.0
    for _ in range(200):
        obs, r, terminated, truncated, info = env.step(_to_goal(obs))
        terms = info["reward_terms"]
        assert r == pytest.approx(sum(terms.values()))
        total += r
        progress += terms["progress"]
        if terminated or truncated:
            break
    assert terminated and not truncated
    assert env.episode.arrived[0]
    assert terms["arrival"] == RewardConfig().arrival
    # Progress telescopes: start distance minus final distance.
    assert progress == pytest.approx(start_dist - info["distance"], abs=1e-6)
    assert info["distance"] <= env.episode.scenario.goal_radius


def test_a_policy_protocol_planner_drives_the_robot() -> None:
    # A planner written for scn-mujoco run (here: straight) steers agent 0 through the actions.
    from scn_mujoco.controllers.straight import StraightToGoal

    env = CrowdNavEnv(arena="hallway", n_agents=2, crowd="orca")
    env.reset(seed=0)
    planner = StraightToGoal()
    for _ in range(200):
        cmd = planner.act(env.scene(), np.array([0]))
        *_, terminated, truncated, info = env.step(env.action_for(cmd))
        if terminated or truncated:
            break
    assert terminated
    # action_for inverts the action -> velocity mapping.
    v = np.array([0.3, -0.5, 0.0])
    np.testing.assert_allclose(env.runner.command(0, env.action_for(
        type(cmd)(v)), env.max_speed).velocity, v, atol=1e-6)
    # an action beyond the box keeps its direction too
    np.testing.assert_allclose(env.runner.command(0, np.array([3.0, 1.0]), 1.2).velocity[:2],
                               env.runner.command(0, np.array([3.0, 1.0]) / np.hypot(3, 1),
                                                  1.2).velocity[:2],
                               atol=1e-12)
    # a faster command is scaled down whole, keeping its direction (not clipped per component)
    fast = np.array([3.0, 0.3, 0.0])
    got = env.runner.command(0, env.action_for(type(cmd)(fast)), env.max_speed).velocity
    np.testing.assert_allclose(got, fast / np.hypot(3.0, 0.3) * env.max_speed, atol=1e-6)
    # and refuses what `run` refuses: another agent count, another width, NaN
    for bad, word in ((np.ones((2, 3)), r"shape \(2, 3\) for 1 agent"),
                      (np.ones((1, 5)), r"shape \(1, 5\)"),
                      (np.array([np.nan, 0.0, 0.0]), "NaN")):
        with pytest.raises(ConfigError, match=f"action_for got a PlanarVelocity .*{word}"):
            env.action_for(type(cmd)(bad))


def test_time_limit_truncates() -> None:
    env = CrowdNavEnv(n_agents=2, max_steps=4)
    env.reset(seed=1)
    flags = [env.step(np.zeros(2, np.float32))[2:4] for _ in range(4)]
    assert flags[:3] == [(False, False)] * 3
    assert flags[3] == (False, True)
    with pytest.raises(ConfigError, match="reset"):
        env.step(np.zeros(2, np.float32))


def test_driving_into_the_wall_is_a_collision() -> None:
    # Sideways along F_0's x-axis from the start circle (3.5 m) reaches the 4 m wall in ~1.4 m.
    env = CrowdNavEnv(n_agents=2, max_steps=30, reward=RewardConfig(collision=-2.0))
    env.reset(seed=2)
    hits = []
    for _ in range(30):
        _, r, term, trunc, info = env.step(np.array([1.0, 0.0], np.float32))
        hits.append(info["reward_terms"]["collision"])
        if term or trunc:
            break
    assert -2.0 in hits
    assert hits[0] == 0.0
    contacts = env.episode.trajectory().contacts
    assert ((contacts[:, 1] == 0) & (contacts[:, 2] == -1)).any()  # agent 0 against a wall


def _rollout(env, seed: int, steps: int) -> list[dict]:
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(0)
    out = [obs]
    for _ in range(steps):
        obs, *_ = env.step(rng.uniform(-1, 1, 2).astype(np.float32))
        out.append(obs)
    return out


def test_same_seed_same_observations() -> None:
    a = _rollout(CrowdNavEnv(n_agents=3, crowd="sf,orca", max_steps=40), 7, 8)
    b = _rollout(CrowdNavEnv(n_agents=3, crowd="sf,orca", max_steps=40), 7, 8)
    c = _rollout(CrowdNavEnv(n_agents=3, crowd="sf,orca", max_steps=40), 8, 8)
    for x, y in zip(a, b, strict=True):
        for key in x:
            assert x[key].tobytes() == y[key].tobytes(), key
    assert not np.allclose(a[0]["others_position"], c[0]["others_position"])


ARM_ROBOT = """<mujoco model="armbot"><worldbody><body name="base" pos="0 0 0.15">
  <joint name="bx" type="slide" axis="1 0 0"/><joint name="by" type="slide" axis="0 1 0"/>
  <joint name="bz" type="hinge" axis="0 0 1"/>
  <geom name="chassis" type="cylinder" size="0.22 0.12" mass="25"/>
  <body name="link1" pos="0 0 0.15"><joint name="shoulder" type="hinge" axis="0 1 0" damping="1"/>
    <geom type="capsule" fromto="0 0 0 0 0 0.4" size="0.04" mass="2" contype="0" conaffinity="0"/>
    <body name="link2" pos="0 0 0.4"><joint name="elbow" type="hinge" axis="0 1 0" damping="1"/>
      <geom type="capsule" fromto="0 0 0 0.3 0 0" size="0.03" mass="1" contype="0"
            conaffinity="0"/></body></body></body></worldbody>
<actuator><motor joint="bx" ctrlrange="-2000 2000"/><motor joint="by" ctrlrange="-2000 2000"/>
  <motor joint="bz" ctrlrange="-200 200"/><position joint="shoulder" kp="200"/>
  <position joint="elbow" kp="100"/></actuator></mujoco>"""


def test_a_reset_episode_does_not_depend_on_the_episode_before(tmp_path: Path) -> None:
    """With an arm on the base, the heading's inertia depends on the arm's pose: the motor
    feedback read it from the state the last episode left (rewards differed in the 10th digit
    after reset(seed=123), and gymnasium's check_env failed)."""
    robot = tmp_path / "arm.xml"
    robot.write_text(ARM_ROBOT)
    env = CrowdNavEnv(robot=str(robot), n_agents=3, max_steps=30)
    results = []
    for before in (1, 2):
        env.reset(seed=before)
        for _ in range(10):
            env.step(np.array([-1.0, 1.0], dtype=np.float32))
        env.reset(seed=123)
        obs, reward, *_ = env.step(np.array([0.3, 0.8], dtype=np.float32))
        results.append((reward, obs["position"].tobytes(), obs["velocity"].tobytes()))
    assert results[0] == results[1]


def test_a_studys_scenario_replays_in_the_env_and_the_learner_is_named_so() -> None:
    """Studies and ``run --seed`` use 63-bit scenario seeds (the env took at most 2**31 - 1),
    and the agent the actions drive was recorded as ``straight``."""
    from scn_mujoco.episode import make_scenario

    seed = 8789938331783242616
    env = CrowdNavEnv(n_agents=3, max_steps=4)
    _, info = env.reset(options={"scenario_seed": seed})
    assert info["scenario_seed"] == seed
    expected = make_scenario(env.episode.config.replace(seed=seed))
    assert np.array_equal(env.episode.scenario.starts, expected.starts)
    env.step(np.zeros(2, np.float32))
    assert env.episode.trajectory().policies[0] == "learner"
    with pytest.raises(ConfigError, match=r"scenario_seed'\] must be an integer in \[0, 2\*\*63\)"):
        env.reset(options={"scenario_seed": 2**63})


def test_reset_reuses_the_world_and_changes_the_scenario() -> None:
    env = CrowdNavEnv(n_agents=2, max_steps=5)
    env.reset(seed=0)
    world, first = env.episode.world, env.episode.scenario.starts.copy()
    env.reset()
    assert env.episode.world is world
    assert not np.allclose(env.episode.scenario.starts, first)
    _, info = env.reset(options={"scenario_seed": 11})
    assert info["scenario_seed"] == 11 and env.episode.scenario.seed == 11


def test_optional_braid_and_entropy_observations() -> None:
    env = CrowdNavEnv(n_agents=3, max_steps=30, braid_length=4, entropy=True,
                      reward=RewardConfig(entropy=0.5))
    obs, _ = env.reset(seed=4)
    assert obs["braid"].shape == (4,) and obs["braid"].dtype == np.int64
    assert obs["entropy"].shape == (1,)
    h0 = float(obs["entropy"][0])
    assert 0.0 < h0 <= env.runner.entropy_model.bound
    for _ in range(20):
        obs, r, term, trunc, info = env.step(_to_goal(obs))
        assert obs in env.observation_space
        assert info["reward_terms"]["entropy"] == pytest.approx(-0.5 * obs["entropy"][0])
        if term or trunc:
            break
    assert set(np.abs(obs["braid"])) <= {0, 1, 2}


def test_make_vec_async_with_two_envs() -> None:
    vec = gymnasium.make_vec("scn_mujoco/Atrium-v0", num_envs=2, vectorization_mode="async",
                             n_agents=2, max_steps=6)
    try:
        obs, info = vec.reset(seed=[0, 1])
        assert obs["others_position"].shape == (2, 1, 2)
        assert not np.allclose(obs["others_position"][0], obs["others_position"][1])
        for _ in range(7):  # past the time limit: the sub-environments autoreset
            obs, reward, term, trunc, info = vec.step(np.zeros((2, 2), np.float32))
            assert reward.shape == (2,) and np.isfinite(reward).all()
        assert obs["position"].shape == (2, 2)
    finally:
        vec.close()


def test_parallel_env_passes_the_pettingzoo_api_and_seed_tests() -> None:
    from pettingzoo.test import parallel_api_test, parallel_seed_test

    parallel_api_test(parallel_env(n_agents=3, max_steps=15), num_cycles=20)
    parallel_seed_test(lambda: parallel_env(arena="hallway", n_agents=2, max_steps=10),
                       num_cycles=12)


def test_parallel_agents_leave_when_they_arrive() -> None:
    env = parallel_env(arena="hallway", n_agents=2)
    obs, _ = env.reset(seed=5)
    assert env.agents == ["agent_0", "agent_1"]
    gone = {}
    for _ in range(200):
        actions = {a: _to_goal(obs[a]) for a in env.agents}
        obs, rewards, terms, truncs, infos = env.step(actions)
        for a, t in terms.items():
            if t:
                gone[a] = rewards[a]
        if not env.agents:
            break
    assert set(gone) == {"agent_0", "agent_1"}
    assert all(r >= RewardConfig().arrival - 1.0 for r in gone.values())


def test_bad_input_is_one_config_error() -> None:
    with pytest.raises(ConfigError, match="crowd"):
        CrowdNavEnv(n_agents=4, crowd="sf,sf")
    with pytest.raises(ConfigError, match="render_mode"):
        CrowdNavEnv(render_mode="human")
    with pytest.raises(ConfigError, match="nope"):
        CrowdNavEnv(n_agents=2, crowd="nope")
    with pytest.raises(ConfigError, match="empty item"):
        CrowdNavEnv(n_agents=4, crowd="sf,,sf")
    with pytest.raises(ConfigError, match="reward must be a RewardConfig"):
        CrowdNavEnv(n_agents=2, reward=5)
    env = CrowdNavEnv(n_agents=2, max_steps=3)
    with pytest.raises(ConfigError, match="scenario_seed"):
        env.reset(seed=0, options={"scenario_seed": "x"})
    env.reset(seed=0)
    with pytest.raises(ConfigError, match="finite"):
        env.step(np.array([np.nan, 0.0]))
    with pytest.raises(ConfigError, match="2 finite numbers"):
        env.step("up")
    for outside in (np.array([[0.1, 0.2]]), np.array([True, False])):  # (both were taken)
        with pytest.raises(ConfigError, match="2 finite numbers"):
            env.step(outside)
    par = parallel_env(arena="atrium", n_agents=3, max_steps=5)
    zero = np.zeros(par.action_space("agent_0").shape, np.float32)
    with pytest.raises(ConfigError, match="before reset"):
        par.step({a: zero for a in par.possible_agents})
    par.reset(seed=0)
    with pytest.raises(ConfigError, match="must be a dict"):
        par.step([zero, zero, zero])
    with pytest.raises(ConfigError, match="unknown agent.*agent_9"):
        par.step({**{a: zero for a in par.possible_agents}, "agent_9": zero})
    par.step({a: zero for a in par.possible_agents})  # still usable after the refusals


def test_readme_random_policy_loop_runs() -> None:
    text = README.read_text()
    m = re.search(r"<!-- gym-quickstart -->\s*```python\n(.*?)```", text, re.S)
    assert m, "README has no gymnasium quick start block"
    code = m.group(1)
    assert 'gymnasium.make("scn_mujoco/Atrium-v0")' in code
    scope: dict = {}
    exec(compile(code, "README.md", "exec"), scope)  # noqa: S102  (the README's own code)
    assert scope["steps"] > 0


def test_bench_env_writes_its_report(tmp_path, capsys) -> None:
    import json

    from scn_mujoco.cli import main

    out = tmp_path / "bench_env.json"
    args = ["bench", "env", "--agents", "2", "--episodes", "1", "--repeats", "3", "--json"]
    assert main([*args, str(out)]) == 0
    report = json.loads(out.read_text())
    assert report["repeats"] == 3 and report["overhead_aim"] == 0.2
    steps = report["steps_per_pass"]
    assert steps["simulator"] == steps["environment"] > 0  # the same episode both ways
    for key in ("simulator_steps_per_s", "environment_steps_per_s", "overhead"):
        assert report[key]["min"] <= report[key]["median"] <= report[key]["max"]
    bad = ["bench", "env", "--agents", "2", "--episodes", "1", "--repeats", "2"]
    assert main([*bad, "--json", str(tmp_path / "no.json")]) == 2
    assert "--repeats >= 3" in capsys.readouterr().err
    assert not (tmp_path / "no.json").exists()


def test_the_example_planner_runs_through_the_environment(monkeypatch) -> None:
    """examples/my_planner.py as the robot under test (scene() / action_for) and as a crowd."""
    root = README.parent
    monkeypatch.syspath_prepend(str(root))
    from examples.my_planner import make

    env = gymnasium.make("scn_mujoco/Hallway-v0", n_agents=3, crowd="sf")
    u = env.unwrapped
    env.reset(seed=2)
    ep = u.episode
    planner = make(ep.scenario, np.array([0]), ep.robots, {})
    for _ in range(300):
        action = u.action_for(planner.act(u.scene(), np.array([0])))
        *_, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            break
    assert terminated
    crowd_env = CrowdNavEnv(arena="hallway", n_agents=3, crowd="examples.my_planner:make,sf",
                            max_steps=10)
    crowd_env.reset(seed=2)
    assert crowd_env.episode.names[1] == "examples.my_planner:make"
    assert crowd_env.episode.policies[1].name == "potential_field"
    for _ in range(10):
        crowd_env.step(np.zeros(2, np.float32))
    assert np.linalg.norm(crowd_env.episode.trajectory().positions[-1, 1]
                          - crowd_env.episode.scenario.starts[1]) > 0.5  # the planner moved it


@pytest.mark.parametrize(("kwargs", "match"), [
    # (10**9 agents hung while per-agent tuples were built, before the capacity check)
    ({"n_agents": 10**9}, "1000000000 agents do not fit in the atrium: its start curve holds"),
    ({"n_agents": np.int64(4), "crowd": None}, "crowd must be a policy name"),
    ({"max_speed": "1.2"}, "max_speed must be a number in (0, 2] m/s"),
    ({"max_speed": 3.0}, "(the velocity controller's limit per slide), got 3.0"),  # (2.33 m/s)
    ({"braid_length": 10**8}, "braid_length must be an integer from 0 to 256"),
    ({"render_size": 480}, "render_size must be (width, height)"),
    ({"reward": RewardConfig}, "reward must be a RewardConfig"),
])
def test_environment_arguments_are_checked_before_anything_is_sized(kwargs, match) -> None:
    with pytest.raises(ConfigError, match=re.escape(match)):
        CrowdNavEnv(**kwargs)


def test_reward_weights_and_parallel_arguments_are_checked(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="reward weight progress must be a number, got '1'"):
        RewardConfig(progress="1")
    robot = Path(__file__).resolve().parents[1] / "assets" / "robots" / "square.xml"
    env = parallel_env(n_agents=2, robot=robot)  # (a Path for every agent: it was iterated)
    assert [r.name for r in env.runner.episode.robots] == ["square", "square"]
    with pytest.raises(ConfigError, match="unknown agent 'agent_9'; this environment's agents"):
        env.observation_space("agent_9")
    with pytest.raises(ConfigError, match="n_agents an integer >= 1"):
        parallel_env(n_agents=0)


@pytest.mark.parametrize("arena", ["atrium", "hallway"])
def test_every_seed_places_as_many_agents_as_capacity_allows(arena: str) -> None:
    from scn_mujoco.arenas import make_arena
    from scn_mujoco.scenarios import MIN_SEPARATION, Variation, capacity, scenario_from_seed

    a = make_arena(arena)
    room = capacity(a)
    for n in (room - 2, room):  # (atrium 18 failed on seeds 25, 30, 37, ...; hallway 18 on 0)
        for seed in range(60):
            scenario_from_seed(a, n, seed)  # (the default variation: placed, then jittered)
            sc = scenario_from_seed(a, n, seed, variation=Variation.none())
            gaps = np.linalg.norm(sc.starts[:, None] - sc.starts[None], axis=-1) + np.eye(n) * 9
            assert gaps.min() >= MIN_SEPARATION - 1e-9, (n, seed)


def test_pickling_or_copying_an_env_gives_a_fresh_one_with_the_same_arguments() -> None:
    import copy
    import pickle

    env = gymnasium.make("scn_mujoco/Hallway-v0", n_agents=3, crowd="orca", max_steps=20,
                         braid_length=2).unwrapped
    first, _ = env.reset(seed=5)
    env.step(env.action_space.sample())  # (the episode in progress is not carried over)
    for twin in (pickle.loads(pickle.dumps(env)), copy.deepcopy(env)):
        assert twin is not env and twin.episode.world is not env.episode.world
        obs, info = twin.reset(seed=5)
        assert info["scenario_seed"] == env.reset(seed=5)[1]["scenario_seed"]
        assert obs.keys() == first.keys()
        assert all(np.array_equal(obs[k], first[k]) for k in obs)
        assert twin.episode.simulator.max_steps == 20
    par = parallel_env(n_agents=3, max_steps=7)
    start, _ = par.reset(seed=2)
    twin = pickle.loads(pickle.dumps(par))
    obs, _ = twin.reset(seed=2)
    assert all(np.array_equal(obs[a][k], start[a][k]) for a in obs for k in obs[a])
    assert copy.deepcopy(par).runner.episode.simulator.max_steps == 7


def test_an_entropy_reward_needs_the_entropy_observation_and_a_dead_step_needs_a_reset() -> None:
    for make in (lambda **kw: CrowdNavEnv(n_agents=2, **kw),
                 lambda **kw: parallel_env(n_agents=2, **kw)):
        with pytest.raises(ConfigError, match="entropy weight 0.1 needs the entropy observation"):
            make(reward=RewardConfig(entropy=0.1))
    env = CrowdNavEnv(n_agents=2, max_steps=2)
    with pytest.raises(gymnasium.error.ResetNeeded, match="reset"):
        env.step(np.zeros(2, np.float32))
    env.reset(seed=0)
    while not any(env.step(np.zeros(2, np.float32))[2:4]):
        pass
    with pytest.raises(ConfigError, match="reset"):  # (also the project's ConfigError)
        env.step(np.zeros(2, np.float32))
    par = parallel_env(n_agents=2)
    with pytest.raises(gymnasium.error.ResetNeeded):
        par.step({})
