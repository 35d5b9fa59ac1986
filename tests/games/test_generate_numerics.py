"""What ground truth depends on, machine-wise: `nashlab generate` of a few starts in fresh processes whose
environments change the thread counts, MKL's and torch's CPU settings, glibc's and numpy's SIMD routines or
OpenBLAS's kernels, compared by content hash.

Thread counts and the libraries generation does not compute with (MKL, torch) change nothing, nor do glibc's
FMA variants of ``exp``/``sin`` or numpy's AVX2 loops; OpenBLAS's kernel family does: its FMA kernels (Haswell)
and its older ones (Sandy Bridge, Nehalem) give other last bits (1e-14 in the costates), hence another content
hash. So every ``nashlab`` process pins the Haswell family on a CPU with AVX2 and FMA before numpy loads
(:func:`service.cli.pin_openblas_kernels`): an AVX-512 or AMD CPU, whose OpenBLAS would pick its own kernels,
makes the same ground truth as this machine. A CPU without AVX2 or FMA cannot run them: its datasets can differ
in the last bits (compare them by content hash, or share them).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from service.cli import _cpu_flags

ROOT = Path(__file__).resolve().parents[2]
ARGS = ["generate", "intersection", "--types", "a,na", "--n", "3", "--seed", "3", "--no-progress"]
#: every variable the environments below set, unset in the baseline
VARIABLES = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "MKL_CBWR", "MKL_ENABLE_INSTRUCTIONS",
             "ATEN_CPU_CAPABILITY", "GLIBC_TUNABLES", "NPY_DISABLE_CPU_FEATURES", "OPENBLAS_CORETYPE")
SAME = {
    "one thread each": {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"},
    "two threads each": {"OMP_NUM_THREADS": "2", "OPENBLAS_NUM_THREADS": "2", "MKL_NUM_THREADS": "2"},
    "MKL and torch pinned": {"MKL_CBWR": "COMPATIBLE", "MKL_ENABLE_INSTRUCTIONS": "SSE4_2",
                             "ATEN_CPU_CAPABILITY": "default"},
    "glibc and numpy without AVX2": {"GLIBC_TUNABLES": "glibc.cpu.hwcaps=-AVX2,-FMA",
                                     "NPY_DISABLE_CPU_FEATURES": "X86_V3"},
}


def _content_hash(out: Path, environ: dict) -> str:
    env = {k: v for k, v in os.environ.items() if k not in VARIABLES}
    done = subprocess.run([sys.executable, "-m", "service.cli", *ARGS, "--out", str(out)], cwd=ROOT, timeout=600,
                          env={**env, **environ, "PYTHONPATH": str(ROOT)}, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr[-2000:]
    return json.loads((out / "manifest.json").read_text())["content_hash"]


@pytest.fixture(scope="module")
def baseline(tmp_path_factory) -> str:
    return _content_hash(tmp_path_factory.mktemp("baseline") / "ds", {})


@pytest.mark.parametrize("name", SAME)
def test_ground_truth_is_the_same_under_thread_counts_and_other_libraries_settings(name, baseline, tmp_path):
    assert _content_hash(tmp_path / "ds", SAME[name]) == baseline


@pytest.mark.skipif(not {"avx2", "fma"} <= _cpu_flags(), reason="OpenBLAS's Haswell kernels need AVX2 and FMA")
def test_openblas_kernel_families_give_different_last_bits(tmp_path):
    hashes = {core: _content_hash(tmp_path / core, {"OPENBLAS_CORETYPE": core})
              for core in ("Haswell", "SandyBridge", "Nehalem")}
    assert hashes["SandyBridge"] == hashes["Nehalem"]  # no FMA in either: the same sums
    assert hashes["Haswell"] != hashes["SandyBridge"]  # measured; see the module's docstring


def test_the_pin_sets_the_haswell_family_only_where_it_runs_and_never_over_the_users_choice():
    from service.cli import pin_openblas_kernels

    environ = {}
    assert pin_openblas_kernels(environ, {"sse2", "avx", "avx2", "fma", "avx512f"}) == "Haswell"
    assert environ == {"OPENBLAS_CORETYPE": "Haswell"}
    old = {}
    assert pin_openblas_kernels(old, {"sse2", "avx"}) is None and old == {}  # no AVX2/FMA: OpenBLAS's own choice
    chosen = {"OPENBLAS_CORETYPE": "SandyBridge"}
    assert pin_openblas_kernels(chosen, {"avx2", "fma"}) is None and chosen == {"OPENBLAS_CORETYPE": "SandyBridge"}


@pytest.mark.skipif(not {"avx2", "fma"} <= _cpu_flags(), reason="the pin applies to CPUs with AVX2 and FMA")
def test_a_nashlab_process_loads_openblas_with_the_pinned_kernels(tmp_path):
    """The pin happens before numpy is loaded (so OpenBLAS reads it), in a process whose environment names none."""
    code = ("import os, sys, json\n"
            "import service.cli as cli\n"
            "assert 'numpy' not in sys.modules\n"
            f"assert cli.main({ARGS + ['--out', str(tmp_path / 'ds')]!r}) == 0\n"
            "import threadpoolctl\n"
            "found = sorted({i['architecture'] for i in threadpoolctl.threadpool_info() if i['internal_api'] == "
            "'openblas'})\n"
            "print(json.dumps([os.environ.get('OPENBLAS_CORETYPE'), found]))\n")
    env = {k: v for k, v in os.environ.items() if k not in VARIABLES}
    done = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env={**env, "PYTHONPATH": str(ROOT)},
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    assert json.loads(done.stdout.strip().splitlines()[-1]) == ["Haswell", ["Haswell"]]
