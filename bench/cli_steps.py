"""What the benchmarks that drive ``nashlab`` in subprocesses share: the command and one timed step of it."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

#: ``nashlab`` as this interpreter runs it (the benchmarks' environment, not whatever is first on PATH)
CLI = [sys.executable, "-m", "service.cli"]


def run_step(cmd: list[str], env: dict, log_path: Path) -> tuple[float, str]:
    """Run ``cmd`` with stderr to ``log_path``; its wall-clock seconds and stdout. A failure stops the benchmark
    with one line naming the command and the log."""
    t0 = time.perf_counter()
    with open(log_path, "w") as log:
        out = subprocess.run(cmd, env=env, stdout=subprocess.PIPE, stderr=log, text=True, check=False)
    if out.returncode != 0:
        raise SystemExit(f"bench/{Path(sys.argv[0]).stem}: {' '.join(cmd)} exited {out.returncode}; see {log_path}")
    return time.perf_counter() - t0, out.stdout


def write_json(path: Path, record) -> None:
    """``record`` as JSON at ``path``, written to a ``.partial`` file and renamed: never read half-written."""
    partial = path.with_suffix(".partial")
    partial.write_text(json.dumps(record, indent=2))
    partial.replace(path)


def export_commit(root: Path, rev: str, dest: Path) -> None:
    """The tree of commit ``rev`` of the repository at ``root``, extracted into ``dest`` (``git archive``), for
    benchmarks that time another commit's code beside this tree's."""
    archive = subprocess.run(["git", "-C", str(root), "archive", rev], check=True, capture_output=True).stdout
    subprocess.run(["tar", "-x", "-C", str(dest)], input=archive, check=True)
