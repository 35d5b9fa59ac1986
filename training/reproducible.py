"""``trainer.reproducible``: the same config and seed give bit-identical weights on any x86-64 CPU.

What makes a CPU run's weights depend on the machine (measured with torch 2.13 and its MKL 2024.2 on an AMD EPYC
with AVX2; docs/learning.md#reproducible-training):

* torch's CPU kernel level. ATen compiles its element-wise and reduction kernels (tanh, sin, sums, Adam's
  updates) once per instruction set and, at a process's first kernel, picks the best one the CPU has (DEFAULT,
  AVX2, AVX512; ``ATEN_CPU_CAPABILITY`` overrides it). 60 steps of ``intersection/ssl-fast`` under ``default``
  and under ``avx2`` already end with different weights, 300 steps differ by 4e-3 in value;
* MKL's code path for the network's matrix products (``sgemm``, the only MKL routine training calls). MKL picks a
  path for the CPU it runs on (its conditional numerical reproducibility, CNR, is off by default); the same
  60 steps with ``MKL_CBWR=COMPATIBLE`` end with other weights than MKL's own choice, so that choice is a
  function of the CPU. COMPATIBLE is the one path MKL promises to run identically on Intel and non-Intel CPUs.

Not a cause here (measured on the same runs): the thread count (1 and 2 threads agree, also at the reference's
61 000 collocation points), glibc's FMA variants of ``exp``/``sin`` (``GLIBC_TUNABLES=glibc.cpu.hwcaps=-AVX2,-FMA``
changes nothing), ``MKL_ENABLE_INSTRUCTIONS`` on this CPU, and oneDNN (these float32 networks never call it).

With the option, :func:`pin` (called by :func:`training.fit.fit`) sets, for the run: the DEFAULT kernel level
(the one every x86-64 CPU has), MKL's COMPATIBLE path, MKL's and OpenMP's dynamic thread adjustment off, a
fixed thread count (``trainer.cpu_threads``, else 1), ``torch.use_deterministic_algorithms``, oneDNN off,
float32 matrix products at full precision, and the CPU as the device. The kernel level and MKL's path are
chosen once per process, at its first kernel and first MKL call: ``nashlab train`` sets them in the
environment (:func:`pin_environment`) before torch is imported; in a process that has already computed with
other ones (a notebook, a sweep worker that trained without the option) :func:`pin` refuses with the fix
instead of training unpinned. A process keeps them for its later runs too (each run records what it ran with).

What a run's numbers depend on is recorded with it (:func:`numerics`, in :class:`configs.identity.RunIdentity`
as ``numerics``): the option, torch's version, the kernel level, BLAS and MKL's path, the threads, the device,
the CPU, and a ``key``: two runs of the same config, seed and data with the same key should have the same
weights bit for bit.

No torch import at module level: ``nashlab train`` imports this before torch.
"""

from __future__ import annotations

import ctypes
import functools
import glob
import hashlib
import json
import logging
import os
import platform
import re
from collections.abc import Callable

log = logging.getLogger(__name__)

#: what ``nashlab train --set trainer.reproducible=true`` puts in its environment before torch is imported
PINNED_ENV = {"ATEN_CPU_CAPABILITY": "default", "MKL_CBWR": "COMPATIBLE", "MKL_DYNAMIC": "FALSE",
              "OMP_DYNAMIC": "FALSE"}
#: torch.backends.cpu.get_cpu_capability() of the pinned level
PINNED_LEVEL = "DEFAULT"
#: MKL's CNR codes (mkl_cbwr.h) and their names
_MKL_CBWR_BRANCH, _MKL_CBWR_COMPATIBLE = 1, 3
_MKL_BRANCHES = {0: "OFF", 1: "OFF", 2: "AUTO", 3: "COMPATIBLE", 4: "SSE2", 6: "SSSE3", 7: "SSE4_1", 8: "SSE4_2",
                 9: "AVX", 10: "AVX2", 11: "AVX512_MIC", 12: "AVX512", 13: "AVX512_MIC_E1", 14: "AVX512_E1"}
_FIX = ("train in a fresh process (nashlab train ... --set trainer.reproducible=true pins them before torch "
        "starts) or start this one with " + " ".join(f"{k}={v}" for k, v in PINNED_ENV.items()))


def pin_environment(environ=os.environ) -> None:
    """Set :data:`PINNED_ENV` in ``environ`` (a value the user set otherwise is replaced, and said so): what a
    process reads once, at its first torch kernel and first MKL call; call it before torch computes anything."""
    for name, value in PINNED_ENV.items():
        if environ.get(name, value) != value:
            log.info("trainer.reproducible: %s=%s replaced by %s", name, environ[name], value)
        environ[name] = value


def run_threads(config) -> int | None:
    """The intra-op threads a run of ``config`` trains with (None: torch's default, all cores)."""
    threads = config.trainer.cpu_threads
    return threads if threads is not None or not config.trainer.reproducible else 1


def run_accelerator(config) -> str:
    """The Lightning accelerator of a run: the config's; the CPU for a reproducible run."""
    return "cpu" if config.trainer.reproducible else config.trainer.accelerator


def pin(config) -> Callable[[], None]:
    """Pin this process for a run of ``config`` (nothing unless ``trainer.reproducible``); returns what undoes
    the run-time settings afterwards (the kernel level and MKL's path stay: a process chooses them once).
    ``ValueError`` naming ``trainer.reproducible`` and the fix when the process already computes otherwise."""
    if not config.trainer.reproducible:
        return lambda: None
    # before this process's first kernel, the environment is what decides the level (read once, then kept)
    os.environ.update({k: v for k, v in PINNED_ENV.items() if k == "ATEN_CPU_CAPABILITY"})
    import torch

    level = torch.backends.cpu.get_cpu_capability()
    if level != PINNED_LEVEL:
        raise ValueError(f"trainer.reproducible: this process already runs torch's CPU kernels at level {level}, "
                         f"not {PINNED_LEVEL} (chosen once, at its first kernel); {_FIX}")
    mkl = _mkl()
    if mkl is None:
        raise ValueError(f"trainer.reproducible: this torch's BLAS is {_blas_name()}, not MKL, whose COMPATIBLE "
                         "path is what pins the matrix products; install the torch build requirements.lock names")
    mkl.mkl_serv_cbwr_set(_MKL_CBWR_COMPATIBLE)  # fails (mode change after MKL's first call) unless already so
    branch = mkl.mkl_serv_cbwr_get(_MKL_CBWR_BRANCH)
    if branch != _MKL_CBWR_COMPATIBLE:
        mode = _MKL_BRANCHES.get(branch, branch)
        raise ValueError(f"trainer.reproducible: MKL already runs in this process with CNR mode {mode}, not "
                         f"COMPATIBLE (chosen once, at its first call); {_FIX}")
    gomp = _gomp()
    saved = (mkl.mkl_serv_get_dynamic(), gomp.omp_get_dynamic() if gomp else None,
             torch.are_deterministic_algorithms_enabled(), torch.is_deterministic_algorithms_warn_only_enabled(),
             torch.backends.mkldnn.enabled, torch.get_float32_matmul_precision())
    mkl.MKL_Set_Dynamic(0)
    if gomp:
        gomp.omp_set_dynamic(0)
    torch.use_deterministic_algorithms(True)
    torch.backends.mkldnn.enabled = False
    torch.set_float32_matmul_precision("highest")

    def restore() -> None:
        mkl_dynamic, omp_dynamic, deterministic, warn_only, mkldnn, precision = saved
        mkl.MKL_Set_Dynamic(mkl_dynamic)
        if gomp:
            gomp.omp_set_dynamic(omp_dynamic)
        torch.use_deterministic_algorithms(deterministic, warn_only=warn_only)
        torch.backends.mkldnn.enabled = mkldnn
        torch.set_float32_matmul_precision(precision)

    return restore


#: the numerics fields that must agree for two runs to be bit-identical (``cpu`` too, unless reproducible)
_KEY_FIELDS = ("reproducible", "torch", "cpu_capability", "blas", "mkl_branch", "threads", "device")


def numerics(config) -> dict[str, str]:
    """What a run of ``config`` in this process computes with: ``reproducible``, ``torch`` (version),
    ``cpu_capability`` (torch's kernel level: DEFAULT, AVX2, AVX512), ``blas`` (library and version),
    ``mkl_branch`` (MKL's code path: COMPATIBLE when pinned, else what MKL chose for this CPU), ``threads``,
    ``device``, ``cpu`` (the processor's name) and ``key``, a digest of the fields two runs must share to be
    bit-identical (with ``cpu``, the processor's name, unless the run is reproducible)."""
    import torch

    threads = run_threads(config)
    record = {"reproducible": str(bool(config.trainer.reproducible)).lower(), "torch": torch.__version__,
              "cpu_capability": torch.backends.cpu.get_cpu_capability(), "blas": _blas_name(),
              "mkl_branch": _mkl_branch(), "threads": str(threads if threads is not None else torch.get_num_threads()),
              "device": _device(run_accelerator(config)), "cpu": cpu_name()}
    fields = _KEY_FIELDS if config.trainer.reproducible else (*_KEY_FIELDS, "cpu")
    record["key"] = hashlib.sha256(json.dumps({k: record[k] for k in fields}, sort_keys=True).encode()).hexdigest()[:16]
    return record


def cpu_name() -> str:
    """The processor's model name (``/proc/cpuinfo``; ``platform.processor()`` elsewhere)."""
    try:
        with open("/proc/cpuinfo", encoding="utf-8", errors="replace") as cpuinfo:
            for line in cpuinfo:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine() or "unknown"


# ------------------------------------------------------------------------------------- the libraries
#: the MKL functions this module calls (exported by libtorch_cpu, which links MKL in) and their arguments
_MKL_FUNCTIONS = {"mkl_serv_cbwr_get": [ctypes.c_int], "mkl_serv_cbwr_set": [ctypes.c_int],
                  "mkl_serv_cbwr_get_auto_branch": [], "mkl_serv_get_dynamic": [], "MKL_Set_Dynamic": [ctypes.c_int],
                  "MKL_Get_Version_String": [ctypes.c_char_p, ctypes.c_int]}


def _torch_library(pattern: str, functions: dict):
    """The first of torch's bundled libraries matching ``pattern`` (already loaded by torch: the same copy),
    with ``functions`` typed; None without it or without one of them."""
    import torch

    paths = sorted(glob.glob(os.path.join(os.path.dirname(torch.__file__), "lib", pattern)))
    try:
        lib = ctypes.CDLL(paths[0]) if paths else None
        for name, argtypes in functions.items():
            function = getattr(lib, name)
            function.restype, function.argtypes = ctypes.c_int, argtypes
    except (OSError, AttributeError):
        return None
    return lib


@functools.cache
def _mkl():
    """torch's MKL with the functions this module calls, or None (a torch built without MKL)."""
    import torch

    return _torch_library("libtorch_cpu.*", _MKL_FUNCTIONS) if torch.backends.mkl.is_available() else None


@functools.cache
def _gomp():
    """The OpenMP runtime torch bundles (its threads and MKL's), or None."""
    return _torch_library("libgomp*", {"omp_get_dynamic": [], "omp_set_dynamic": [ctypes.c_int]})


def _blas_name() -> str:
    """``MKL 2024.2``, or torch's BLAS_INFO (``open``, ...) for a torch built without MKL."""
    import torch

    mkl = _mkl()
    if mkl is not None:
        text = ctypes.create_string_buffer(256)
        mkl.MKL_Get_Version_String(text, len(text))
        found = re.search(r"Version ([0-9][0-9.]*)", text.value.decode(errors="replace"))
        return f"MKL {found.group(1)}" if found else "MKL"
    found = re.search(r"BLAS_INFO=([^,\s]+)", torch.__config__.show())
    return found.group(1) if found else "unknown"


def _mkl_branch() -> str:
    """COMPATIBLE when pinned, else the path MKL chooses for this CPU (``AUTO``: its generic choice on a
    non-Intel CPU); empty without MKL."""
    mkl = _mkl()
    if mkl is None:
        return ""
    branch = mkl.mkl_serv_cbwr_get(_MKL_CBWR_BRANCH)
    if branch in (0, 1):  # CNR off: MKL's own choice for this CPU
        branch = mkl.mkl_serv_cbwr_get_auto_branch()
    return _MKL_BRANCHES.get(branch, str(branch))


def _device(accelerator: str) -> str:
    import torch

    if accelerator != "cpu" and torch.cuda.is_available():
        return f"cuda {torch.cuda.get_device_name(0)} (CUDA {torch.version.cuda})"
    return "cpu"
