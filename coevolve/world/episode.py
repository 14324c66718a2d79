"""One episode of one body under one controller: build, observe, act, reward, terminate.

Every episode takes one path (docs/fidelity.md W2): an empty world with the reference's parameters
and the plane, the body loaded from its MJCF, its default motors disabled, its joints perturbed.
An episode is therefore a pure function of (body genes, controller, episode seed), whichever
episodes ran before it in the process. The empty world is made by removing the last episode's body
from the world it ran in (the plane and parameters untouched): bit for bit the world a
`resetSimulation` makes (tests/test_world.py), at a fraction of the cost. PyBullet keeps a removed
body's collision shapes until the next `resetSimulation`, so every WORLD_REUSES bodies the world
is built from scratch, and memory stays flat. When an episode has the genes of the body already in
the world (every episode of a fixed or pre-evolved run, the post-evaluations), that body is not
loaded again but restarted, again bit for bit as a body just loaded.

The step loop runs ~1e8 times per run, in one of two forms that compute the same bits
(`world.loop`; tests/test_world.py compares them observation by observation). The Python loop,
the reference, makes five pybullet calls a step (torques, step, link states, joint states,
contacts) and keeps the rest in plain floats. The compiled loop (`_bullet.c`, where it was built)
does the same work in one call a step through Bullet's C API on this Simulator's client, without
a Python object per link or joint; the controller (the brain's numpy) runs between its calls.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field

import numpy as np

from coevolve.body import Body, BodyPlan
from coevolve.world import compiled
from coevolve.world.physics import pb
from coevolve.world.scratch import BodyFile
from coevolve.world.settings import WorldSettings
from coevolve.world.tasks import ENDINGS, Task

Controller = Callable[[np.ndarray], np.ndarray]
Seed = int | Sequence[int] | np.random.SeedSequence
OBS_CLIP = 5.0
AT_LIMIT = 0.99  # |normalised position| above which a joint counts as at its limit
RENDERER = "tinyRendererPlugin"  # pybullet's camera renderer, loaded into every client
WORLD_REUSES = 100  # bodies one world holds in turn (~15-30 kB kept each) before a fresh world
LIFT_JOINT, LIFT = "ignorez", 1000.0  # the root's vertical slide; metres up, far from any contact


class SimulationError(RuntimeError):
    """An episode that cannot give a trustworthy return (bad action, NaN state, unloadable body)."""


TIME_LIMIT = "time limit"  # the end of an episode no rule ended: it reached its step cap


@dataclass(frozen=True)
class Ending:
    """Why an episode ended: the termination rules of its task (of ENDINGS) that its last fall
    test failed, none when it ran to its step cap, and the fall links that were on the floor
    when "contact" is one of them."""

    rules: tuple[str, ...] = ()
    fall_contacts: tuple[str, ...] = ()

    @property
    def label(self) -> str:
        """'height+pitch', or TIME_LIMIT: how tables name it."""
        return "+".join(self.rules) or TIME_LIMIT

    def __str__(self) -> str:
        """'contact (fshin on the floor)': how logs say it."""
        on = f" ({', '.join(self.fall_contacts)} on the floor)" if self.fall_contacts else ""
        return self.label + on


@dataclass
class EpisodeResult:
    ret: float
    steps: int
    trajectory: list[np.ndarray] = field(default_factory=list)  # observations, when recorded
    end: Ending = Ending()


@dataclass
class _Robot:
    """Indices of one loaded body, found by name once per build."""

    uid: int
    plane: int
    active: list[int]
    links: list[int]
    torso: int  # position of the torso link within `links`
    contact: list[int]  # link index per observed contact flag (the chains' elements)
    fall: dict[int, str]  # link index -> name of each link whose contact ends the episode
    mid: np.ndarray
    inv_half_range: np.ndarray  # 0 where the range has zero width (locked joint)
    locked: np.ndarray
    moving: list[int]  # every joint with a degree of freedom (the root's included)
    rest: list[list[float]]  # their positions at load (pybullet puts them at rest)
    lifted: list[list[float]]  # the same, with the root raised out of reach of the plane


@dataclass(frozen=True)
class _Layout:
    """Where a robot's joints and links are (the same for all its bodies)."""

    n: int  # joints, one per link
    active: list[int]
    links: list[int]
    torso: int
    contact: list[int]
    fall: dict[int, str]
    moving: list[int]
    lift: int  # the root's vertical slide


@dataclass(frozen=True)
class _Rules:
    """What one episode's loop reads besides the settings and the task, worked out once."""

    min_height: float  # -inf: no height test
    max_pitch: float  # inf: no pitch test
    scale: list[float]  # N·m per unit action, per actuated joint
    mid: list[float]
    inv_half: list[float]
    elements: list[int]  # links whose speed is penalised (the chains' elements), else none
    steps_cap: int
    energy_from_output: bool


@dataclass(frozen=True)
class _Built:
    """The body in the world and the genes it was built from (bytes of the float vector)."""

    genes: bytes
    robot: _Robot
    plan: BodyPlan


def motor_torques(actions: list[float], scale: list[float], joint_pos: list[float],
                  null_torque: bool) -> list[float]:
    """Torques from actions clipped to [-1, 1]; with `null_torque`, a torque that pushes a joint
    further into a limit it has already reached (|normalised position| >= 1) is ignored."""
    torques = []
    for a, k, u in zip(actions, scale, joint_pos, strict=True):
        t = (1.0 if a > 1.0 else -1.0 if a < -1.0 else a) * k
        if null_torque and ((u >= 1.0 and t > 0.0) or (u <= -1.0 and t < 0.0)):
            t = 0.0
        torques.append(t)
    return torques


def _notifying(step: Callable[..., None], on_step: Callable[[int], None]) -> Callable[..., None]:
    """`step` followed by `on_step(steps so far)`; calls `on_step(0)` now."""
    count = 0

    def stepped(**kwargs: int) -> None:
        nonlocal count
        step(**kwargs)
        count += 1
        on_step(count)

    on_step(0)
    return stepped


def _unload_renderer(client: int) -> None:
    """Drop the client's built-in TinyRenderer: it only draws camera images, yet it meshes and
    textures every shape loaded (most of the time of a body load and of the plane)."""
    plugin = pb.loadPlugin(RENDERER, physicsClientId=client)  # the id of the loaded one
    if plugin >= 0:
        pb.unloadPlugin(plugin, physicsClientId=client)


@dataclass(frozen=True)
class Start:
    """A built and perturbed body, ready to run."""

    robot: _Robot
    plan: BodyPlan


class Simulator:
    """A PyBullet DIRECT client that runs episodes of one robot."""

    def __init__(self, body: Body, settings: WorldSettings | None = None, *, task: Task,
                 camera: bool = True) -> None:
        """`camera=False`: no renderer in this client (evolution's workers never take a picture),
        so loading a body does not also build the meshes and textures a camera would draw."""
        self.body = body
        self.task = task
        if self.task.robot != self.body.robot:
            raise ValueError(f"task of {self.task.robot!r} given for a {self.body.robot} body")
        self.settings = settings or WorldSettings()
        self.client = pb.connect(pb.DIRECT)
        if not camera:
            _unload_renderer(self.client)
        self._file = BodyFile(self.body.robot)
        # N·m per unit action, per actuated joint
        self.torque_scale = np.asarray(self.task.motor_coefs) * self.task.power
        self._built: _Built | None = None  # the body in the world; None: make the world afresh
        self._uses = 0  # bodies loaded since the world was made
        self._layout: _Layout | None = None  # read from the first body loaded
        # the loop episodes run: the setting's, or the Python loop where the compiled one cannot
        reason = None if self.settings.loop == "python" else compiled.unavailable(self.task)
        if reason is not None:
            compiled.say(reason)
        self.loop = "python" if reason is not None else self.settings.loop

    @property
    def n_obs(self) -> int:
        return self.task.n_obs

    @property
    def n_actions(self) -> int:
        return self.task.n_actions

    def close(self) -> None:
        if self.client >= 0 and pb.isConnected(self.client):
            pb.disconnect(self.client)
        self.client = -1

    def __enter__(self) -> Simulator:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __del__(self) -> None:
        with contextlib.suppress(Exception):  # at interpreter shutdown pybullet may be gone
            self.close()

    # ----------------------------------------------------------------------------- building
    def build(self, genes: np.ndarray | Sequence[float]) -> tuple[_Robot, BodyPlan]:
        """The body of `genes` in a world of its own, as it is right after loading (the one
        reset path of every episode): the body already in the world, restarted, when it has
        these genes (fixed and pre-evolved bodies, post-evaluations), else a new one."""
        key = np.asarray(genes, dtype=float).tobytes()
        built, self._built = self._built, None  # a build that fails leaves nothing to reuse
        if built is not None and built.genes == key:
            self.restart(built.robot)
        else:
            plan = self.body.plan(genes)
            plane = self.empty_world(built)
            built = _Built(key, self.scan(self.load(plan), plane), plan)
        self._built = built
        return built.robot, built.plan

    def empty_world(self, last: _Built | None) -> int:
        """The world with only its plane (returned): the `last` body removed from it, or a fresh
        world when there is none (a first build, or the last one failed) or this world has held
        WORLD_REUSES bodies."""
        if last is None or self._uses >= WORLD_REUSES:
            self.reset_world()
            plane, self._uses = self.add_plane(), 0
        else:
            self.remove_body(last.robot.uid)
            plane = last.robot.plane
        self._uses += 1
        return plane

    def restart(self, robot: _Robot) -> None:
        """The body in the world back to its state at load, bit for bit (tests/test_world.py):
        raised out of reach, so that collision detection drops the contact points its last
        episode left (a new body has none; a kept one would warm-start its first contact),
        then every joint back where loading put it, at rest."""
        c, uid, moving = self.client, robot.uid, robot.moving
        still = [[0.0]] * len(moving)
        pb.resetJointStatesMultiDof(uid, moving, robot.lifted, still, physicsClientId=c)
        pb.performCollisionDetection(physicsClientId=c)
        pb.resetJointStatesMultiDof(uid, moving, robot.rest, still, physicsClientId=c)

    def remove_body(self, uid: int) -> None:
        """Take a body out of the world (its contacts with the plane go with it)."""
        pb.removeBody(uid, physicsClientId=self.client)

    def reset_world(self) -> None:
        """An empty world with the reference's physics parameters."""
        c, s = self.client, self.settings
        pb.resetSimulation(physicsClientId=c)
        pb.setGravity(0, 0, s.gravity, physicsClientId=c)
        pb.setDefaultContactERP(s.contact_erp, physicsClientId=c)
        pb.setPhysicsEngineParameter(
            fixedTimeStep=s.timestep, numSolverIterations=s.solver_iterations,
            numSubSteps=s.substeps, deterministicOverlappingPairs=1, enableFileCaching=0,
            physicsClientId=c)

    def add_plane(self) -> int:
        """The ground: a procedural plane (no file to parse) with the reference's contact."""
        c, s = self.client, self.settings
        plane = pb.createMultiBody(
            0, pb.createCollisionShape(pb.GEOM_PLANE, physicsClientId=c), physicsClientId=c)
        pb.changeDynamics(plane, -1, lateralFriction=s.plane_friction,
                          restitution=s.plane_restitution, physicsClientId=c)
        return plane

    def load(self, plan: BodyPlan) -> int:
        """Load the body's MJCF into the world; its unique id."""
        try:
            with self._file.written(plan.mjcf) as path:
                return pb.loadMJCF(path, physicsClientId=self.client)[0]
        except pb.error as err:
            raise SimulationError(f"{self.body.robot}: pybullet could not load the body: {err}") \
                from err

    def scan(self, uid: int, plane: int) -> _Robot:
        """Find the loaded body's joints and links by name, and turn its default motors off.

        The names and their order are the same for every body of a robot (genes change numbers,
        not the skeleton), so they are read once; each body's joint limits are read anew."""
        c = self.client
        n = pb.getNumJoints(uid, physicsClientId=c)
        if self._layout is None or self._layout.n != n:
            self._layout = self._read_layout(uid, n)
        lay = self._layout
        limits = [pb.getJointInfo(uid, j, physicsClientId=c)[8:10] for j in lay.active]
        lo = np.array([limit[0] for limit in limits])
        hi = np.array([limit[1] for limit in limits])
        width = hi - lo
        locked = width <= 1e-9
        inv_half = np.where(locked, 0.0, 2.0 / np.where(locked, 1.0, width))
        pb.setJointMotorControlArray(
            uid, lay.links, pb.POSITION_CONTROL, targetPositions=[0.0] * n,
            targetVelocities=[0.0] * n, positionGains=[0.1] * n, velocityGains=[0.1] * n,
            forces=[0.0] * n, physicsClientId=c)
        rest = [[state[0]] for state in pb.getJointStates(uid, lay.moving, physicsClientId=c)]
        lifted = [[q + LIFT] if j == lay.lift else [q]
                  for j, (q,) in zip(lay.moving, rest, strict=True)]
        return _Robot(
            uid=uid, plane=plane, active=lay.active, links=lay.links, torso=lay.torso,
            contact=lay.contact, fall=lay.fall, mid=(lo + hi) / 2.0, inv_half_range=inv_half,
            locked=locked, moving=lay.moving, rest=rest, lifted=lifted)

    def _read_layout(self, uid: int, n: int) -> _Layout:
        """Every joint's name and type, once: which are actuated, where torso, contact and fall
        links are, or one clear error for a body the task cannot run."""
        c = self.client
        infos = [pb.getJointInfo(uid, j, physicsClientId=c) for j in range(n)]
        link_of = {info[12].decode(): j for j, info in enumerate(infos)}
        joints = [info[1].decode() for info in infos]
        active = [j for j, name in enumerate(joints) if not name.startswith(("jointfix", "ignore"))]
        if len(active) != self.task.n_actions:
            raise SimulationError(
                f"{self.body.robot}: body has {len(active)} actuated joints, "
                f"the task expects {self.task.n_actions}")
        if LIFT_JOINT not in joints:
            raise SimulationError(f"{self.body.robot}: body has no root joint {LIFT_JOINT!r}")
        return _Layout(
            n=n, active=active, links=list(range(n)), torso=link_of["torso"],
            contact=[link_of[name] for name in self.task.contact_links],
            fall=dict(sorted((link_of[name], name) for name in self.task.fall_links)),
            moving=[j for j, info in enumerate(infos) if info[2] != pb.JOINT_FIXED],
            lift=joints.index(LIFT_JOINT))

    # ------------------------------------------------------------------------------ episode
    def reset(self, genes: np.ndarray | Sequence[float], seed: Seed) -> Start:
        """Build the body and perturb its joints: the start state of one episode."""
        robot, plan = self.build(genes)
        self.perturb(robot, seed)
        return Start(robot, plan)

    def perturb(self, robot: _Robot, seed: Seed) -> None:
        """Set the actuated joints to the episode's random start angles, at rest."""
        rng = np.random.default_rng(seed if not isinstance(seed, Sequence) else list(seed))
        q0 = rng.uniform(-self.settings.joint_perturbation, self.settings.joint_perturbation,
                         len(robot.active))
        pb.resetJointStatesMultiDof(robot.uid, robot.active, [[q] for q in q0.tolist()],
                                    [[0.0]] * len(robot.active), physicsClientId=self.client)

    def episode(self, genes: np.ndarray | Sequence[float], controller: Controller, seed: Seed,
                max_steps: int | None = None, record: bool = False) -> EpisodeResult:
        """Run one episode and return its return (sum of per-step rewards) and length."""
        return self.run(self.reset(genes, seed), controller, max_steps, record)

    def run(self, start: Start, controller: Controller, max_steps: int | None = None,
            record: bool = False, on_step: Callable[[int], None] | None = None) -> EpisodeResult:
        """Step the started episode until it ends; the return is the sum of per-step rewards.

        `on_step(n)` (e.g. a renderer) is called with 0 before the first step and with n after
        the n-th `stepSimulation`; it runs the Python loop (without it, the compiled loop runs
        where this Simulator has it: `loop`).
        """
        rules = self._rules(start, max_steps)
        if self.loop == "compiled" and on_step is None:
            return self._run_compiled(start.robot, rules, controller, record)
        return self._run_python(start.robot, rules, controller, record, on_step)

    def _rules(self, start: Start, max_steps: int | None) -> _Rules:
        s, task, r = self.settings, self.task, start.robot
        offset = start.plan.height_offset if s.scale_termination_height else 0.0
        return _Rules(
            min_height=-math.inf if task.min_height is None else task.min_height + offset,
            max_pitch=math.inf if task.max_pitch is None else task.max_pitch,
            scale=[float(x) for x in self.torque_scale],
            # a locked joint (zero-width range) cannot move: it reads 0, never inf or NaN
            mid=[float(x) for x in r.mid], inv_half=[float(x) for x in r.inv_half_range],
            elements=r.contact if task.body_speed_penalty else [],
            steps_cap=s.max_steps if max_steps is None else min(max_steps, s.max_steps),
            energy_from_output=s.energy_from == "output")

    @staticmethod
    def _ended(total: float, steps: int, trajectory: list[np.ndarray], rules: _Rules, r: _Robot,
               z: float, pitch: float, touched: Iterable[int]) -> EpisodeResult:
        """The result, with why the episode ended: which termination rules its last fall test
        (torso height `z` and `pitch`, the fall links `touched` at the previous step) failed."""
        fall_contacts = tuple(r.fall[li] for li in sorted(set(touched)) if li in r.fall)
        failed = (z < rules.min_height, abs(pitch) > rules.max_pitch, bool(fall_contacts))
        return EpisodeResult(total, steps, trajectory, Ending(
            tuple(e for e, hit in zip(ENDINGS, failed, strict=True) if hit), fall_contacts))

    def _bad_action(self, action: object, steps: int) -> SimulationError:
        return SimulationError(
            f"{self.body.robot}: controller returned {action!r} at step {steps}; "
            f"expected {self.n_actions} finite values")

    def _not_finite(self, obs: np.ndarray, steps: int) -> SimulationError:
        return SimulationError(
            f"{self.body.robot}: the simulation produced a non-finite observation "
            f"at step {steps}: {obs!r}")

    def _run_compiled(self, r: _Robot, rules: _Rules, controller: Controller,
                      record: bool) -> EpisodeResult:
        """The loop of `_run_python`, its steps done by compiled code (`_bullet.c`) on this
        client: one call a step besides the controller's, no Python object per link or joint."""
        s, task, ext = self.settings, self.task, compiled.extension()
        assert not isinstance(ext, str), ext
        episode = ext.Episode(
            client=self.client, body=r.uid, plane=r.plane, active=r.active,
            n_links=len(r.links), torso=r.torso, contact=r.contact, fall=sorted(r.fall),
            elements=bool(rules.elements), mid=rules.mid, inv_half=rules.inv_half,
            scale=rules.scale, null_torque=s.null_torque,
            energy_from_output=rules.energy_from_output, min_height=rules.min_height,
            max_pitch=rules.max_pitch, dt=s.timestep, target=s.target_x,
            speed_limit=s.joint_speed_limit, speed_coef=s.speed_penalty,
            body_limit=s.body_speed_limit, limit_penalty=task.limit_penalty,
            floor_penalty=task.floor_penalty, energy_coef=task.energy_coef,
            steps_cap=rules.steps_cap, hypot=math.hypot)
        step, empty, n_obs, go_on = episode.step, np.empty, self.n_obs, ext.GO_ON
        obs = empty(n_obs)
        trajectory: list[np.ndarray] = []
        try:
            episode.start(obs)
            while True:
                if record:
                    trajectory.append(obs.copy())
                action = controller(obs)
                after = empty(n_obs)
                code = step(action, after)
                if code == ext.NOT_FLOAT64:  # e.g. a list, or float32: as the Python loop reads it
                    code = step(np.ascontiguousarray(action, dtype=np.float64), after)
                if code == go_on:
                    obs = after
                    continue
                if code in (ext.BAD_ACTION, ext.NOT_FLOAT64):
                    raise self._bad_action(action, episode.steps)
                if code == ext.NOT_FINITE:
                    raise self._not_finite(after, episode.steps)
                obs = after
                break
        except ext.BulletError as err:  # a Bullet command that failed
            raise SimulationError(f"{self.body.robot}: pybullet: {err}") from err
        total = episode.total
        if not math.isfinite(total):
            raise SimulationError(f"{self.body.robot}: the episode return is {total}")
        if record:
            trajectory.append(obs.copy())
        return self._ended(total, episode.steps, trajectory, rules, r, episode.z, episode.pitch,
                           episode.fall_contacts())

    def _run_python(self, r: _Robot, rules: _Rules, controller: Controller, record: bool,
                    on_step: Callable[[int], None] | None) -> EpisodeResult:
        """The reference loop: five pybullet calls a step, the rest in plain floats."""
        c, s, task = self.client, self.settings, self.task
        uid, active, links = r.uid, r.active, r.links

        n_act = len(active)
        min_height, max_pitch, scale = rules.min_height, rules.max_pitch, rules.scale
        dt, target = s.timestep, s.target_x
        speed_limit, speed_coef = s.joint_speed_limit, s.speed_penalty
        body_limit = s.body_speed_limit
        contact_links = r.contact
        fall = r.fall.keys()
        elements = rules.elements
        limit_penalty, floor_penalty, energy_coef = (
            task.limit_penalty, task.floor_penalty, task.energy_coef)
        energy_from_output = rules.energy_from_output
        null_torque = s.null_torque
        mid, inv_half = rules.mid, rules.inv_half
        steps_cap = rules.steps_cap
        torso_i, n_links = r.torso, len(links)
        get_links, get_joints = pb.getLinkStates, pb.getJointStates
        set_torques, torque_mode = pb.setJointMotorControlArray, pb.TORQUE_CONTROL
        step, contacts = pb.stepSimulation, pb.getContactPoints
        if on_step is not None:
            step = _notifying(step, on_step)
        atan2, sin, cos, asin, hypot = math.atan2, math.sin, math.cos, math.asin, math.hypot

        flags = [0.0] * len(contact_links)  # previous step's contacts: the observation lags
        touching: set[int] = set()
        tested: set[int] = set()  # `touching` as the fall test that ended the episode saw it
        z0 = potential = 0.0
        joint_pos = [0.0] * n_act
        total = 0.0
        trajectory: list[np.ndarray] = []
        steps = 0
        effort: list[float] = []
        first = True
        while True:
            # ---- observe (unclipped values first: penalties need them)
            # forward kinematics costs nothing extra and gives the state after the last substep
            # (the cached link transforms lag one substep behind)
            states = get_links(uid, links, computeLinkVelocity=1, computeForwardKinematics=1,
                               physicsClientId=c)
            mx = sum([st[0][0] for st in states]) / n_links
            my = sum([st[0][1] for st in states]) / n_links
            torso = states[torso_i]
            z = torso[0][2]
            qx, qy, qz, qw = torso[1]
            vx, vy, vz = torso[6]
            roll = atan2(2.0 * (qw * qx + qy * qz), 1.0 - 2.0 * (qx * qx + qy * qy))
            sinp = 2.0 * (qw * qy - qz * qx)
            pitch = asin(1.0 if sinp > 1.0 else -1.0 if sinp < -1.0 else sinp)
            yaw = atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
            angle = atan2(-my, target - mx) - yaw
            cy, sy = cos(yaw), sin(yaw)
            if first:
                z0 = z
                potential = -hypot(target - mx, my) / dt
            values = [z - z0, sin(angle), cos(angle), 0.3 * (cy * vx + sy * vy),
                      0.3 * (cy * vy - sy * vx), 0.3 * vz, roll, pitch]
            joint_excess = 0.0
            at_limit = 0
            for js, m, k in zip(get_joints(uid, active, physicsClientId=c), mid, inv_half,
                                strict=True):
                u, w = (js[0] - m) * k, 0.1 * js[1]
                values.append(u)
                values.append(w)
                if w > speed_limit or w < -speed_limit:
                    joint_excess += abs(w) - speed_limit
                if u > AT_LIMIT or u < -AT_LIMIT:
                    at_limit += 1
            values.extend(flags)
            clipped = [OBS_CLIP if v > OBS_CLIP else -OBS_CLIP if v < -OBS_CLIP else v
                       for v in values]
            obs = np.array(clipped)

            if not first:
                if not math.isfinite(sum(values)):
                    raise self._not_finite(obs, steps)
                # the fall test sees the previous step's contacts, as in the reference
                alive = not (z < min_height or abs(pitch) > max_pitch
                             or (fall and not fall.isdisjoint(touching)))
                if not alive:
                    tested = touching
                touching = {cp[3] for cp in contacts(uid, r.plane, physicsClientId=c)}
                flags = [1.0 if li in touching else 0.0 for li in contact_links]
                new_potential = -hypot(target - mx, my) / dt
                reward = new_potential - potential  # progress toward the target, m/s
                potential = new_potential
                joint_excess /= 10.0
                reward -= speed_coef * joint_excess * joint_excess + limit_penalty * at_limit
                if elements:
                    body_excess = 0.0
                    for e in elements:
                        ex, ey, ez = states[e][6]
                        speed = math.sqrt(ex * ex + ey * ey + ez * ez)
                        if speed > body_limit:
                            body_excess += speed - body_limit
                    body_excess /= 10.0
                    reward -= floor_penalty * sum(flags)  # this step's contacts
                    reward -= speed_coef * body_excess * body_excess
                    reward -= energy_coef * sum(effort)
                total += reward
                if not alive or steps >= steps_cap:
                    break
            first = False
            if record:
                trajectory.append(obs.copy())

            # ---- act
            joint_pos = clipped[8:8 + 2 * n_act:2]
            action = controller(obs)
            out = action.tolist() if isinstance(action, np.ndarray) else list(action)
            if len(out) != n_act or not math.isfinite(sum(out)):
                raise self._bad_action(action, steps)
            torque = motor_torques(out, scale, joint_pos, null_torque)
            if elements:
                effort = ([abs(a) * k for a, k in zip(out, scale, strict=True)]
                          if energy_from_output else [abs(t) for t in torque])
            set_torques(uid, active, torque_mode, forces=torque, physicsClientId=c)
            step(physicsClientId=c)
            steps += 1

        if not math.isfinite(total):
            raise SimulationError(f"{self.body.robot}: the episode return is {total}")
        if record:
            trajectory.append(obs.copy())
        return self._ended(total, steps, trajectory, rules, r, z, pitch, tested)
