"""Results do not depend on the CPU (issue 9, item 9): the kernels a run computes with are pinned.

The machine cannot become another CPU, but the three run-time choices a CPU drives can be forced
the other way: OpenBLAS's core type (OPENBLAS_CORETYPE), numpy's SIMD loops
(NPY_DISABLE_CPU_FEATURES) and glibc's libm variants (GLIBC_TUNABLES hwcaps). Each one changes
results when nothing is pinned; a real run gives the same bytes under every one of them.
"""

from __future__ import annotations

import subprocess
import sys

import pytest
from helpers import ROOT, cli_env, generations, load_json, load_npz, output, without_wall_clock

from coevolve import numerics

pytestmark = pytest.mark.skipif(not numerics.X86, reason="the pins are for x86-64")

# what an older x86-64 CPU would make each library choose (downgrades only: they run anywhere)
OTHER_CPUS = {
    "openblas-sandybridge": {"OPENBLAS_CORETYPE": "Sandybridge"},
    "openblas-prescott": {"OPENBLAS_CORETYPE": "Prescott"},
    "numpy-no-avx512": {"NPY_DISABLE_CPU_FEATURES": "X86_V4 AVX512_ICL AVX512_SPR"},
    "glibc-no-fma": {"GLIBC_TUNABLES": "glibc.cpu.hwcaps=-AVX2,-FMA,-AVX512F"},
    "old-cpu": {"OPENBLAS_CORETYPE": "Prescott", "NPY_DISABLE_CPU_FEATURES": "X86_V3 X86_V4",
                "GLIBC_TUNABLES": "glibc.cpu.hwcaps=-AVX2,-FMA"},
}

# the kernels a run's numbers pass through: the network's products and tanh, the ES gradient
# (a vector-matrix product), libm
PROBE = """
import hashlib, math
import numpy as np
rng = np.random.default_rng(0)
w, x = rng.normal(size=(50, 23)), rng.normal(size=23)
u, eps = rng.normal(size=20), rng.normal(size=(20, 1500))
h = hashlib.sha256((u @ eps).tobytes())
for _ in range(200):
    x = np.tanh(w @ x)[:23] * 3.0
    h.update(x.tobytes())
h.update(np.array([math.sin(v) + math.atan2(v, 0.3) + math.exp(v) for v in x]).tobytes())
print(h.hexdigest())
"""


def _native(extra: dict[str, str]) -> dict[str, str]:
    return numerics.native_environ(cli_env()) | extra


def _probe(env: dict[str, str], pinned: bool) -> str:
    code = ("from coevolve import numerics; numerics.ensure_pinned()\n" if pinned else "") + PROBE
    return subprocess.run([sys.executable, "-c", code], env=env, cwd=ROOT, check=True,
                          capture_output=True, text=True).stdout.strip()


def test_the_cpus_choices_change_the_numbers_unless_pinned():
    native = _probe(_native({}), pinned=False)
    unpinned = {name: _probe(_native(extra), pinned=False) for name, extra in OTHER_CPUS.items()}
    assert unpinned["old-cpu"] != native  # on any CPU with FMA, AVX2 or AVX-512
    assert len({native, *unpinned.values()}) >= 3  # each library's choice matters on its own
    pinned = {_probe(_native(extra), pinned=True) for extra in [{}, *OTHER_CPUS.values()]}
    assert len(pinned) == 1


def test_pinned_environment_keeps_other_settings_and_is_idempotent():
    env = {"PATH": "/bin", "OPENBLAS_CORETYPE": "Haswell", "NPY_DISABLE_CPU_FEATURES": "X86_V4",
           "GLIBC_TUNABLES": "glibc.malloc.arena_max=2:glibc.cpu.hwcaps=-AVX512F"}
    pinned = numerics.pinned_environ(env)
    assert pinned["PATH"] == "/bin" and pinned["OPENBLAS_CORETYPE"] == numerics.BLAS_CORE
    assert "NPY_DISABLE_CPU_FEATURES" not in pinned  # numpy refuses it beside ENABLE
    tunables = pinned["GLIBC_TUNABLES"].split(":")
    assert tunables[0] == "glibc.malloc.arena_max=2"
    assert tunables[1].startswith("glibc.cpu.hwcaps=-AVX512F,") and "-FMA" in tunables[1]
    assert numerics.pinned_environ(pinned) == pinned and numerics.is_pinned(pinned)
    assert not numerics.is_pinned(env)


def test_this_suite_and_its_runs_compute_pinned():
    state = numerics.state()
    assert state["pinned"] and numerics.problems(state) == []
    assert {b["architecture"] for b in state["blas"]} == {numerics.BLAS_CORE}


def _cli_run(run_dir, extra: dict[str, str], workers: int,
             steps: int = 2500) -> subprocess.CompletedProcess[str]:
    cmd = [sys.executable, "-m", "coevolve", "robot=walker", "condition=coevolving",
           f"budget.steps={steps}", "es.pairs=5", f"evaluation.workers={workers}",
           f"hydra.run.dir={run_dir}"]
    return subprocess.run(cmd, cwd=ROOT, env=_native(extra), capture_output=True, text=True,
                          timeout=300)


@pytest.mark.slow
def test_a_run_gives_the_same_bytes_whatever_the_cpu_would_choose(tmp_path):
    results = {}
    for i, (name, extra) in enumerate({"native": {}, **OTHER_CPUS}.items()):
        run_dir = tmp_path / name
        done = _cli_run(run_dir, extra, workers=1 + i % 2)
        assert done.returncode == 0, output(done)[-2000:]
        best = load_npz(run_dir / "best.npz")
        results[name] = (without_wall_clock(generations(run_dir)),
                         (run_dir / "variation.csv").read_text(),
                         {k: v.tobytes() for k, v in best.items()},
                         load_json(run_dir / "final.json"))
        assert load_json(run_dir / "provenance.json")["numerics"]["pinned"] is True
    reference = results.pop("native")
    for name, got in results.items():
        assert got == reference, f"{name}: other rows than on this CPU's own kernels"


@pytest.mark.slow
def test_render_reproduces_a_run_whatever_the_cpu_would_choose(tmp_path):
    """Rendering re-runs evolution's episodes: it must compute under the same pin (long enough
    a run that its episodes diverge when computed on this CPU's own kernels)."""
    run_dir = tmp_path / "run"
    done = _cli_run(run_dir, {}, workers=1, steps=20000)
    assert done.returncode == 0, output(done)[-2000:]
    render = ["-m", "coevolve.render", str(run_dir), "--episodes", "3", "--no-video", "--out",
              str(tmp_path / "render")]
    shown = subprocess.run([sys.executable, *render], cwd=ROOT, env=_native({}),
                           capture_output=True, text=True, timeout=300)
    assert shown.returncode == 0, output(shown)[-2000:]
    assert "vs best.npz post_eval" in shown.stdout and ": equal" in shown.stdout
    unpinned = subprocess.run([sys.executable, "-c", "import sys; from coevolve import render; "
                               "sys.exit(render.main(sys.argv[1:]))", *render[2:]], cwd=ROOT,
                              env=_native({}), capture_output=True, text=True, timeout=300)
    assert unpinned.returncode == 1 and "DIFFERENT" in unpinned.stdout  # what the pin prevents
