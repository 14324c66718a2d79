"""Simulation speed: our episode loop against the bare PyBullet loop of the same robot.

Both loops start from the same built and perturbed body and apply the same torque sequence; the
bare loop makes only the torque call and `stepSimulation`. Body rebuild time and the memory growth
over 100,000 rebuilds and 100,000 restarts of the same body (chain13, the most links) are
measured too. Times are CPU seconds of this (single-threaded) process, so other processes on the
shared cores slow neither loop down on paper; on a quiet machine they equal wall seconds.
"""

from __future__ import annotations

import os
import resource
import statistics
import time

import numpy as np
import pybullet as pb

from coevolve.robots import names, simulator
from coevolve.world import Simulator

STEPS_PER_REPEAT = 3000
REBUILDS = 100_000  # memory must stay flat over this many (COEVOLVE_BENCH_LONG=0: 5,000)
CLOCK = time.process_time


def _rss_mb() -> float:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * resource.getpagesize() / 2**20


def loop_seconds(sim: Simulator, steps: int, rng: np.random.Generator, tag: int = 0,
                 ) -> tuple[int, float, float]:
    """(steps, our CPU s, bare CPU s) over episodes of random actions until `steps` are done:
    each episode runs in our loop, then its torques again, from the same start, in the bare
    loop (the torque call and `stepSimulation` only)."""
    genes = sim.body.zeros()
    t_ours = t_bare = 0.0
    done = episode = 0
    while done < steps:
        seed = (tag, episode)
        actions = rng.uniform(-1, 1, (sim.settings.max_steps, sim.n_actions))
        feed = iter(actions)
        start = sim.reset(genes, seed)
        t0 = CLOCK()
        result = sim.run(start, lambda _obs, feed=feed: next(feed))
        t_ours += CLOCK() - t0
        torques = (np.clip(actions[: result.steps], -1, 1) * sim.torque_scale).tolist()
        start = sim.reset(genes, seed)
        uid, active, c = start.robot.uid, start.robot.active, sim.client
        t0 = CLOCK()
        for torque in torques:
            pb.setJointMotorControlArray(uid, active, pb.TORQUE_CONTROL, forces=torque,
                                         physicsClientId=c)
            pb.stepSimulation(physicsClientId=c)
        t_bare += CLOCK() - t0
        done += result.steps
        episode += 1
    return done, t_ours, t_bare


def loop_speeds(sim: Simulator, repeats: int) -> tuple[float, float, float]:
    """Median over repeats of (our steps/s, bare steps/s, their ratio) over the same episodes."""
    rng = np.random.default_rng(0)
    ours, bare = [], []
    for rep in range(repeats):
        steps, t_ours, t_bare = loop_seconds(sim, STEPS_PER_REPEAT, rng, rep)
        ours.append(steps / t_ours)
        bare.append(steps / t_bare)
    o, b = statistics.median(ours), statistics.median(bare)
    return o, b, statistics.median(x / y for x, y in zip(ours, bare, strict=True))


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


def run(quick: bool = False) -> dict[str, float]:
    repeats = 3 if quick else 7
    figures: dict[str, float] = {}
    print(f"{'robot':8} {'ours steps/s':>13} {'bare steps/s':>13} {'ratio':>6} {'rebuild ms':>11}")
    for robot in names():
        with simulator(robot, camera=False) as sim:  # as evolution's workers run
            ours, bare, ratio = loop_speeds(sim, repeats)
            rebuild = _rebuild_ms(sim, 50 if quick else 200, repeats)
        figures |= {f"env_steps_per_s_{robot}": round(ours, 1),
                    f"bare_steps_per_s_{robot}": round(bare, 1),
                    f"env_step_ratio_{robot}": round(ratio, 4),
                    f"rebuild_ms_{robot}": round(rebuild, 3)}
        print(f"{robot:8} {ours:13.0f} {bare:13.0f} {ratio:6.3f} {rebuild:11.2f}")
    long = os.environ.get("COEVOLVE_BENCH_LONG", "1") != "0"
    n = 1000 if quick else REBUILDS if long else 5000
    for kind, bodies in (("rebuild", 1000), ("restart", 1)):
        growth = rebuild_rss_growth("chain13", n, bodies)
        figures |= {f"{kind}_rss_growth_mb": growth[-1], f"{kind}_rss_count": n,
                    **{f"{kind}_rss_growth_mb_at_{k}_fifths": g for k, g in enumerate(growth, 1)}}
        print(f"resident memory growth over {n} chain13 {kind}s (after 200), at each fifth: "
              + ", ".join(f"{g:.2f}" for g in growth) + " MB")
    return figures
