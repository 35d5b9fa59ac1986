"""``trainer.reproducible``: the same short training in processes whose environments select different CPU
numerics (torch's kernel level, MKL's code path, glibc's FMA routines) gives bit-identical weights with the
option and different ones without it; what each run computed with is recorded, with a key that says whether
two runs should agree; a process that already computes otherwise is refused with the fix."""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from configs.identity import RunIdentity
from configs.loader import load_config

ROOT = Path(__file__).resolve().parents[2]
PRESET = "intersection/ssl-fast"
#: a cheap 30-step SSL run: ssl-fast's method and schedules, 256 collocation points a step
QUICK = ["--steps", "30", "--set", "data.collocation_points=256", "data.terminal_points=16",
         "data.validation_collocation_points=128", "trainer.validate_every_steps=10"]
#: two machines, as the environment can make one CPU look like them: an older CPU (torch's baseline kernels,
#: MKL limited to SSE4.2 and asked for that path, glibc without its AVX2 and FMA routines) and an AVX2 one
OLDER_CPU = {"ATEN_CPU_CAPABILITY": "default", "MKL_ENABLE_INSTRUCTIONS": "SSE4_2", "MKL_CBWR": "SSE4_2",
             "GLIBC_TUNABLES": "glibc.cpu.hwcaps=-AVX2,-FMA"}
AVX2_CPU = {"ATEN_CPU_CAPABILITY": "avx2", "MKL_ENABLE_INSTRUCTIONS": "AVX2"}
#: the same training through fit(), untracked, in a process that has imported torch: prints its checkpoint
FIT = """
import sys, torch
from configs.budget import scale_to_steps
from configs.loader import load_config
from training.fit import fit
workdir, argv = sys.argv[1], sys.argv[2:]
steps, overrides = int(argv[argv.index("--steps") + 1]), argv[argv.index("--set") + 1:]
config = scale_to_steps(load_config(argv[0], overrides), steps)
print(fit(config, workdir, tracking=None, progress=False, export=False).checkpoint)
"""


def _env(machine: dict) -> dict:
    env = {k: v for k, v in os.environ.items() if k not in (*OLDER_CPU, *AVX2_CPU, "MKL_DYNAMIC", "OMP_DYNAMIC")}
    return {**env, **machine, "PYTHONPATH": str(ROOT), "MLFLOW_DISABLE_TELEMETRY": "true"}


def _trained(checkpoint: Path) -> dict:
    """The digest of a checkpoint's weights and the numerics it records."""
    checkpoint = torch.load(checkpoint, map_location="cpu", weights_only=False)
    digest = hashlib.sha256()
    for name, tensor in sorted(checkpoint["state_dict"].items()):
        digest.update(name.encode())
        digest.update(tensor.detach().cpu().contiguous().numpy().tobytes())
    return {"weights": digest.hexdigest(), "numerics": checkpoint["nashlab_numerics"]}


def _fit(machine: dict, workdir: Path, *overrides: str) -> dict:
    workdir.mkdir()
    done = subprocess.run([sys.executable, "-c", FIT, str(workdir), PRESET, *QUICK, *overrides], env=_env(machine),
                          cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    return _trained(Path(done.stdout.splitlines()[-1]))


def _train_cli(machine: dict, workdir: Path, *overrides: str) -> tuple[dict, dict]:
    """``nashlab train`` in its own process: its checkpoint's weights and numerics, and its run's tags."""
    from mlflow.tracking import MlflowClient

    workdir.mkdir()
    done = subprocess.run([sys.executable, "-m", "service.cli", "train", PRESET, *QUICK, *overrides, "--workdir",
                           str(workdir)], env=_env(machine), cwd=workdir, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    run_id = next(line.split("=", 1)[1] for line in done.stdout.splitlines() if line.startswith("mlflow_run_id="))
    tags = MlflowClient(f"sqlite:///{workdir / 'mlflow.db'}").get_run(run_id).data.tags
    return _trained(workdir / "checkpoints" / run_id / "final.ckpt"), tags


def _has_avx2() -> bool:
    try:
        return " avx2 " in f" {Path('/proc/cpuinfo').read_text()} ".replace("\n", " ")
    except OSError:
        return False


@pytest.mark.slow
@pytest.mark.skipif(not _has_avx2(), reason="needs a CPU with AVX2 for torch's AVX2 kernels")
def test_the_option_gives_the_same_weights_under_two_kernel_levels_and_without_it_they_differ(tmp_path):
    # on: the older machine through `nashlab train` (the environment pinned before torch is imported), the AVX2
    # one through fit() in a process that has imported torch (pinned before its first kernel)
    on_older, tags = _train_cli(OLDER_CPU, tmp_path / "cli", "trainer.reproducible=true")
    on_avx2 = _fit(AVX2_CPU, tmp_path / "on", "trainer.reproducible=true")
    assert on_older["weights"] == on_avx2["weights"]
    assert on_older["numerics"] == on_avx2["numerics"]  # the same record, key and all
    numbers = on_older["numerics"]
    assert (numbers["reproducible"], numbers["cpu_capability"], numbers["mkl_branch"], numbers["threads"]) == \
        ("true", "DEFAULT", "COMPATIBLE", "1")
    assert numbers["torch"] == torch.__version__ and numbers["blas"].startswith("MKL ")
    assert RunIdentity.from_tags(tags).numerics_dict == numbers  # the run's tags say the same
    assert "numerics: reproducible" in tags["mlflow.note.content"]

    # off, the control: the two kernel levels give other weights, and the records tell the runs apart
    off_older, off_avx2 = _fit(OLDER_CPU, tmp_path / "off-older"), _fit(AVX2_CPU, tmp_path / "off-avx2")
    assert off_older["weights"] != off_avx2["weights"]
    assert (off_older["numerics"]["cpu_capability"], off_avx2["numerics"]["cpu_capability"]) == ("DEFAULT", "AVX2")
    assert off_older["numerics"]["key"] != off_avx2["numerics"]["key"]
    assert off_older["numerics"]["reproducible"] == "false" and off_older["weights"] != on_older["weights"]


REFUSE = """
import tempfile, torch
{first}
from configs.loader import load_config
from training.fit import fit
config = load_config("toy/ssl", ["trainer.reproducible=true", "trainer.max_steps=2"])
try:
    fit(config, tempfile.mkdtemp(), tracking=None, progress=False)
except ValueError as exc:
    print(exc)
"""


@pytest.mark.parametrize("first, environ, refusal", [
    ("torch.ones(3).tanh()", {"ATEN_CPU_CAPABILITY": "avx2"},
     "trainer.reproducible: this process already runs torch's CPU kernels at level AVX2, not DEFAULT"),
    ("torch.ones(4, 4) @ torch.ones(4, 4)", {"ATEN_CPU_CAPABILITY": "default"},
     "trainer.reproducible: MKL already runs in this process with CNR mode OFF, not COMPATIBLE"),
], ids=["kernel level", "MKL path"])
def test_a_process_that_already_computes_otherwise_is_refused_with_the_fix(first, environ, refusal):
    done = subprocess.run([sys.executable, "-c", REFUSE.format(first=first)], env=_env(environ), cwd=ROOT,
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    (line,) = done.stdout.strip().splitlines()  # one line
    assert line.startswith(refusal), line
    assert "--set trainer.reproducible=true" in line and "ATEN_CPU_CAPABILITY=default MKL_CBWR=COMPATIBLE" in line


def test_the_option_trains_on_the_cpu_and_refuses_a_gpu_accelerator():
    from training.reproducible import run_accelerator, run_threads

    config = load_config(PRESET, ["trainer.reproducible=true", "trainer.cpu_threads=null"])
    assert (run_accelerator(config), run_threads(config)) == ("cpu", 1)
    assert run_threads(load_config(PRESET, ["trainer.reproducible=true", "trainer.cpu_threads=2"])) == 2
    assert run_threads(load_config(PRESET, ["trainer.cpu_threads=null"])) is None  # torch's default
    with pytest.raises(ValueError, match=r"trainer\.reproducible: pins the CPU's kernels .* trainer\.accelerator=cpu"):
        load_config(PRESET, ["trainer.reproducible=true", "trainer.accelerator=gpu"])


def test_the_key_leaves_out_the_cpu_only_for_a_reproducible_run(monkeypatch):
    from training import reproducible

    keys = {}
    for cpu in ("Intel Xeon", "AMD EPYC"):
        monkeypatch.setattr(reproducible, "cpu_name", lambda cpu=cpu: cpu)
        for on in (True, False):
            record = reproducible.numerics(load_config(PRESET, [f"trainer.reproducible={str(on).lower()}"]))
            assert record["cpu"] == cpu and record["reproducible"] == str(on).lower()
            keys[cpu, on] = record["key"]
    assert keys["Intel Xeon", True] == keys["AMD EPYC", True]
    assert keys["Intel Xeon", False] != keys["AMD EPYC", False]


def test_numerics_round_trip_through_tags_and_json_and_older_records_have_none():
    numbers = {"reproducible": "true", "torch": "2.13.0", "cpu_capability": "DEFAULT", "key": "ab12"}
    ident = RunIdentity.from_config(load_config(PRESET), numerics=numbers)
    assert ident.numerics_dict == numbers
    assert RunIdentity.from_tags(ident.to_tags()) == ident and RunIdentity.from_json(ident.to_json()) == ident
    assert json.loads(ident.to_tags()["nashlab.numerics"]) == numbers
    older = {k: v for k, v in ident.to_tags().items() if k != "nashlab.numerics"}  # a run from before the field
    assert RunIdentity.from_tags(older).numerics == ()
    old_json = {k: v for k, v in ident.to_dict().items() if k != "numerics"}
    assert RunIdentity.from_dict(old_json).numerics == ()
