"""Simulation speed: both episode loops against the bare PyBullet loop of the same robot.

The compiled loop (`world.loop=compiled`, the default), the Python loop (`world.loop=python`,
the reference: what every run did before issue 18) and the bare loop all start from the same
built and perturbed body and apply the same torque sequence; the bare loop makes only the
torque call and `stepSimulation`. The three alternate episode by episode, so a slow phase of the
shared machine falls on all alike. Body rebuild time and the memory growth over 100,000
rebuilds and 100,000 restarts of the same body (chain13, the most links) are measured too.
Times are CPU seconds of this (single-threaded) process, so other processes on the shared cores
slow no loop down on paper; on a quiet machine they equal wall seconds.
"""

from __future__ import annotations

import resource
import statistics
import time
from collections.abc import Iterator
from contextlib import contextmanager

import numpy as np

from coevolve.robots import names, simulator
from coevolve.world import Simulator, WorldSettings
from coevolve.world.compiled import LOOPS
from coevolve.world.physics import pb

# steps per repeat: every robot's figure over a few seconds of physics
STEPS_PER_REPEAT = {"walker": 3000, "cheetah": 3000, "chain7": 2000, "chain13": 1000}
REBUILDS = 100_000  # memory must stay flat over this many (default: 5,000; --long: 100,000)
CLOCK = time.process_time


def _rss_mb() -> float:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * resource.getpagesize() / 2**20


@contextmanager
def simulators(robot: str) -> Iterator[dict[str, Simulator]]:
    """One Simulator per loop, as evolution's workers make them (no camera)."""
    sims = {loop: simulator(robot, WorldSettings(loop=loop), camera=False) for loop in LOOPS}
    try:
        missing = [loop for loop, sim in sims.items() if sim.loop != loop]
        if missing:
            raise RuntimeError(f"the {', '.join(missing)} loop cannot run here (see the log)")
        yield sims
    finally:
        for sim in sims.values():
            sim.close()


def bare_seconds(sim: Simulator, torques: list[list[float]], seed: object,
                 genes: np.ndarray | None = None) -> float:
    """CPU seconds of the bare loop (the torque call and `stepSimulation` only) applying
    `torques` from the start of the episode `seed` of the body `genes` (default: zeros)."""
    start = sim.reset(sim.body.zeros() if genes is None else genes, seed)
    uid, active, c = start.robot.uid, start.robot.active, sim.client
    t0 = CLOCK()
    for torque in torques:
        pb.setJointMotorControlArray(uid, active, pb.TORQUE_CONTROL, forces=torque,
                                     physicsClientId=c)
        pb.stepSimulation(physicsClientId=c)
    return CLOCK() - t0


def loop_seconds(sims: dict[str, Simulator], steps: int, rng: np.random.Generator,
                 tag: int = 0) -> tuple[int, dict[str, float]]:
    """(steps, CPU s of each loop and of "bare") over episodes of random actions until `steps`
    are done: each episode runs in every loop from the same start, then its torques again in
    the bare loop."""
    sim = next(iter(sims.values()))
    genes = sim.body.zeros()
    seconds = dict.fromkeys([*sims, "bare"], 0.0)
    done = episode = 0
    while done < steps:
        seed = (tag, episode)
        actions = rng.uniform(-1, 1, (sim.settings.max_steps, sim.n_actions))
        lengths = set()
        for loop, s in sims.items():
            feed = iter(actions)
            start = s.reset(genes, seed)
            t0 = CLOCK()
            result = s.run(start, lambda _obs, feed=feed: next(feed))
            seconds[loop] += CLOCK() - t0
            lengths.add(result.steps)
        assert len(lengths) == 1, f"the loops ran episodes of different lengths: {lengths}"
        n = lengths.pop()
        torques = (np.clip(actions[:n], -1, 1) * sim.torque_scale).tolist()
        seconds["bare"] += bare_seconds(sim, torques, seed)
        done += n
        episode += 1
    return done, seconds


def loop_speeds(sims: dict[str, Simulator], steps: int, repeats: int) -> dict[str, float]:
    """Medians over repeats: steps/s of each loop and the bare loop, each loop ÷ the bare."""
    rng = np.random.default_rng(0)
    rates: dict[str, list[float]] = {}
    for rep in range(repeats):
        done, seconds = loop_seconds(sims, steps, rng, rep)
        for name, s in seconds.items():
            rates.setdefault(name, []).append(done / s)
    out = {f"{name}_steps_per_s": statistics.median(r) for name, r in rates.items()}
    for loop in sims:
        out[f"{loop}_ratio"] = statistics.median(
            x / y for x, y in zip(rates[loop], rates["bare"], strict=True))
    return out


def _rebuild_ms(sim: Simulator, n: int, repeats: int) -> float:
    rng = np.random.default_rng(1)
    times = []
    for _ in range(repeats):
        genes = rng.normal(0, 0.5, (n, sim.body.n_genes))
        t0 = CLOCK()
        for g in genes:
            sim.build(g)
        times.append((CLOCK() - t0) / n * 1e3)
    return statistics.median(times)


def rebuild_rss_growth(robot: str, n: int, bodies: int = 1000) -> list[float]:
    """Resident memory growth (MB) after each fifth of `n` builds cycling through `bodies`
    random bodies (1: the same body every time, restarted), on the path evolution's workers
    take, counted from after 200 warm-up builds."""
    with simulator(robot, camera=False) as sim:
        rng = np.random.default_rng(2)
        genes = rng.normal(0, 0.5, (bodies, sim.body.n_genes))
        for i in range(200):
            sim.build(genes[i % bodies])
        before, growth = _rss_mb(), []
        for i in range(n):
            sim.build(genes[i % bodies])
            if (i + 1) % (n // 5) == 0:
                growth.append(round(_rss_mb() - before, 2))
    return growth


def run(quick: bool = False, long: bool = False) -> dict[str, float]:
    repeats = 3 if quick else 5
    figures: dict[str, float] = {}
    print("steps/s of each loop and of the bare loop; ratio = loop ÷ bare (medians of "
          f"{repeats} repeats); compiled is the default, python the reference")
    print(f"{'robot':8} {'compiled':>9} {'python':>9} {'bare':>9} {'ratio':>6} {'python':>7} "
          f"{'rebuild ms':>11}")
    for robot in names():
        with simulators(robot) as sims:
            speeds = loop_speeds(sims, STEPS_PER_REPEAT[robot], repeats)
            rebuild = _rebuild_ms(sims["compiled"], 50 if quick else 200, repeats)
        figures |= {f"env_steps_per_s_{robot}": round(speeds["compiled_steps_per_s"], 1),
                    f"env_steps_per_s_{robot}_python": round(speeds["python_steps_per_s"], 1),
                    f"bare_steps_per_s_{robot}": round(speeds["bare_steps_per_s"], 1),
                    f"env_step_ratio_{robot}": round(speeds["compiled_ratio"], 4),
                    f"env_step_ratio_{robot}_python": round(speeds["python_ratio"], 4),
                    f"rebuild_ms_{robot}": round(rebuild, 3)}
        print(f"{robot:8} {speeds['compiled_steps_per_s']:9.0f} "
              f"{speeds['python_steps_per_s']:9.0f} {speeds['bare_steps_per_s']:9.0f} "
              f"{speeds['compiled_ratio']:6.3f} {speeds['python_ratio']:7.3f} {rebuild:11.2f}")
    n = 1000 if quick else REBUILDS if long else 5000
    for kind, bodies in (("rebuild", 1000), ("restart", 1)):
        growth = rebuild_rss_growth("chain13", n, bodies)
        figures |= {f"{kind}_rss_growth_mb": growth[-1], f"{kind}_rss_count": n,
                    **{f"{kind}_rss_growth_mb_at_{k}_fifths": g for k, g in enumerate(growth, 1)}}
        print(f"resident memory growth over {n} chain13 {kind}s (after 200), at each fifth: "
              + ", ".join(f"{g:.2f}" for g in growth) + " MB")
    return figures
