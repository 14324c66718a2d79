"""The world: observation layout, termination, penalties, determinism and the single reset path."""

from __future__ import annotations

import dataclasses
import math
import subprocess
import sys

import numpy as np
import pybullet as pb
import pytest

from coevolve import robots
from coevolve.robots import make_body, simulator
from coevolve.world import (
    Ending,
    SimulationError,
    Simulator,
    Task,
    WorldSettings,
    compiled,
    episode,
)
from coevolve.world.episode import motor_torques

ROBOTS = ("walker", "cheetah", "chain7", "chain13")  # the paper's robots
SIZES = {"walker": (22, 6), "cheetah": (26, 6), "chain7": (27, 6), "chain13": (45, 12)}


def zero(n: int):
    return lambda _obs: np.zeros(n)


def random_linear(sim: Simulator, seed: int = 0, scale: float = 0.5):
    w = np.random.default_rng(seed).normal(0, scale, (sim.n_actions, sim.n_obs))
    return lambda obs: np.tanh(w @ obs)


@pytest.fixture(scope="module")
def sims():
    made = {robot: simulator(robot) for robot in ROBOTS}
    yield made
    for sim in made.values():
        sim.close()


@pytest.mark.parametrize("robot", ROBOTS)
def test_observation_and_action_sizes(robot, sims):
    sim = sims[robot]
    seen = []

    def controller(obs):
        seen.append(obs.copy())
        return np.zeros(sim.n_actions)

    sim.episode(sim.body.zeros(), controller, seed=0, max_steps=5)
    assert (sim.n_obs, sim.n_actions) == SIZES[robot]
    assert all(o.shape == (SIZES[robot][0],) for o in seen)
    assert np.all(np.abs(np.array(seen)) <= 5.0)
    assert seen[0][0] == 0.0  # torso height change is zero at reset


def test_zero_torque_walker_falls_and_terminates(sims):
    result = sims["walker"].episode(np.zeros(14), zero(6), seed=0)
    assert 10 < result.steps < 200


def test_cheetah_random_policy_terminates_early(sims):
    sim = sims["cheetah"]
    lengths = [sim.episode(np.zeros(34), random_linear(sim, s, 2.0), seed=s).steps
               for s in range(5)]
    assert max(lengths) < 1000


@pytest.mark.parametrize("robot", ["chain7", "chain13"])
def test_chain_runs_the_full_episode_and_pays_per_element_on_the_floor(robot):
    # without the speed penalty (the locked joints snap back from their initial perturbation,
    # whipping the chain's ends), a chain lying on the floor pays 0.1 per element per step
    with simulator(robot, WorldSettings(speed_penalty=0.0)) as sim:
        result = sim.episode(sim.body.zeros(), zero(sim.n_actions), seed=0)
    assert result.steps == 1000
    elements = len(sim.task.contact_links)
    assert result.ret == pytest.approx(-0.1 * elements * 1000, rel=0.05)


def test_chain_energy_penalty_per_newton_metre(sims):
    sim = sims["chain7"]
    rest = sim.episode(sim.body.zeros(), zero(6), seed=0)
    push = sim.episode(sim.body.zeros(), lambda _o: np.full(6, 0.5), seed=0)
    # joints are locked at generation 0, so pushing them only costs 0.001 * 6 * 0.5 * 90 per step
    assert rest.ret - push.ret == pytest.approx(0.001 * 6 * 0.5 * 90 * 1000, rel=0.02)


def test_locked_chain_joints_read_zero_not_inf_or_nan(sims):
    sim = sims["chain13"]
    result = sim.episode(sim.body.zeros(), random_linear(sim), seed=3, max_steps=50, record=True)
    obs = np.array(result.trajectory)
    assert np.isfinite(obs).all()
    assert np.all(obs[:, 8:8 + 24:2] == 0.0)


@pytest.mark.parametrize("robot", ROBOTS)
def test_same_genes_and_seed_give_the_same_trajectory_whatever_ran_before(robot, sims):
    sim = sims[robot]
    genes = np.random.default_rng(1).normal(0, 0.3, sim.body.n_genes)
    first = sim.episode(genes, random_linear(sim), seed=(7, 1), max_steps=300, record=True)
    other = simulator("cheetah" if robot != "cheetah" else "walker")
    for s in range(3):  # other bodies, other episodes, another client in the same process
        sim.episode(np.random.default_rng(s).normal(0, 1, sim.body.n_genes), random_linear(sim, s),
                    seed=s)
        other.episode(np.zeros(other.body.n_genes), random_linear(other, s), seed=s)
    other.close()
    again = sim.episode(genes, random_linear(sim), seed=(7, 1), max_steps=300, record=True)
    assert again.ret == first.ret and again.steps == first.steps
    assert np.array_equal(np.array(again.trajectory), np.array(first.trajectory))
    different = sim.episode(genes, random_linear(sim), seed=(7, 2), max_steps=300)
    assert different.ret != first.ret


def holding(sim: Simulator, kp: float, kd: float):
    """A PD controller holding every joint at angle 0: a walker stands for hundreds of steps."""
    robot, _ = sim.build(sim.body.zeros())
    target = -robot.mid * robot.inv_half_range  # normalised position of angle 0
    n = sim.n_actions
    return lambda obs: kp * (target - obs[8:8 + 2 * n:2]) - kd * obs[9:9 + 2 * n:2]


Episode = tuple[float, int, np.ndarray, Ending]


def _assert_same_episodes(a: list[Episode], b: list[Episode]) -> None:
    """Return, length, why it ended and every observation, to the last bit."""
    for k, ((ret, steps, obs, end), (ret2, steps2, obs2, end2)) in enumerate(zip(a, b,
                                                                                   strict=True)):
        assert (ret2, steps2, end2) == (ret, steps, end), f"episode {k}"
        assert obs2.tobytes() == obs.tobytes(), f"episode {k}"


def _sequence(sim: Simulator) -> list[Episode]:
    """Episodes whose bodies change, repeat and come back, one of them stopped by an error."""
    rng = np.random.default_rng(4)
    bodies = [sim.body.zeros(), *rng.normal(0, 0.7, (2, sim.body.n_genes))]
    limit = 200 if sim.body.robot.startswith("chain") else 1000
    out = []
    for k, b in enumerate((1, 1, 0, 2, 1, 0, 0, 2, 2, 1)):
        if k == 4:  # an episode that raised mid-run leaves its body behind
            with pytest.raises(SimulationError):
                sim.episode(bodies[b], lambda _o: np.full(sim.n_actions, np.nan), seed=k)
        controller = random_linear(sim, k, 0.1 * k) if k % 2 else holding(sim, 1 + k, 0.1 * k)
        r = sim.episode(bodies[b], controller, seed=(k, 3), max_steps=limit, record=True)
        out.append((r.ret, r.steps, np.array(r.trajectory), r.end))
    return out


@pytest.mark.parametrize("robot", ROBOTS)
@pytest.mark.parametrize("reuses", [3, episode.WORLD_REUSES])
def test_a_world_emptied_of_its_last_body_is_a_fresh_world_bit_for_bit(robot, reuses,
                                                                          monkeypatch):
    """The one reset path removes the last body from its world, or restarts it when the genes
    repeat; every episode on it equals the episode on a world made by resetSimulation with a
    body just loaded (camera or not), to the last bit."""
    monkeypatch.setattr(episode, "WORLD_REUSES", 1)  # a fresh world for every episode
    with simulator(robot) as sim:
        fresh = _sequence(sim)
    monkeypatch.setattr(episode, "WORLD_REUSES", reuses)
    with simulator(robot, camera=False) as sim:
        reused = _sequence(sim)
    _assert_same_episodes(fresh, reused)


def _world_state(sim: Simulator, robot) -> tuple:
    c, uid = sim.client, robot.uid
    joints = pb.getJointStates(uid, range(pb.getNumJoints(uid, physicsClientId=c)),
                               physicsClientId=c)
    links = pb.getLinkStates(uid, robot.links, computeLinkVelocity=1, computeForwardKinematics=1,
                             physicsClientId=c)
    return joints, links, pb.getContactPoints(physicsClientId=c)


@pytest.mark.parametrize("robot", ROBOTS)
def test_a_kept_body_restarts_exactly_as_a_new_one(robot):
    """After an episode that ends on the ground, building the same genes again keeps the body
    and gives the state of a body just loaded into a fresh world: joints, links, no contacts."""
    genes = np.random.default_rng(8).normal(0, 0.7, make_body(robot).n_genes)
    with simulator(robot) as fresh:
        expected = _world_state(fresh, fresh.build(genes)[0])
    with simulator(robot, camera=False) as sim:
        first, _ = sim.build(genes)
        sim.run(sim.reset(genes, seed=2), holding(sim, 2.0, 0.2), max_steps=150)
        assert pb.getContactPoints(physicsClientId=sim.client)  # it lies or stands on the plane
        again, _ = sim.build(genes)
        assert again.uid == first.uid  # kept, not loaded again
        assert repr(_world_state(sim, again)) == repr(expected)  # repr: -0.0 too


def test_rewriting_the_body_file_never_loads_a_stale_body(sims):
    sim = sims["walker"]
    body = sim.body
    tall = body.zeros()
    tall[body.gene_names.index("thigh_length")] = 3.0
    for genes, expected in ((body.zeros(), 1.25), (tall, 1.25 + 0.09 * math.tanh(3.0)),
                            (body.zeros(), 1.25)):
        robot, _ = sim.build(genes)
        torso = pb.getLinkState(robot.uid, robot.links[robot.torso], computeForwardKinematics=1,
                                physicsClientId=sim.client)[0][2]
        assert torso == pytest.approx(expected, abs=1e-6)


def test_world_parameters_hold_on_every_reset(sims):
    sim = sims["walker"]
    for _ in range(2):
        sim.build(sim.body.zeros())
        params = pb.getPhysicsEngineParameters(physicsClientId=sim.client)
        assert params["numSolverIterations"] == 5
        assert params["fixedTimeStep"] == pytest.approx(0.0165)
        assert params["numSubSteps"] == 4
        assert params["gravityAccelerationZ"] == pytest.approx(-9.8)


def test_observation_layout_matches_pybullet_state(sims):
    sim = sims["walker"]
    start = sim.reset(sim.body.zeros(), seed=5)
    robot = start.robot
    z0 = pb.getLinkState(robot.uid, robot.torso, computeForwardKinematics=1,
                         physicsClientId=sim.client)[0][2]
    result = sim.run(start, random_linear(sim, 2, 1.0), max_steps=8, record=True)
    last = result.trajectory[-1]
    state = pb.getLinkState(robot.uid, robot.torso, computeLinkVelocity=1,
                            computeForwardKinematics=1, physicsClientId=sim.client)
    roll, pitch, _ = pb.getEulerFromQuaternion(state[1])
    assert last[0] == pytest.approx(state[0][2] - z0, abs=1e-9)
    assert last[5] == pytest.approx(0.3 * state[6][2], abs=1e-9)
    assert (last[6], last[7]) == pytest.approx((roll, pitch), abs=1e-9)
    q = [s[0] for s in pb.getJointStates(robot.uid, robot.active, physicsClientId=sim.client)]
    limits = [pb.getJointInfo(robot.uid, j, physicsClientId=sim.client)[8:10] for j in robot.active]
    expected = [2 * (qj - (lo + hi) / 2) / (hi - lo)
                for qj, (lo, hi) in zip(q, limits, strict=True)]
    assert last[8:20:2] == pytest.approx(np.clip(expected, -5, 5), abs=1e-9)


def test_null_torque_ignores_only_pushes_further_into_a_reached_limit():
    scale = [100.0, 100.0, 100.0, 100.0]
    pos = [1.0, -1.0, 0.5, 1.0]
    assert motor_torques([1, -1, 1, -2], scale, pos, True) == [0.0, 0.0, 100.0, -100.0]
    assert motor_torques([1, -1, 1, -2], scale, pos, False) == [100.0, -100.0, 100.0, -100.0]


def test_walker_feet_share_the_same_power(sims):
    assert sims["walker"].task.motor_coefs == (100.0, 100.0, 30.0, 100.0, 100.0, 30.0)


@pytest.mark.parametrize("loop", compiled.LOOPS)
@pytest.mark.parametrize("action, what", [
    (np.array([0, 0, np.nan, 0, 0, 0]), "nan"),
    (np.array([0, np.inf, 0, 0, 0, 0]), "inf"),
    ([0.0, 1e308, 1e308, 0.0, 0.0, 0.0], "1e"),  # finite values, an infinite sum
    (np.zeros(5), "expected 6 finite values"),
    (np.zeros((1, 6)), "expected 6 finite values"),
])
def test_bad_actions_stop_with_one_clear_error(action, what, loop):
    with simulator("walker", WorldSettings(loop=loop)) as sim, \
            pytest.raises(SimulationError, match=f"walker: controller returned .*{what}"):
        sim.episode(np.zeros(14), lambda _o: action, seed=0)


@pytest.mark.parametrize("loop", compiled.LOOPS)
def test_a_controller_error_reaches_the_caller_as_it_is(loop):
    def failing(_obs):
        raise RuntimeError("the brain broke")

    with simulator("walker", WorldSettings(loop=loop)) as sim, \
            pytest.raises(RuntimeError, match="the brain broke") as caught:
        sim.episode(np.zeros(14), failing, seed=0)
    assert not isinstance(caught.value, SimulationError)


WALKER_TASK = robots.robot("walker").task


@pytest.mark.parametrize("loop", compiled.LOOPS)
@pytest.mark.parametrize(("rules", "steps", "ended_by", "fall_contacts"), [
    ({"min_height": 10.0}, 1, ("height",), ()),  # the first test: torso below 10 m
    ({"max_pitch": -1.0}, 1, ("pitch",), ()),  # any pitch exceeds -1
    ({"min_height": 10.0, "max_pitch": -1.0}, 1, ("height", "pitch"), ()),
    # the feet as fall links: the walker starts just above the floor, its right foot lands
    # first, and the test after sees it (the test lags a step)
    ({"min_height": None, "max_pitch": None, "fall_links": ("foot_left", "foot")}, 5,
     ("contact",), ("foot",)),
    ({"min_height": None, "max_pitch": None, "fall_links": ("foot_left",)}, 7,
     ("contact",), ("foot_left",)),
    ({"min_height": None, "max_pitch": None}, 40, (), ()),  # no rule: its step cap
])
def test_an_episode_says_which_termination_rule_ended_it(rules, steps, ended_by, fall_contacts,
                                                          loop):
    task = dataclasses.replace(WALKER_TASK, **rules)
    with Simulator(make_body("walker"), WorldSettings(loop=loop), task=task) as sim:
        r = sim.episode(np.zeros(14), zero(6), seed=0, max_steps=40)
    assert (r.steps, r.end) == (steps, Ending(ended_by, fall_contacts))


def test_an_ending_reads_as_its_rules_and_the_links_on_the_floor():
    assert str(Ending(("height", "contact"), ("bthigh", "bshin"))) == \
        "height+contact (bthigh, bshin on the floor)"
    assert (str(Ending(("pitch",))), str(Ending())) == ("pitch", "time limit")


def test_cheetah_falls_end_by_its_fall_links_and_a_standing_walker_by_the_clock(sims):
    """The paper's rules as the robots meet them: random cheetahs end on a fall link (head and
    torso included, docs/fidelity.md W13), a walker held upright runs to its step cap."""
    cheetah = sims["cheetah"]
    assert cheetah.task.endings == ("height", "pitch", "contact")
    assert sims["walker"].task.endings == ("height", "pitch") and sims["chain7"].task.endings == ()
    ends = [cheetah.episode(np.zeros(34), random_linear(cheetah, s, 2.0), seed=s)
            for s in range(5)]
    assert all(r.end.rules and r.steps < 1000 for r in ends)
    assert {link for r in ends for link in r.end.fall_contacts} <= set(cheetah.task.fall_links)
    assert all(("contact" in r.end.rules) == bool(r.end.fall_contacts) for r in ends)
    walker = sims["walker"]
    held = walker.episode(np.zeros(14), holding(walker, 5.0, 0.5), seed=0, max_steps=50)
    assert (held.steps, held.end, held.end.label) == (50, Ending(), "time limit")


def test_bad_settings_are_named():
    with pytest.raises(ValueError, match="world.energy_from is 'joules'; allowed: torque, output"):
        WorldSettings(energy_from="joules")


def test_termination_height_grows_with_the_walker():
    body = make_body("walker")
    tall = body.zeros()
    tall[:3] = 5.0
    assert body.plan(tall).height_offset == pytest.approx(0.2 * math.tanh(5.0))
    assert body.plan(body.zeros()).height_offset == 0.0


# ------------------------------------------------------------------ the two loops, side by side
needs_compiled = pytest.mark.skipif(
    isinstance(compiled.extension(), str), reason=str(compiled.extension()))


def _loops(robot: str, settings: WorldSettings | None = None) -> dict[str, Simulator]:
    settings = settings or WorldSettings()
    return {loop: simulator(robot, dataclasses.replace(settings, loop=loop), camera=False)
            for loop in compiled.LOOPS}


@needs_compiled
@pytest.mark.parametrize("robot", ROBOTS)
def test_the_compiled_loop_computes_the_python_loops_episodes_bit_for_bit(robot):
    """Every observation, return and length of a sequence of episodes (bodies that change,
    repeat and come back; brains from calm to wild; one stopped by an error) is the same on both
    loops, to the last bit: the compiled loop is the Python loop, faster."""
    sims = _loops(robot)
    try:
        assert sims["compiled"].loop == "compiled"
        python, fast = _sequence(sims["python"]), _sequence(sims["compiled"])
    finally:
        for sim in sims.values():
            sim.close()
    _assert_same_episodes(python, fast)


@needs_compiled
@pytest.mark.parametrize(("robot", "settings"), [
    ("chain7", WorldSettings(energy_from="output", null_torque=False, max_steps=300)),
    ("walker", WorldSettings(scale_termination_height=False, joint_speed_limit=0.5)),
    ("cheetah", WorldSettings(speed_penalty=5.0, max_steps=60)),
])
def test_both_loops_follow_every_world_setting_alike(robot, settings):
    sims = _loops(robot, settings)
    try:
        genes = np.random.default_rng(3).normal(0, 0.7, sims["python"].body.n_genes)
        runs = {loop: [sim.episode(genes, random_linear(sim, k, 2.0), seed=k, record=True)
                       for k in range(3)] for loop, sim in sims.items()}
    finally:
        for sim in sims.values():
            sim.close()
    for a, b in zip(runs["python"], runs["compiled"], strict=True):
        assert (a.ret, a.steps) == (b.ret, b.steps)
        assert np.array(a.trajectory).tobytes() == np.array(b.trajectory).tobytes()


@needs_compiled
def test_actions_of_any_numeric_kind_are_read_as_the_python_loop_reads_them():
    sims = _loops("walker")
    kinds = (lambda a: a.astype(np.float32), lambda a: [float(x) for x in a],
             lambda a: np.repeat(a, 2)[::2])  # float32, a list, a strided view
    try:
        for kind in kinds:
            runs = {loop: sim.episode(np.zeros(14), lambda o, k=kind: k(np.tanh(o[:6])), seed=1,
                                      record=True) for loop, sim in sims.items()}
            assert runs["python"].ret == runs["compiled"].ret
            assert runs["python"].steps == runs["compiled"].steps
    finally:
        for sim in sims.values():
            sim.close()


@needs_compiled
def test_the_compiled_loop_drives_the_client_pybullet_opened():
    from coevolve.world import _bullet  # type: ignore[attr-defined]

    with simulator("cheetah") as sim, simulator("chain13") as other:
        for s in (sim, other):
            robot, _ = s.build(s.body.zeros())
            assert _bullet.num_joints(s.client, robot.uid) == pb.getNumJoints(
                robot.uid, physicsClientId=s.client)
    with pytest.raises(_bullet.BulletError, match="client 1023 is not connected"):
        _bullet.num_joints(1023, 0)


def test_without_the_compiled_loop_episodes_run_the_python_loop_saying_so_once(sims):
    """A machine with no C compiler at install has no _bullet: the same episodes, the Python
    loop, and one log line that says why."""
    code = ("import sys; sys.modules['coevolve.world._bullet'] = None  # as if never built\n"
            "import logging; logging.basicConfig()\n"
            "import numpy as np\n"
            "from coevolve.robots import simulator\n"
            "for _ in range(2):\n"
            "    with simulator('walker') as sim:\n"
            "        r = sim.episode(sim.body.zeros(), lambda o: np.zeros(6), seed=0)\n"
            "        print(sim.loop, r.steps, r.ret.hex())\n")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 0, done.stderr
    here = sims["walker"].episode(np.zeros(14), zero(6), seed=0)
    assert done.stdout.split() == ["python", str(here.steps), here.ret.hex()] * 2
    assert done.stderr.count("episodes run the Python loop") == 1
    assert "not built" in done.stderr and "make install" in done.stderr


def test_the_python_loop_is_one_setting_away():
    with simulator("walker", WorldSettings(loop="python")) as sim:
        assert sim.loop == "python"
    with pytest.raises(ValueError, match="world.loop is 'fast'; allowed: compiled, python"):
        WorldSettings(loop="fast")


@dataclasses.dataclass(frozen=True)
class _SpringyTask(Task):
    """A plugin's task with a rule of its own, which only its own code would know."""

    spring: float = 0.0


@needs_compiled
def test_a_task_with_rules_the_compiled_loop_lacks_runs_the_python_loop_saying_so(caplog):
    compiled.say.cache_clear()
    task = _SpringyTask(**{f.name: getattr(robots.robot("walker").task, f.name)
                           for f in dataclasses.fields(Task)}, spring=1.0)
    with caplog.at_level("WARNING", logger=compiled.__name__):
        for _ in range(2):
            with Simulator(make_body("walker"), WorldSettings(loop="compiled"),
                           task=task) as sim:
                assert sim.loop == "python"
    said = [r.getMessage() for r in caplog.records if r.name == compiled.__name__]
    assert len(said) == 1 and "spring" in said[0] and "Python loop" in said[0]


def test_a_build_older_than_its_source_is_not_used(monkeypatch, tmp_path):
    if isinstance(compiled.extension(), str) and "not built" in compiled.extension():
        pytest.skip(str(compiled.extension()))
    newer = tmp_path / "_bullet.c"
    newer.write_text(compiled.SOURCE.read_text() + "/* changed */\n")
    monkeypatch.setattr(compiled, "SOURCE", newer)
    compiled.extension.cache_clear()
    try:
        assert "built from another version of _bullet.c" in compiled.extension()
    finally:
        monkeypatch.undo()
        compiled.extension.cache_clear()
