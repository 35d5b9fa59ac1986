"""One flag per concept across the commands (issue 27, item 4), ``nashlab config`` (item 6) and the errors a user
meets (item 7): each wrong invocation is one line on stderr and exit code 2, refused before torch or Lightning
is imported and, where no training starts, in under a second of the command's own time.

The refusals run in a fresh interpreter (this test process has long imported torch) that calls
``service.cli.main`` and reports its exit code, its time and the heavy packages it imported.
"""

from __future__ import annotations

import errno
import json
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from service.cli import build_parser, main

ROOT = Path(__file__).resolve().parents[2]
HEAVY = ("torch", "pytorch_lightning", "lightning")

PROBE = f"""
import json, sys, time
t0 = time.perf_counter()
from service.cli import main
t1 = time.perf_counter()
code = main(json.loads(sys.argv[1]))
t2 = time.perf_counter()
print(json.dumps({{"code": code, "import": t1 - t0, "seconds": t2 - t1,
                   "heavy": sorted(m for m in {HEAVY!r} if m in sys.modules)}}))
"""


def _refusal(argv: list[str], cwd: Path) -> tuple[dict, str]:
    proc = subprocess.run([sys.executable, "-c", PROBE, json.dumps(argv)], cwd=cwd, capture_output=True, text=True,
                          timeout=120, env=_env())
    lines = proc.stdout.strip().splitlines()
    if proc.returncode != 0:  # argparse exits through SystemExit: code 2, no report line
        return {"code": proc.returncode, "seconds": None, "heavy": None}, proc.stderr
    return json.loads(lines[-1]), proc.stderr


def _env() -> dict:
    import os

    return {**os.environ, "PYTHONPATH": str(ROOT), "MLFLOW_TRACKING_URI": ""}


#: (argv, words the one-line error must hold)
WRONG = [
    (["train", "--set", "trainer.seed=1", "intersecton/hl-fast"], ["nashlab train: error: preset:",
                                                                  "intersection/hl-fast"]),
    (["train", "toy/hl", "--set", "trainer.bogus=1"], ["trainer.bogus: unknown key", "known keys of trainer"]),
    (["train"], ["PRESET: missing"]),
    (["train", "toy/hl", "--set", "trainer.seed=1", "oops"], ["--set: 'oops' is not KEY=VALUE"]),
    (["train", "toy/hl", "--max-time", "90"], ["--max-time: '90' is not a duration", "units d, h, m, s"]),
    (["train", "toy/hl", "--max-time", "300steps"], ["--max-time:", "--steps N"]),
    (["train", "toy/hl", "--threads", "0"], ["--threads: '0' is not a positive whole number"]),
    (["train", "toy/hl", "--device", "tpu"], ["--device: 'tpu' is not a training device", "cuda"]),
    (["train", "toy/hl", "--device", "cuda:1"], ["--device:", "CUDA_VISIBLE_DEVICES=1"]),
    (["train", "toy/hl", "--steps", "0"], ["--steps: '0' is not a positive whole number"]),
    (["train", "toy/hl", "--log-level", "LOUD"], ["nashlab train: error: --log-level: 'LOUD' is not a logging level",
                                                  "DEBUG"]),
    (["--log-level", "LOUD", "config", "toy/hl"], ["nashlab: error: --log-level: 'LOUD'"]),
    (["config", "toy/hl", "--types", "a,na"], ["types: toy/hl is a toy preset"]),
    (["evaluate", "--model", "m.pt", "--test", "t", "--steps", "20"], ["nashlab evaluate: error: --steps:",
                                                                      "use --rollout-steps N"]),
    (["evaluate", "--model", "m.pt", "--test", "t", "--threads", "x"], ["--threads: 'x'"]),
    (["sweep", "vh-hardening", "--budget", "ten minutes", "--validate-only"], ["--budget: 'ten minutes'",
                                                                              "units d, h, m, s", "2000steps"]),
    (["compare", "compare-default", "--budget", "0s", "--validate-only"], ["--budget: '0s'"]),
    (["paper", "--budget", "1h30x", "--validate-only"], ["--budget: '1h30x'"]),
]


@pytest.mark.parametrize("argv, words", WRONG, ids=lambda v: " ".join(v) if isinstance(v, list) else "")
def test_a_wrong_invocation_is_one_line_and_exit_2_before_torch(argv, words, tmp_path):
    report, err = _refusal(argv, tmp_path)
    assert report["code"] == 2, err
    assert err.count("\n") == 1 and err.startswith("nashlab"), err
    assert all(w in err for w in words), err
    if report["heavy"] is not None:  # argparse's own refusals exit before main returns: nothing ran at all
        assert report["heavy"] == [], report
        assert report["seconds"] < 1.0, report  # the command's own time; the interpreter's start is extra
    assert list(tmp_path.iterdir()) == []  # nothing left behind: no ./nashlab-work


def test_set_no_longer_swallows_the_preset():
    args = build_parser().parse_args(["train", "--set", "trainer.seed=1", "network.width=8", "toy/hl", "--steps",
                                      "50"])
    assert (args.preset, args.set, args.steps) == ("toy/hl", ["trainer.seed=1", "network.width=8"], 50)
    args = build_parser().parse_args(["train", "toy/hl", "--set", "trainer.seed=1"])
    assert (args.preset, args.set) == ("toy/hl", ["trainer.seed=1"])
    args = build_parser().parse_args(["config", "--set", "trainer.seed=2", "--types", "a,na", "intersection/hl-fast"])
    assert (args.preset, args.set, args.types) == ("intersection/hl-fast", ["trainer.seed=2"], "a,na")


def test_log_level_after_the_subcommand():
    args = build_parser().parse_args(["config", "toy/hl", "--log-level", "debug"])
    assert args.log_level == "DEBUG"
    assert build_parser().parse_args(["--log-level", "warning", "config", "toy/hl"]).log_level == "WARNING"
    assert build_parser().parse_args(["config", "toy/hl"]).log_level == "INFO"


def test_train_threads_and_device_set_the_trainer_fields():
    from service.train_cmd import device_overrides

    assert device_overrides("cuda", 2) == ["trainer.accelerator=gpu", "trainer.cpu_threads=2"]
    assert device_overrides("cpu", None) == ["trainer.accelerator=cpu"] and device_overrides(None, None) == []


def test_every_torch_command_takes_threads_and_device():
    parser = build_parser()
    commands = parser._subparsers._group_actions[0].choices
    for name in ("train", "evaluate", "report", "sweep", "compare", "paper", "worker"):
        flags = {s for a in commands[name]._actions for s in a.option_strings}
        assert {"--threads", "--device", "--log-level"} <= flags, name
    for name in ("generate", "serve"):  # ground-truth processes: --jobs, never --workers
        flags = {s for a in commands[name]._actions for s in a.option_strings}
        assert "--jobs" in flags and "--workers" not in flags
    steps = {name for name, p in commands.items() for a in p._actions if "--steps" in a.option_strings
             and a.help != "==SUPPRESS=="}
    assert steps == {"train", "config"}  # --steps counts training steps only


def test_version(capsys):
    with pytest.raises(SystemExit) as stop:
        build_parser().parse_args(["--version"])
    assert stop.value.code == 0 and re.fullmatch(r"nashlab \d+\.\d+\S*\n", capsys.readouterr().out)


def _help(argv: list[str]) -> str:
    proc = subprocess.run([sys.executable, "-m", "service.cli", *argv, "--help"], cwd=ROOT, capture_output=True,
                          text=True, timeout=120, env={**_env(), "COLUMNS": "80"})
    assert proc.returncode == 0, proc.stderr
    return proc.stdout


@pytest.mark.parametrize("command", [[], ["generate"], ["train"], ["config"], ["evaluate"], ["sweep"], ["paper"],
                                     ["worker"], ["report"], ["serve"]], ids=lambda c: " ".join(c) or "nashlab")
def test_help_has_no_markup(command):
    text = _help(command)
    assert "``" not in text and not re.search(r":[a-z]+:`", text) and "`" not in text, text


def test_train_help_lists_every_method_and_every_preset_unbroken():
    from configs.loader import list_presets

    text = _help(["train"])
    words = set(re.split(r"[\s,.;()]+", text))
    assert set(list_presets()) <= words, set(list_presets()) - words
    for method in ("SL", "SSL", "HL", "VH", "PR", "supervised", "self_supervised", "hybrid", "value_hardening",
                   "pontryagin"):
        assert method in words, method


def test_config_prints_the_resolved_validated_config(capsys):
    from configs.budget import scale_to_steps
    from configs.loader import load_config

    assert main(["config", "intersection/hl-fast", "--types", "a,na", "--set", "trainer.seed=7", "--steps",
                 "600"]) == 0
    printed = yaml.safe_load(capsys.readouterr().out)
    want = scale_to_steps(load_config("intersection/hl-fast", ["trainer.seed=7"], types="a,na"), 600)
    assert printed == want.model_dump(mode="json")
    assert printed["game"]["params"]["types"] == ["a", "na"] and printed["trainer"]["max_steps"] == 600


def test_config_and_train_refuse_alike(capsys):
    assert main(["config", "toy/hl", "--set", "trainer.bogus=1"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("nashlab config: error: invalid config: trainer.bogus: unknown key") and err.count("\n") == 1


@pytest.mark.parametrize("text, seconds", [("1h30m", 5400), ("450s", 450), ("01:30:00", 5400), ("20m", 1200),
                                           ("2d", 172800), ("1.5h", 5400)])
def test_one_duration_grammar_for_max_time_and_budget(text, seconds):
    from configs.budget import parse_budget
    from service.train_cmd import parse_duration

    assert parse_duration(text).total_seconds() == seconds
    assert parse_budget(text) == {"seconds": seconds}


def test_a_budget_may_still_count_steps_and_points():
    from configs.budget import parse_budget

    assert parse_budget("300steps") == parse_budget("steps=300") == parse_budget("300") == {"steps": 300}
    assert parse_budget("points=5e6") == {"points": 5_000_000} and parse_budget("preset") == {"preset": True}


def test_a_failed_command_leaves_no_empty_work_directory(tmp_path, capsys):
    workdir = tmp_path / "work"
    assert main(["evaluate", "--model", str(tmp_path / "missing.pt"), "--test", str(tmp_path / "t"), "--workdir",
                 str(workdir), "--no-log"]) == 2
    assert not workdir.exists(), list(workdir.rglob("*"))
    kept = tmp_path / "kept"
    kept.mkdir()  # a directory the user had is never removed, even empty
    assert main(["evaluate", "--model", str(tmp_path / "missing.pt"), "--test", str(tmp_path / "t"), "--workdir",
                 str(kept), "--no-log"]) == 2
    assert kept.is_dir()


# ------------------------------------------------------------------------------------------------ item 7
def _starts(tmp_path: Path, rows: list[str]) -> Path:
    path = tmp_path / "starts.csv"
    path.write_text("d1,v1,d2,v2\n" + "\n".join(rows) + "\n")
    return path


def test_generate_refuses_starts_outside_the_physical_domain(tmp_path, capsys):
    csv = _starts(tmp_path, ["17,20,17,20", "17,-2,18,20"])
    out = tmp_path / "out"
    assert main(["generate", "intersection", "--initial-states", str(csv), "--out", str(out), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "start 2 has v1 = -2" in err and "v1 >= 0" in err, err
    assert not out.exists()  # nothing solved, nothing stored
    assert main(["generate", "intersection", "--box", "15:20,-1:25,15:20,18:25", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("nashlab generate: error: box: the range -1:25 of v1") and "v1 >= 0" in err, err
    assert main(["generate", "intersection_types", "--box", "15:20,18:25,1:6,15:20,18:25,1:5", "--out",
                 str(out)]) == 2
    assert "1 <= theta1 <= 5" in capsys.readouterr().err


def test_every_named_domain_lies_in_its_games_physical_domain():
    from games.registry import GAMES, make_game

    for name in GAMES:
        game = make_game(name)
        for box in game.domains.values():
            game.check_box(box.lower, box.upper)


def test_a_disk_error_during_generate_is_one_line_naming_the_path(tmp_path, capsys, monkeypatch):
    import games.pmp.generate as gen

    out = tmp_path / "out"

    def full(*args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device", str(out / "shards" / "shard-00000.parquet"))

    monkeypatch.setattr(gen, "generate", full)
    assert main(["generate", "lq", "--n", "4", "--out", str(out), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert err == (f"nashlab generate: error: {out}/shards/shard-00000.parquet: No space left on device (the disk is "
                   f"full; free space or write elsewhere)\n"), err


def test_generate_on_a_really_full_disk(tmp_path):
    """A 64 KiB tmpfs, filled: the real writes (pyarrow's shards, whose error carries no errno) fail. Mounting
    needs root (CAP_SYS_ADMIN); elsewhere the test is skipped saying so, and the test above covers the message."""
    disk = tmp_path / "disk"
    disk.mkdir()
    if shutil.which("mount") is None:
        pytest.skip("no mount command: cannot make a full file system (the simulated ENOSPC test covers the message)")
    mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=64k", "tmpfs", str(disk)], capture_output=True,
                             text=True)
    if mounted.returncode != 0:
        pytest.skip(f"mounting a tmpfs needs root: {mounted.stderr.strip()} (the simulated ENOSPC test covers the "
                    f"message)")
    try:
        (disk / "fill").write_bytes(b"\0" * 40 * 1024)
        out = disk / "ds"
        proc = subprocess.run([sys.executable, "-m", "service.cli", "--log-level", "WARNING", "generate", "lq",
                               "--n", "200", "--shard-size", "100", "--out", str(out), "--no-progress"], cwd=tmp_path,
                              capture_output=True, text=True, timeout=300, env=_env())
        assert proc.returncode == 2, proc.stderr[-3000:]
        assert proc.stderr.count("\n") == 1 and "Traceback" not in proc.stderr, proc.stderr[-3000:]
        assert proc.stderr.startswith(f"nashlab generate: error: {out}") and "No space left on device" in proc.stderr
        assert not (out / "manifest.json").exists()  # nothing certified
    finally:
        subprocess.run(["umount", str(disk)], check=False)
