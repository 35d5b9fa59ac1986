"""The checkout guard (tests/checkout_guard.py) fails a session that wrote into its root directory, and only then."""

from __future__ import annotations

from checkout_guard import files_under

CONFTEST = "from checkout_guard import pytest_sessionfinish, pytest_sessionstart  # noqa: F401\n"


def test_a_session_that_writes_into_the_checkout_fails_naming_the_file(pytester):
    pytester.makeconftest(CONFTEST)
    pytester.makepyfile(test_litter="""
        from pathlib import Path

        def test_writes_a_default_store():
            (Path.cwd() / "mlruns" / "0").mkdir(parents=True)
            (Path.cwd() / "mlruns" / "0" / "meta.yaml").write_text("x")
    """)
    result = pytester.runpytest()
    result.assert_outcomes(passed=1)
    assert result.ret == 1
    result.stdout.fnmatch_lines(["*the test run wrote into the checkout*mlruns/0/meta.yaml*"])


def test_a_session_that_writes_only_into_its_temporary_directories_passes(pytester):
    pytester.makeconftest(CONFTEST)
    pytester.makepyfile(test_tidy="""
        def test_writes_into_tmp_path(tmp_path):
            (tmp_path / "mlruns").mkdir()
    """)
    result = pytester.runpytest()
    assert result.ret == 0
    assert "wrote into the checkout" not in result.stdout.str()


def test_files_under_leaves_out_the_tools_directories(tmp_path):
    for path in ("a.py", "pkg/b.py", ".venv/lib/x.py", "pkg/__pycache__/b.pyc", "nashlab.egg-info/PKG-INFO",
                 ".git/HEAD", ".pytest_cache/v"):
        (tmp_path / path).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / path).write_text("")
    assert files_under(tmp_path) == {"a.py", "pkg/b.py"}
