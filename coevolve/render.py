"""Seeing the robots: side-view pictures of bodies and videos of episodes, with no display.

    python -m coevolve.render <run dir> [--episodes N] [--seed N | --final] [--size WxH]
                              [--steps N] [--every K] [--out DIR]
    python -m coevolve.render <run dir | robot> --default

Everything is drawn by PyBullet's software renderer (ER_TINY_RENDERER) in DIRECT mode: no display,
no GPU. An episode is rendered by running the very episode evolution runs: the run's config gives
the `EvaluatorSpec` evolution gives its workers, an `Evaluator` built from it runs the
`EpisodeTask` of the chosen seeds, and the camera is only a `Simulator.run(on_step=...)` hook that
reads the state between steps. The return printed is therefore the one evolution computed: the mean
of the three post-evaluation episodes of the best individual equals `best.npz["post_eval"]`.

Outputs (in `<run dir>/render/` unless `--out`): `body.png` (the best body, standing),
`episode.gif` and `episode.mp4` (through the system's ffmpeg, else imageio-ffmpeg's own); with
`--episodes N > 1` also `episode_1.gif` ... `episode_<N-1>.gif` (and `.mp4`); with `--default`
only `body_default.png` (given a robot name instead of a run directory: `<robot>_default.png`, in
the current directory unless `--out`).
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import math
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path
from typing import Any

import numpy as np

from coevolve import numerics, robots, rundir
from coevolve.body import Body
from coevolve.evolution.engine import EvolutionSettings, Individual, evaluator_spec
from coevolve.evolution.evaluation import EpisodeTask, Evaluator, EvaluatorSpec
from coevolve.evolution.seeds import Purpose, seed_for
from coevolve.world import Ending, Simulator
from coevolve.world.physics import pb

DEFAULT_SIZE = (480, 320)
DEFAULT_EVERY = 2  # render every 2nd step: 2 x 16.5 ms = 33 ms a frame, ~30 frames per second

# colours (RGBA): torso, the right / back limbs, the left / front limbs; sky gradient top->bottom
TORSO = (0.90, 0.45, 0.15, 1.0)
LIMB = (0.20, 0.32, 0.55, 1.0)
LIMB_OTHER = (0.45, 0.62, 0.85, 1.0)
SKY_TOP = np.array([196.0, 214.0, 232.0])
SKY_BOTTOM = np.array([238.0, 242.0, 247.0])
GROUND_A = np.array([214.0, 210.0, 200.0])
GROUND_B = np.array([186.0, 182.0, 172.0])
SQUARE = 0.5  # metres: the ground's checker
SHADOW_WIDTH = 0.15  # metres: half width (in y) of the shadow strip under each part
LIGHT = {"lightDirection": [0.4, -0.8, 1.0], "lightColor": [1.0, 1.0, 1.0],
         "lightAmbientCoeff": 0.55, "lightDiffuseCoeff": 0.55, "lightSpecularCoeff": 0.05,
         "shadow": 0}
FOV = 30.0  # degrees, vertical: narrow, so the side view is nearly orthographic
PITCH = 8.0  # degrees the camera looks down on episodes
BODY_PITCH = 4.0  # and on body pictures


class RenderError(RuntimeError):
    """A run directory (or request) that cannot be rendered."""


# ------------------------------------------------------------------------------------ a run
@dataclass(frozen=True)
class Run:
    """What rendering needs from a run directory (docs/run-directory.md)."""

    dir: Path
    settings: EvolutionSettings
    best: Individual  # best.npz: the best individual by post-evaluation
    final_returns: tuple[float, ...] | None  # final.json's re-test returns, when finished

    @property
    def spec(self) -> EvaluatorSpec:
        """The worker spec evolution builds (`Evolution.run`): the same simulator and brain."""
        return evaluator_spec(self.settings, camera=True)


@contextlib.contextmanager
def _reading() -> Iterator[None]:
    """A run-directory file that breaks the contract is a RenderError (its one-line message)."""
    try:
        yield
    except rundir.RunDirError as err:
        raise RenderError(str(err)) from None


def run_config(run_dir: Path) -> dict[str, Any]:
    """The run's resolved config: provenance.json's copy, else .hydra/config.yaml."""
    with _reading():
        cfg = rundir.run_config(run_dir)
    if cfg is None:
        raise RenderError(f"{run_dir}: no config (neither {rundir.PROVENANCE} nor "
                          f"{rundir.CONFIG}); is it a coevolve run directory?")
    return cfg


def run_settings(run_dir: Path) -> EvolutionSettings:
    """The run's EvolutionSettings, with the squash its bodies were built with (best_body.json)."""
    from coevolve.config import settings_from

    settings = settings_from(run_config(run_dir))
    with _reading():
        squash = (rundir.read_best_body(run_dir) or {}).get("squash")
    if squash and squash != settings.squash:  # pre_evolved: the source run's squash
        settings = dataclasses.replace(settings, squash=squash)
    return settings


def load_run(run_dir: str | Path) -> Run:
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise RenderError(f"{run_dir}: no such run directory")
    settings = run_settings(run_dir)
    with _reading():
        best, final = rundir.read_best(run_dir), rundir.read_final(run_dir)
    if best is None:
        raise RenderError(f"{run_dir}: no {rundir.BEST} yet (the run has not finished a "
                          "generation)")
    returns = tuple(final["returns"]) if final is not None else None
    return Run(run_dir, settings, Individual.from_arrays(best), returns)


def part_spans(client: int, uid: int) -> list[tuple[float, float, float]]:
    """(x min, x max, z min) of each part of the body that has a shape."""
    spans = []
    for j in range(-1, pb.getNumJoints(uid, physicsClientId=client)):
        a, b = pb.getAABB(uid, j, physicsClientId=client)
        if b[0] - a[0] > 1e-9 or b[2] - a[2] > 1e-9:
            spans.append((a[0], b[0], a[2]))
    return spans


def body_extent(client: int, uid: int) -> tuple[float, float, float, float]:
    """(x min, x max, z min, z max) of the body's collision shapes."""
    lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
    for j in range(-1, pb.getNumJoints(uid, physicsClientId=client)):
        a, b = (np.array(v) for v in pb.getAABB(uid, j, physicsClientId=client))
        if np.any(b - a > 1e-9):  # links without a shape have an empty box
            lo, hi = np.minimum(lo, a), np.maximum(hi, b)
    if not np.all(np.isfinite(lo)):
        raise RenderError("the body has no shapes to look at")
    return float(lo[0]), float(hi[0]), float(lo[2]), float(hi[2])


def lift(client: int, uid: int, plane: int) -> float:
    """Height of the body's lowest point above the plane (exact, unlike the padded AABB)."""
    points = pb.getClosestPoints(uid, plane, 100.0, physicsClientId=client)
    return max(0.0, min((p[8] for p in points), default=0.0))


class Camera:
    """A side view: the camera on -y looks along +y, PITCH degrees down, at height `z`, showing
    `view_height` metres of the robot's plane (y = 0); it moves in x only (`shoot(x=...)`).

    PyBullet draws the robot only (`prepare` hides the world's plane: the software renderer's
    default drawing of it costs ten times the robot); the sky and a checkered ground (0.5 m
    squares, at height `ground`) are painted where it drew nothing, by casting each pixel's ray
    onto the ground."""

    def __init__(self, width: int, height: int, z: float, view_height: float,
                 pitch: float = PITCH, ground: float = 0.0) -> None:
        self.width, self.height, self.z, self.view_height = width, height, z, view_height
        self.ground = ground  # height of the painted ground (the world's plane is at 0)
        tan = math.tan(math.radians(FOV) / 2.0)
        self.distance = view_height / 2.0 / tan
        p = math.radians(pitch)
        self._eye = np.array([0.0, -self.distance * math.cos(p), z + self.distance * math.sin(p)])
        self._proj = pb.computeProjectionMatrixFOV(FOV, width / height, 0.05,
                                                   4.0 * self.distance + 50.0)
        # each pixel's ray: forward + u * right + v * up
        u = (2.0 * (np.arange(width) + 0.5) / width - 1.0) * tan * width / height
        v = (1.0 - 2.0 * (np.arange(height) + 0.5) / height) * tan
        uu, vv = np.meshgrid(u, v)
        dz = -math.sin(p) + vv * math.cos(p)
        above = self._eye[2] - ground
        hit = (dz < -1e-6) & (above > 0)
        t = np.where(hit, -above / np.where(hit, dz, -1.0), 0.0)
        self._hit = np.flatnonzero(hit)
        th = t.ravel()[self._hit]
        self._gx = (th * uu.ravel()[self._hit])  # ground x relative to the camera
        self._gy = self._eye[1] + th * (math.cos(p) + vv.ravel()[self._hit] * math.sin(p))
        f_px = height / 2.0 / tan  # pixels per unit of v
        footprint = th * th / (max(above, 1e-6) * f_px)  # metres of ground a pixel spans
        # far away the squares fade to their mean (no moire) and into the haze of the horizon
        contrast = np.clip(1.5 - footprint / (0.5 * SQUARE), 0.0, 1.0)[:, None]
        haze = np.clip(th / (60.0 * SQUARE), 0.0, 0.8)[:, None]
        mid = (GROUND_A + GROUND_B) / 2.0

        def shade(c: np.ndarray) -> np.ndarray:
            return ((mid + (c - mid) * contrast) * (1.0 - haze) + SKY_BOTTOM * haze)

        self._light, self._dark = shade(GROUND_A).astype(np.uint8), shade(GROUND_B).astype(np.uint8)
        self._row = np.floor(self._gy / SQUARE).astype(np.int64)
        self._near = np.flatnonzero(np.abs(self._gy) < SHADOW_WIDTH)
        self._soft = 0.45 * (1.0 - np.abs(self._gy[self._near]) / SHADOW_WIDTH)
        ramp = np.linspace(0.0, 1.0, height)[:, None, None]
        sky = SKY_TOP * (1.0 - ramp) + SKY_BOTTOM * ramp  # (height, 1, 3)
        self._sky = np.broadcast_to(sky, (height, width, 3)).reshape(-1, 3).astype(np.uint8)

    def backdrop(self, x: float, shadows: Sequence[tuple[float, float, float]] = ()) -> np.ndarray:
        """Sky and ground, (height * width, 3) uint8, for the camera at `x`; `shadows` are
        (x min, x max, height above ground) of the body's parts, darkening a strip of ground
        under each (the light is overhead: a cue to which parts touch the ground)."""
        odd = (np.floor((self._gx + x) / SQUARE).astype(np.int64) + self._row) & 1
        ground = np.where(odd[:, None] == 1, self._light, self._dark)
        if shadows:
            gx = self._gx[self._near] + x
            dark = np.zeros(gx.size)
            for x0, x1, z in shadows:
                weight = math.exp(-max(z - self.ground, 0.0) / 0.25)
                if weight > 0.02:
                    inside = (gx >= x0) & (gx <= x1)
                    np.maximum(dark, inside * (self._soft * weight), out=dark)
            part = ground[self._near]
            ground[self._near] = (part * (1.0 - dark)[:, None]).astype(np.uint8)
        out = self._sky.copy()
        out[self._hit] = ground
        return out

    def shoot(self, client: int, x: float, robot_uid: int | None = None,
              mask: bool = False) -> tuple[np.ndarray, np.ndarray | None]:
        """An RGB image (height, width, 3) of uint8 with the camera at `x` (the robot's shadow
        drawn when `robot_uid` is given), and with `mask` the mask of the robot's pixels."""
        w, h = self.width, self.height
        eye = [x, float(self._eye[1]), float(self._eye[2])]
        view = pb.computeViewMatrix(eye, [x, 0.0, self.z], [0.0, 0.0, 1.0])
        _, _, rgba, _, seg = pb.getCameraImage(w, h, view, self._proj,
                                               renderer=pb.ER_TINY_RENDERER,
                                               physicsClientId=client, **LIGHT)
        rgb = np.asarray(rgba, dtype=np.uint8).reshape(h * w, 4)[:, :3]
        seg = np.asarray(seg).reshape(h * w)
        shadows = () if robot_uid is None else part_spans(client, robot_uid)
        rgb = np.where((seg < 0)[:, None], self.backdrop(x, shadows), rgb)
        pixels = None
        if mask and robot_uid is not None:
            pixels = (seg & ((1 << 24) - 1)).reshape(h, w) == robot_uid
        return rgb.reshape(h, w, 3), pixels


def fit(extent: tuple[float, float, float, float], size: tuple[int, int], margin: float,
        headroom: float = 0.1, min_height: float = 0.0) -> tuple[float, float]:
    """(camera height z, view height) showing the extent and the ground under it: 12 % of the
    view below the ground line, at least `headroom` of it above the top, `margin` times the
    width."""
    x0, x1, z0, z1 = extent
    z0 = min(z0, 0.0)
    view = max((z1 - z0) / (0.88 - headroom), (x1 - x0) / (size[0] / size[1]) * margin,
               min_height)
    return z0 - 0.12 * view + view / 2.0, view


def prepare(client: int, uid: int, plane: int | None, two_tone: bool = True) -> None:
    """Paint the body and hide the world's plane from the camera (visual only: neither changes
    the physics). Torso orange, limbs dark blue; with `two_tone` the walker's left leg, the
    cheetah's front leg and the chain's front half light blue."""
    n = pb.getNumJoints(uid, physicsClientId=client)
    names = [pb.getJointInfo(uid, j, physicsClientId=client)[12].decode() for j in range(n)]
    left = any(name.endswith("_left") for name in names)
    for j, name in [(-1, ""), *enumerate(names)]:
        other = name.endswith("_left") if left else name.startswith("f")
        rgba = TORSO if name == "torso" else LIMB_OTHER if other and two_tone else LIMB
        pb.changeVisualShape(uid, j, rgbaColor=rgba, physicsClientId=client)
    if plane is not None:
        pb.changeVisualShape(plane, -1, rgbaColor=[1.0, 1.0, 1.0, 0.0], physicsClientId=client)


# ----------------------------------------------------------------------------------- bodies
def parse_size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"size {text!r}: expected WIDTHxHEIGHT, e.g. 480x320") \
            from None
    if not (16 <= w <= 4096 and 16 <= h <= 4096):
        raise argparse.ArgumentTypeError(f"size {text!r}: width and height must be 16..4096")
    return w, h


def render_bodies(items: Sequence[tuple[Body, np.ndarray | Sequence[float]]],
                  size: tuple[int, int] = DEFAULT_SIZE, margin: float = 1.2) -> list[np.ndarray]:
    """Side views of (body, genes) as built (joints at 0), the ground drawn under each body's
    lowest point (bodies start lifted), all at one scale.

    The scale fits the largest body, so that sizes compare across the pictures; each picture is
    centred on its own body. Both sides' limbs have one colour (standing, they coincide).
    """
    if not items:
        return []
    sims: dict[int, Simulator] = {}
    try:
        for body, _ in items:
            if id(body) not in sims:
                sims[id(body)] = Simulator(body, task=robots.robot(body.robot).task)
        extents, lifts = [], []
        for body, genes in items:
            sim = sims[id(body)]
            robot, _ = sim.build(genes)
            extents.append(body_extent(sim.client, robot.uid))
            lifts.append(lift(sim.client, robot.uid, robot.plane))
        # the ground is painted under each body's lowest point (bodies start lifted)
        half = max(max(e[1] - e[0] for e in extents) / 2.0, 1e-3)
        tallest = max(e[3] - h for e, h in zip(extents, lifts, strict=True))
        z, view = fit((-half, half, 0.0, tallest), size, margin, headroom=0.14)
        images = []
        for (body, genes), e, h in zip(items, extents, lifts, strict=True):
            sim = sims[id(body)]
            robot, _ = sim.build(genes)
            prepare(sim.client, robot.uid, robot.plane, two_tone=False)
            camera = Camera(*size, z + h, view, pitch=BODY_PITCH, ground=h)
            images.append(camera.shoot(sim.client, (e[0] + e[1]) / 2.0, robot.uid)[0])
        return images
    finally:
        for sim in sims.values():
            sim.close()


def run_body(run_dir: str | Path) -> Body:
    """The body builder of a run: its robot, squash and variation ranges."""
    s = run_settings(Path(run_dir))
    return robots.make_body(s.robot, s.squash, **dict(s.body_options))


# --------------------------------------------------------------------------------- episodes
@dataclass
class Rendered:
    """One rendered episode: its return and length as evolution computes them, and its frames."""

    ret: float
    steps: int
    frames: list[np.ndarray]
    frame_seconds: float  # simulated time between frames
    masks: list[np.ndarray] | None = None  # robot pixels per frame, when asked for
    end: Ending = Ending()  # why the episode ended


@contextlib.contextmanager
def _watching(sim: Simulator, on_start: Callable[[Any], Callable[[int], None]] | None,
              max_steps: int | None) -> Iterator[None]:
    """Within the block, this simulator's episodes run `Simulator.run` itself with an `on_step`
    hook (made by `on_start(start)` for each episode) and an optional step limit."""

    def run(start, controller, limit=None, record=False):
        hook = None if on_start is None else on_start(start)
        return Simulator.run(sim, start, controller, limit if max_steps is None else max_steps,
                             record, on_step=hook)

    sim.run = run  # type: ignore[method-assign]
    try:
        yield
    finally:
        del sim.run


def render_episode(evaluator: Evaluator, run: Run, episode_seed: np.random.SeedSequence,
                   noise_seed: np.random.SeedSequence, size: tuple[int, int] = DEFAULT_SIZE,
                   every: int | None = DEFAULT_EVERY, max_steps: int | None = None,
                   masks: bool = False) -> Rendered:
    """Run the episode task of `run`'s best individual with these seeds through `evaluator`
    (as evolution does), drawing the start and every `every`-th step (None: no pictures); the
    camera follows the mean x of the body's links."""
    if every is not None and every < 1:
        raise ValueError(f"every = {every}: must be >= 1")
    sim = evaluator.sim
    c = sim.client
    frames: list[np.ndarray] = []
    robot_masks: list[np.ndarray] = []

    def on_start(start) -> Callable[[int], None]:
        uid, plane, links = start.robot.uid, start.robot.plane, start.robot.links
        prepare(c, uid, plane)
        camera = Camera(*size, *fit(body_extent(c, uid), size, 1.6, headroom=0.3, min_height=1.0))

        def on_step(n: int) -> None:
            if n % every:
                return
            states = pb.getLinkStates(uid, links, computeForwardKinematics=1,
                                      physicsClientId=c)
            x = sum(s[0][0] for s in states) / len(states)
            rgb, mask = camera.shoot(c, x, uid, masks)
            frames.append(rgb)
            if mask is not None:
                robot_masks.append(mask)

        return on_step

    task = EpisodeTask(run.best.brain, run.best.body, run.best.mean, run.best.std, episode_seed,
                       noise_seed)
    with _watching(sim, None if every is None else on_start, max_steps):
        outcome = evaluator(task)
    return Rendered(outcome.ret, outcome.steps, frames, (every or 1) * sim.settings.timestep,
                    robot_masks if masks else None, outcome.end)


# ---------------------------------------------------------------------------------- writing
def gif_durations(n: int, frame_seconds: float) -> list[int]:
    """Per-frame GIF durations (ms, multiples of 10: GIF counts centiseconds) whose running sum
    follows simulated time, so the animation plays in real time."""
    ends = [round((i + 1) * frame_seconds * 100) for i in range(n)]
    starts = [0, *ends[:-1]]
    return [max(1, e - s) * 10 for s, e in zip(starts, ends, strict=True)]


def save_png(image: np.ndarray, path: Path) -> Path:
    from PIL import Image

    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(image).save(path, optimize=True)
    return path


def save_gif(frames: Sequence[np.ndarray], path: Path, frame_seconds: float) -> Path:
    from PIL import Image

    if not frames:
        raise RenderError("no frames to write (the episode ended before its first frame)")
    path.parent.mkdir(parents=True, exist_ok=True)
    images = [Image.fromarray(f) for f in frames]
    # one palette for the whole animation (from its first, middle and last frames): the colours
    # do not flicker and encoding is fast
    sample = np.concatenate([frames[0], frames[len(frames) // 2], frames[-1]], axis=0)
    palette = Image.fromarray(sample).quantize(colors=255, method=Image.Quantize.MEDIANCUT)
    quantised = [im.quantize(palette=palette, dither=Image.Dither.NONE) for im in images]
    quantised[0].save(path, save_all=True, append_images=quantised[1:], loop=0,
                      duration=gif_durations(len(frames), frame_seconds), disposal=1,
                      optimize=False)
    return path


def ffmpeg_exe() -> str | None:
    """The ffmpeg to encode with: the system's when on PATH (the user's own build, codecs and
    updates), else the one imageio-ffmpeg ships in its wheel, so MP4 works on a fresh machine."""
    system = shutil.which("ffmpeg")
    if system is not None:
        return system
    import imageio_ffmpeg

    try:
        return imageio_ffmpeg.get_ffmpeg_exe()
    except RuntimeError:  # no binary for this platform in the wheel
        return None


def save_mp4(frames: Sequence[np.ndarray], path: Path, frame_seconds: float,
             ffmpeg: str | None = None) -> Path | None:
    """H.264 MP4 through ffmpeg (`ffmpeg_exe()` unless given); None, saying why, when there is
    no ffmpeg or it fails (the GIF is written regardless)."""
    ffmpeg = ffmpeg or ffmpeg_exe()
    if not frames:
        return None
    if ffmpeg is None:
        print("render: no ffmpeg (neither on PATH nor from imageio-ffmpeg): no MP4",
              file=sys.stderr)
        return None
    h, w = frames[0].shape[:2]
    rate = Fraction(1.0 / frame_seconds).limit_denominator(1000)
    path.parent.mkdir(parents=True, exist_ok=True)
    cmd = [ffmpeg, "-y", "-loglevel", "error", "-f", "rawvideo", "-pix_fmt", "rgb24",
           "-s", f"{w}x{h}", "-framerate", f"{rate.numerator}/{rate.denominator}", "-i", "-",
           "-vf", "pad=ceil(iw/2)*2:ceil(ih/2)*2", "-c:v", "libx264", "-pix_fmt", "yuv420p",
           "-movflags", "+faststart", str(path)]
    with tempfile.TemporaryFile() as err:
        proc = subprocess.run(cmd, input=b"".join(f.tobytes() for f in frames), stderr=err,
                              check=False)
        if proc.returncode != 0:
            err.seek(0)
            print(f"render: ffmpeg failed ({proc.returncode}): {err.read().decode()[-500:]}",
                  file=sys.stderr)
            return None
    return path


# -------------------------------------------------------------------------------------- CLI
def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m coevolve.render",
        description="Render a run's best body (PNG) and episodes of its best individual "
        "(GIF and MP4), headless. The episodes are evolution's own: "
        "by default the post-evaluation episodes, whose mean return equals best.npz's post_eval.")
    p.add_argument("run", metavar="RUN_DIR",
                   help="a run directory (with --default also a robot name: "
                   + ", ".join(robots.names()) + ")")
    p.add_argument("--episodes", type=int, default=1,
                   help="episodes to render (default: %(default)s); the post-evaluation episodes "
                   "0..N-1 unless --seed or --final")
    which = p.add_mutually_exclusive_group()
    which.add_argument("--seed", type=int, default=None,
                       help="render other episodes: episode e has world seed SeedSequence([SEED, "
                       "e]) and action-noise seed SeedSequence([SEED, e, 1])")
    which.add_argument("--final", action="store_true",
                       help="render the final re-test episodes (compared with final.json)")
    p.add_argument("--size", type=parse_size, default=DEFAULT_SIZE, metavar="WxH",
                   help=f"image size in pixels (default: {DEFAULT_SIZE[0]}x{DEFAULT_SIZE[1]})")
    p.add_argument("--steps", type=int, default=None,
                   help="stop episodes after this many steps (returns are then not comparable)")
    p.add_argument("--every", type=int, default=DEFAULT_EVERY,
                   help="draw every K-th step (default: %(default)s, ~30 frames per second); "
                   "frames last K x 16.5 ms, so playback is real time")
    p.add_argument("--out", default=None, help="output directory (default: RUN_DIR/render)")
    p.add_argument("--default", action="store_true",
                   help="only draw the hand-designed body of the run's robot (body_default.png; "
                   "for a robot name, <robot>_default.png)")
    p.add_argument("--no-video", action="store_true",
                   help="compute and print the returns, write no GIF/MP4")
    return p


def _seeds(args: argparse.Namespace, run: Run) -> list[tuple[str, np.random.SeedSequence,
                                                              np.random.SeedSequence]]:
    s = run.settings.stream
    if args.seed is not None:
        return [(f"world seed SeedSequence([{args.seed}, {e}]), noise seed "
                 f"SeedSequence([{args.seed}, {e}, 1])",
                 np.random.SeedSequence([args.seed, e]),
                 np.random.SeedSequence([args.seed, e, 1])) for e in range(args.episodes)]
    purpose, name = ((Purpose.FINAL_TEST, "final re-test") if args.final
                     else (Purpose.POST_EVAL, "post-evaluation"))
    return [(f"{name} episode {e}: seeds seed_for({list(s)}, {purpose.name}, {e}[, 1])",
             seed_for(s, purpose, e), seed_for(s, purpose, e, 1)) for e in range(args.episodes)]


def _default(args: argparse.Namespace) -> int:
    target = Path(args.run)
    if target.is_dir():
        body = run_body(target)
        path = (Path(args.out) if args.out else target / "render") / "body_default.png"
    elif args.run in robots.ROBOTS:
        body = robots.make_body(args.run)
        path = Path(args.out or ".") / f"{args.run}_default.png"
    else:
        raise RenderError(f"{args.run}: neither a run directory nor a robot "
                          f"({', '.join(robots.names())})")
    path = save_png(render_bodies([(body, body.zeros())], args.size)[0], path)
    print(f"render: {body.robot} hand-designed body -> {path}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    args = parser().parse_args(argv)
    if args.episodes < 1 or (args.steps is not None and args.steps < 1) or args.every < 1:
        print("render: --episodes, --steps and --every must be >= 1", file=sys.stderr)
        return 2
    try:
        if args.default:
            return _default(args)
        return _render(args)
    except RenderError as err:
        print(f"render: {err}", file=sys.stderr)
        return 2


def _render(args: argparse.Namespace) -> int:
    run = load_run(args.run)
    if args.seed is None:
        n, what = ((run.settings.final_episodes, "final re-test") if args.final
                   else (run.settings.post_eval_episodes, "post-evaluation"))
        if args.episodes > n:
            raise RenderError(f"--episodes {args.episodes}: the run has {n} {what} episodes; "
                              "--seed N renders any number of other episodes")
    out = Path(args.out) if args.out else run.dir / "render"
    s = run.settings
    print(f"render: {run.dir}: {s.robot} {s.condition} seed {s.seed}, best individual of "
          f"generation {run.best.generation} (post-evaluation {run.best.post_eval!r})")
    t0 = time.perf_counter()
    body = robots.make_body(s.robot, s.squash, **dict(s.body_options))
    body_png = save_png(render_bodies([(body, run.best.body)], args.size)[0], out / "body.png")
    print(f"render: best body -> {body_png} ({time.perf_counter() - t0:.2f} s)")

    evaluator = Evaluator(run.spec)
    returns = []
    try:
        for e, (what, world, noise) in enumerate(_seeds(args, run)):
            t0 = time.perf_counter()
            every = None if args.no_video else args.every
            r = render_episode(evaluator, run, world, noise, args.size, every, args.steps)
            returns.append(r.ret)
            line = (f"render: episode {e} ({what}): return {r.ret!r} over {r.steps} steps, "
                    f"ended by {r.end} "
                    f"({time.perf_counter() - t0:.1f} s, {len(r.frames)} frames")
            if not args.no_video:
                name = "episode" if e == 0 else f"episode_{e}"
                gif = save_gif(r.frames, out / f"{name}.gif", r.frame_seconds)
                mp4 = save_mp4(r.frames, out / f"{name}.mp4", r.frame_seconds)
                line += f") -> {gif}" + (f", {mp4}" if mp4 else "")
            else:
                line += ")"
            print(line)
    finally:
        evaluator.close()
    return _compare(args, run, returns)


def _compare(args: argparse.Namespace, run: Run, returns: list[float]) -> int:
    """Print the returns against the stored ones; 1 if they should match and don't."""
    if args.steps is not None:
        print(f"render: episodes cut at {args.steps} steps: not comparable with stored returns")
        return 0
    if args.seed is not None:
        return 0
    if args.final:
        if run.final_returns is None:
            print("render: no final.json (unfinished run): nothing to compare with")
            return 0
        stored = list(run.final_returns[:len(returns)])
        same = returns == stored
        print(f"render: final re-test returns {returns} vs final.json {stored}: "
              + ("equal" if same else "DIFFERENT"))
        return 0 if same else 1
    n = run.settings.post_eval_episodes
    if len(returns) < n:
        print(f"render: stored post_eval {run.best.post_eval!r} is the mean of {n} episodes; "
              f"--episodes {n} renders them all and compares")
        return 0
    mean = float(np.mean(returns[:n]))
    same = mean == run.best.post_eval
    print(f"render: mean of the {n} post-evaluation episodes {mean!r} vs best.npz post_eval "
          f"{run.best.post_eval!r}: " + ("equal" if same else "DIFFERENT"))
    if not same:
        print("render: the episodes do not reproduce the run: was it made by another version "
              "of the code (provenance.json git)?", file=sys.stderr)
    return 0 if same else 1


if __name__ == "__main__":
    numerics.ensure_pinned()  # the episodes must be computed as evolution computed them
    sys.exit(main())
