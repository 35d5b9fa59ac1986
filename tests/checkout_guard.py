"""A test run leaves the checkout as it found it: the session fails when files appeared under the root directory.

Every test writes into its own temporary directory; a test that writes into the checkout instead (a default
``./mlruns``, a work directory resolved from the current directory) would litter developers' trees and make
one test's leftovers another's input. The session's start records the files under pytest's root directory
(outside what the tools themselves keep there: the virtual environment, caches, the package metadata); its end
fails the run, naming the new files. Under pytest-xdist only the controlling process checks.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

#: directories that tools keep in a checkout and that no test writes on purpose
KEPT = {".git", ".venv", "__pycache__", ".pytest_cache", ".ruff_cache"}


def files_under(root: Path) -> set[str]:
    """Every file under ``root`` (relative POSIX paths), tools' directories and ``*.egg-info`` left out."""
    found = set()
    for folder, subfolders, names in os.walk(root):
        subfolders[:] = [d for d in subfolders if d not in KEPT and not d.endswith(".egg-info")]
        rel = Path(folder).relative_to(root)
        found.update((rel / name).as_posix() for name in names)
    return found


def _is_controller(config) -> bool:
    return not hasattr(config, "workerinput")


def pytest_sessionstart(session):
    if _is_controller(session.config):
        session.config.stash[_BEFORE] = files_under(session.config.rootpath)


def pytest_sessionfinish(session, exitstatus):
    before = session.config.stash.get(_BEFORE, None)
    if before is None:
        return
    gained = sorted(files_under(session.config.rootpath) - before)
    if gained:
        shown = ", ".join(gained[:10]) + (f" and {len(gained) - 10} more" if len(gained) > 10 else "")
        reporter = session.config.pluginmanager.get_plugin("terminalreporter")
        if reporter is not None:
            reporter.write_line(f"the test run wrote into the checkout ({session.config.rootpath}): {shown}",
                                red=True)
        session.exitstatus = pytest.ExitCode.TESTS_FAILED


_BEFORE = pytest.StashKey[set]()
