"""Every command the README and the docs pages show runs as written.

The fenced ``bash`` blocks of README.md and of every page under docs/ (results pages included; a block may be
indented, as in a list item) are split into simple commands (continuation lines joined, comments
dropped, ``&&``, ``|``, ``;`` and ``&`` separating commands, leading ``VAR=value`` assignments and the loop
keywords dropped). Each command is then checked by what it runs:

* ``nashlab ...``: parsed by the real command-line parser (an unknown option or a missing argument fails);
  every subcommand's ``--help`` runs in a fresh process; a sweep or comparison of a shipped spec, or of a spec
  file of the repository (``docs/results/*/spec.yaml``), is validated for real (``--validate-only``); a spec
  path that is not in the repository must be a user's own (not under ``docs/`` or ``sweeps/``);
* ``python bench/X.py ...``: the bench script itself runs in a fresh process and stops right after its own
  argument parser accepted the README's arguments (the benchmarks take minutes);
* ``python -m json.tool``: runs for real on a JSON document;
* ``bash scripts/X.sh``: exists and passes ``bash -n``; ``. FILE``: the file exists;
* ``mlflow ui|server ...``: parsed by mlflow's own command line;
* ``curl ... --data-binary @FILE``: the file exists and is a spec that validates.

Any other program fails the test until it is given a check here, except ``createdb`` (PostgreSQL's client,
used by the scale-out recipe that ``tests/service/test_service_e2e.py`` runs end to end).
"""

from __future__ import annotations

import json
import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
DOCS = [README, *sorted((ROOT / "docs").rglob("*.md"))]
NOT_CHECKED = {"createdb"}
SEPARATORS = {"&&", "||", "|", ";", "&"}


def shell_commands(markdown: str) -> list[list[str]]:
    """The simple commands of the fenced bash blocks of ``markdown``, as argv lists."""
    blocks = re.findall(r"^([ \t]*)```bash\n(.*?)^[ \t]*```", markdown, flags=re.S | re.M)
    commands: list[list[str]] = []
    for indent, block in blocks:
        block = "\n".join(line.removeprefix(indent) for line in block.splitlines())
        for line in block.replace("\\\n", " ").splitlines():
            current: list[str] = []
            for token in _tokens(line):
                if token in SEPARATORS:
                    commands.append(current)
                    current = []
                else:
                    current.append(token)
            commands.append(current)
    return [c for c in (_simple(c) for c in commands) if c]


def _tokens(line: str) -> list[str]:
    """Shell words and operators of one line, a ``#`` comment (after whitespace) dropped."""
    lexer = shlex.shlex(line, posix=True, punctuation_chars=";&|")
    lexer.whitespace_split = True
    lexer.commenters = "#"
    return list(lexer)


def _simple(argv: list[str]) -> list[str]:
    """``argv`` without leading assignments and loop keywords; empty for ``for ...``, ``done``, ``wait``."""
    while argv and re.match(r"^\w+=", argv[0]):
        argv = argv[1:]
    if argv and argv[0] == "do":
        argv = argv[1:]
    if not argv or argv[0] in ("for", "done", "wait"):
        return []
    return argv


README_COMMANDS = shell_commands(README.read_text())
COMMANDS = [c for doc in DOCS for c in shell_commands(doc.read_text())]


def _of(program: str, first: str | None = None) -> list[list[str]]:
    return [c for c in COMMANDS if c[0] == program and (first is None or (len(c) > 1 and c[1].startswith(first)))]


def _env() -> dict:
    return {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]),
            "MLFLOW_DISABLE_TELEMETRY": "true"}


def _id(argv: list[str]) -> str:
    return " ".join(argv)[:80]


def test_the_docs_show_the_commands_this_test_checks():
    programs = {c[0] for c in COMMANDS}
    checked = {"nashlab", "python", "bash", ".", "mlflow", "curl"}
    assert programs - checked <= NOT_CHECKED, f"give these commands of the docs a check here: {programs - checked}"
    assert len(_of("nashlab")) >= 60 and len(_of("python", "bench/")) >= 15  # the extraction finds the blocks
    assert ["nashlab", "serve"] in COMMANDS and ["python", "-m", "json.tool"] in COMMANDS


def test_the_readme_starts_with_set_up_tests_and_the_main_job():
    """A fresh machine: the README's first commands are the set-up, the tests and the main job, in that order."""
    assert [c[:2] for c in README_COMMANDS[:3]] == [["bash", "scripts/setup.sh"], ["bash", "scripts/test.sh"],
                                                    ["bash", "scripts/main_job.sh"]]
    assert [c[:2] for c in README_COMMANDS[3:8]] == [["nashlab", "generate"], ["nashlab", "generate"],
                                                     ["nashlab", "train"], ["nashlab", "evaluate"],
                                                     ["nashlab", "report"]]  # the quickstart


@pytest.mark.parametrize("argv", _of("nashlab"), ids=_id)
def test_nashlab_commands_parse(argv):
    from service.cli import build_parser

    args = build_parser().parse_args(argv[1:])  # SystemExit(2) on an unknown option or a missing argument
    assert callable(args.func)


def test_every_nashlab_subcommand_shown_has_help():
    for sub in sorted({c[1] for c in _of("nashlab")}):
        done = subprocess.run([sys.executable, "-m", "service.cli", sub, "--help"], cwd=ROOT, env=_env(),
                              capture_output=True, text=True, timeout=120)
        assert done.returncode == 0 and "usage: nashlab" in done.stdout, (sub, done.stderr[-2000:])


def _spec_files_shown() -> list[list[str]]:
    return [c for c in _of("nashlab") if c[1] in ("sweep", "compare") and c[2].endswith((".yaml", ".yml"))]


@pytest.mark.parametrize("argv", [c for c in _of("nashlab") if c[1] in ("sweep", "compare")
                                  and not c[2].endswith((".yaml", ".yml"))]
                         + [c for c in _spec_files_shown() if (ROOT / c[2]).is_file()], ids=_id)
def test_sweeps_and_comparisons_shown_validate(argv):
    """A shipped spec by name, or a spec file of the repository, validates as the command is written."""
    done = subprocess.run([sys.executable, "-m", "service.cli", *argv[1:], "--validate-only"], cwd=ROOT,
                          env=_env(), capture_output=True, text=True, timeout=120)
    assert done.returncode == 0 and "valid" in done.stdout, done.stderr[-2000:]


def test_spec_paths_shown_exist_or_are_the_users_own():
    for argv in _spec_files_shown():
        if not (ROOT / argv[2]).is_file():
            assert not argv[2].startswith(("docs/", "sweeps/")), f"{' '.join(argv)}: no such spec in the repository"


#: runs a bench script as ``python bench/X.py ARGS`` does, but exits 0 as soon as its top-level argument
#: parser has accepted ARGS (and 2, argparse's usage error, when it does not)
PARSE_ONLY = """
import argparse, runpy, sys
parse = argparse.ArgumentParser.parse_args
def parse_only(self, args=None, namespace=None):
    parse(self, args, namespace)
    raise SystemExit(0)
argparse.ArgumentParser.parse_args = parse_only
sys.argv = sys.argv[1:]
sys.path.insert(0, str(__import__("pathlib").Path(sys.argv[0]).resolve().parent))
runpy.run_path(sys.argv[0], run_name="__main__")
raise SystemExit(f"{sys.argv[0]} never parsed its arguments")
"""


@pytest.mark.slow
@pytest.mark.parametrize("argv", _of("python", "bench/"), ids=_id)
def test_bench_commands_parse(argv):
    assert (ROOT / argv[1]).is_file(), argv[1]
    done = subprocess.run([sys.executable, "-c", PARSE_ONLY, *argv[1:]], cwd=ROOT, env=_env(),
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]


def test_python_module_commands_run():
    for argv in [c for c in _of("python", "-m")]:
        done = subprocess.run([sys.executable, *argv[1:]], input='{"state": "queued"}', capture_output=True,
                              text=True, timeout=60)
        assert done.returncode == 0 and json.loads(done.stdout) == {"state": "queued"}, done.stderr


def test_scripts_exist_and_parse():
    for argv in _of("bash"):
        script = ROOT / argv[1]
        assert script.is_file(), argv
        assert subprocess.run(["bash", "-n", str(script)], capture_output=True).returncode == 0, argv
    for argv in _of("."):
        assert (ROOT / argv[1]).is_file(), f"{argv[1]}: `bash scripts/setup.sh` creates it"


@pytest.mark.parametrize("argv", _of("mlflow"), ids=_id)
def test_mlflow_commands_parse(argv):
    from mlflow.cli import cli

    sub = cli.get_command(None, argv[1])
    assert sub is not None, argv[1]
    sub.make_context(argv[1], argv[2:])  # click.UsageError on an unknown option or a bad value


def test_curl_bodies_are_shipped_specs_that_validate():
    bodies = [t[1:] for c in _of("curl") for t in c if t.startswith("@")]
    assert bodies
    for body in bodies:
        assert (ROOT / body).is_file(), body
        kind = "compare" if "compare" in Path(body).stem else "sweep"
        done = subprocess.run([sys.executable, "-m", "service.cli", kind, body, "--validate-only"], cwd=ROOT,
                              env=_env(), capture_output=True, text=True, timeout=120)
        assert done.returncode == 0, done.stderr[-2000:]
