"""`nashlab generate`: datasets, resume after a real kill, parallel = serial, dask, bad input."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from games.pmp.dataset import column_names, load_dataset, trajectories
from games.pmp.generate import GenerationConfig, generate
from games.registry import make_game
from service.cli import main

SMALL = ["intersection", "--types", "a,a", "--n", "6", "--seed", "3", "--shard-size", "2", "--no-progress"]


def _cli(*args, env=None, check=True):
    proc = subprocess.run([sys.executable, "-m", "service.cli", *args], capture_output=True, text=True,
                          env={**os.environ, **(env or {})}, timeout=600)
    if check:
        assert proc.returncode == 0, proc.stderr
    return proc


def test_dataset_layout_manifest_and_columns(tmp_path):
    out = tmp_path / "ds"
    assert main(["generate", *SMALL, "--out", str(out)]) == 0
    manifest, frame = load_dataset(out)
    game = make_game("intersection")
    assert list(frame.columns) == column_names(game)
    assert manifest["counts"]["requested"] == 6 and manifest["counts"]["converged"] == 6
    assert manifest["n_time"] == 31 and len(frame) == 6 * 31
    for key in ("game", "types", "constants", "domain", "seed", "solver", "package_version", "content_hash",
                "seconds", "failures", "equilibria", "strategy_wins", "initial_states"):
        assert key in manifest
    assert manifest["constants"]["b"] == 1e4 and manifest["types"] == ["a", "a"]
    # per-start seconds (the starts are solved side by side: each one's own steps and share of shared calls)
    # account for most of the shard's time and never for more
    for sidecar in (json.loads(f.read_text()) for f in sorted((out / "shards").glob("shard-*.json"))):
        per_start = [o["seconds"] for o in sidecar["outcomes"]]
        assert min(per_start) > 0 and 0.5 * sidecar["seconds"] < sum(per_start) <= sidecar["seconds"]
    arrays = trajectories(frame, game)
    assert arrays["x"].shape == (6, 31, 4) and arrays["costate"].shape == (6, 31, 2, 4)
    np.testing.assert_allclose(arrays["x"][:, 0], np.array(manifest["initial_states"]), atol=1e-9)
    np.testing.assert_allclose(arrays["t"], np.linspace(0, 3, 31))
    # the value at the final time is minus the terminal loss
    np.testing.assert_allclose(arrays["value"][:, -1], game.terminal_value(arrays["x"][:, -1]), atol=1e-6)


def test_parallel_output_is_bit_identical_to_serial(tmp_path):
    config = GenerationConfig(game="intersection", game_params={"types": ("a", "na")}, n=6, seed=5, shard_size=2)
    serial = generate(config, tmp_path / "serial", jobs=1, progress=False)
    parallel = generate(config, tmp_path / "parallel", jobs=2, progress=False)
    assert serial["content_hash"] == parallel["content_hash"]
    assert serial["shard_hashes"] == parallel["shard_hashes"]
    a = pd.read_parquet(tmp_path / "serial" / "shards" / "shard-00001.parquet")
    b = pd.read_parquet(tmp_path / "parallel" / "shards" / "shard-00001.parquet")
    pd.testing.assert_frame_equal(a, b, check_exact=True)


RESUMABLE = ["generate", "intersection", "--types", "a,a", "--n", "8", "--seed", "11", "--shard-size", "1",
             "--no-progress"]


@pytest.fixture(scope="module")
def uninterrupted_hash(tmp_path_factory) -> str:
    reference = tmp_path_factory.mktemp("uninterrupted") / "ds"
    assert main([*RESUMABLE, "--out", str(reference)]) == 0
    return json.loads((reference / "manifest.json").read_text())["content_hash"]


def _stop_mid_run(out: Path, sig: int, *extra: str) -> subprocess.CompletedProcess:
    """Start `generate` in its own process group, send ``sig`` to the group (as a terminal's Ctrl-C does)
    once two shards are finished, and return the finished process."""
    # SIGINT as a terminal leaves it: a harness started in the background (``cmd &`` in a script) hands its
    # children SIGINT ignored, and Python then never raises KeyboardInterrupt
    proc = subprocess.Popen([sys.executable, "-m", "service.cli", *RESUMABLE, *extra, "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    deadline = time.time() + 300
    while time.time() < deadline and _finished(out) < 2:
        time.sleep(0.05)
    os.killpg(proc.pid, sig)
    stdout, stderr = proc.communicate(timeout=120)
    assert 2 <= _finished(out) < 8, "the signal should land mid-run"
    assert not (out / "manifest.json").exists()
    return subprocess.CompletedProcess(proc.args, proc.returncode, stdout, stderr)


def _finished(out: Path) -> int:
    return len(list((out / "shards").glob("*.json"))) if (out / "shards").exists() else 0


def test_killed_generation_resumes_to_the_same_content(tmp_path, uninterrupted_hash):
    out = tmp_path / "killed"
    _stop_mid_run(out, signal.SIGKILL)  # a real kill, mid-run
    # a half-written file left by the kill is never read as a shard
    (out / "shards" / "shard-00007.parquet.tmp-99999").write_bytes(b"PAR1 half written")
    _cli(*RESUMABLE, "--out", str(out))
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["content_hash"] == uninterrupted_hash
    assert not list((out / "shards").glob("*.tmp-*"))


@pytest.mark.slow
@pytest.mark.parametrize("jobs", ["1", "2"])
def test_ctrl_c_prints_one_line_exits_130_and_the_rerun_resumes(tmp_path, uninterrupted_hash, jobs):
    out = tmp_path / "interrupted"
    proc = _stop_mid_run(out, signal.SIGINT, "--jobs", jobs)
    assert proc.returncode == 130, proc.stderr
    assert "Traceback" not in proc.stderr and "Warning" not in proc.stderr, proc.stderr
    assert proc.stderr.strip().splitlines()[-1] == (
        f"nashlab generate: interrupted; rerun the same command to resume from the finished shards in {out}")
    rerun = _cli(*RESUMABLE, "--jobs", jobs, "--out", str(out))
    assert "generating" in rerun.stderr and "of 8 shards" in rerun.stderr  # resumed, not restarted
    assert "generating 8 of 8" not in rerun.stderr
    assert json.loads((out / "manifest.json").read_text())["content_hash"] == uninterrupted_hash


@pytest.mark.slow
def test_dask_backend_matches_loky(tmp_path):
    import distributed  # a pinned dependency: its absence is a failure, not a skip

    config = GenerationConfig(game="intersection", n=4, seed=2, shard_size=2)
    local = generate(config, tmp_path / "loky", jobs=1, progress=False)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        remote = generate(config, tmp_path / "dask", jobs=2, scheduler=cluster.scheduler_address, progress=False)
    assert remote["content_hash"] == local["content_hash"]


def test_initial_states_csv(tmp_path):
    csv = tmp_path / "starts.csv"
    pd.DataFrame([[16.4721, 24.8473, 17.1302, 22.2621], [19.7366, 23.9812, 19.4668, 19.4082]],
                 columns=["d1", "v1", "d2", "v2"]).to_csv(csv, index=False)
    out = tmp_path / "ds"
    assert main(["generate", "intersection", "--initial-states", str(csv), "--out", str(out), "--no-progress"]) == 0
    manifest, frame = load_dataset(out)
    assert manifest["domain"] == "initial_states"
    v0 = frame[frame["t"] == 0][["V1", "V2"]].to_numpy()
    np.testing.assert_allclose(v0, [[-65.150, -28.637], [-17.511, -12.628]], rtol=2e-3, atol=0.05)


def test_failed_starts_are_listed_with_their_reason(tmp_path):
    out = tmp_path / "ds"
    # a mesh limit of 4 nodes cannot resolve any equilibrium: every start must be reported, none dropped
    assert main(["generate", *SMALL[:-3], "--shard-size", "3", "--max-nodes", "4", "--out", str(out),
                 "--no-progress"]) == 0
    manifest, frame = load_dataset(out)
    assert manifest["counts"]["failed"] == 6 and len(frame) == 0
    assert len(manifest["failures"]) == 6
    assert all("mesh nodes" in f["reason"] for f in manifest["failures"])


@pytest.mark.parametrize("args,field", [
    (["nosuchgame"], "game"),
    (["intersection", "--types", "a,x"], "types"),
    (["intersection", "--box", "20:15,18:25,15:20,18:25"], "box"),
    (["intersection", "--box", "15:15,18:25,15:20,18:25"], "box"),  # zero width
    (["intersection", "--box", "15:20,18:25"], "box"),
    (["intersection", "--domain", "nowhere"], "domain"),
    (["intersection", "--n", "0"], "n"),
    (["intersection", "--dt", "0.07"], "dt"),
    (["intersection", "--strategies", "magic"], "strategies"),
    (["intersection", "--param", "bogus=1"], "bogus"),
    (["intersection", "--param", "gamma=abc"], "gamma"),
    (["intersection", "--param", "gamma=inf"], "gamma"),
    (["intersection", "--param", "gamma=-1"], "gamma"),
    (["intersection", "--param", "gamma=0"], "gamma"),
    (["intersection", "--param", "gamma=nan"], "gamma"),
    (["narrow_road", "--param", "gamma=NaN"], "gamma"),
    (["intersection", "--param", "horizon=0"], "horizon"),
    (["lq", "--param", "horizon=-1"], "horizon"),
    (["intersection", "--tol", "nan"], "tol"),
    (["intersection", "--jobs", "0"], "jobs"),
])
@pytest.mark.slow
def test_bad_input_is_one_line_exit_2(tmp_path, args, field):
    proc = _cli("generate", *args, "--n" if "--n" not in args else "--seed", "2" if "--n" not in args else "0",
                "--out", str(tmp_path / "ds"), check=False)
    assert proc.returncode == 2
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith(f"nashlab generate: error: {field}: "), proc.stderr
    assert not (tmp_path / "ds").exists()


def test_nan_gamma_is_not_called_infinite(tmp_path):
    proc = _cli("generate", "intersection", "--param", "gamma=nan", "--out", str(tmp_path / "ds"), check=False)
    # refused as not a number at all; today it is taken for the hard penalty ("gamma=inf ... no derivatives")
    assert proc.returncode == 2 and proc.stderr.startswith("nashlab generate: error: gamma: nan is not a penalty shape")
    assert "gamma=inf" not in proc.stderr and "has no derivatives" not in proc.stderr


def _write_csv(path: Path, rows, columns):
    pd.DataFrame(rows, columns=columns).to_csv(path, index=False)


@pytest.mark.parametrize("content,problem", [
    ("d1,v1,d2\n16,20,17\n", "lacks column(s) v2"),
    ("d1,v1,d2,v2\n16,20,,21\n", "row 1 column d2 is empty, NaN, infinite"),
    ("d1,v1,d2,v2\n16,20,17,nan\n", "row 1 column v2 is empty, NaN, infinite"),
    ("d1,v1,d2,v2\n16,20,17,21\n16,inf,17,21\n", "row 2 column v1 is empty, NaN, infinite"),
    ("d1,v1,d2,v2\n16,20,17,-inf\n", "row 1 column v2 is empty, NaN, infinite"),
    ("d1,v1,d2,v2,extra\n16,20,17,21,1\n", "has unknown column(s) extra"),
    ("d1,v1,d2,v2\n", "has no rows"),
    ("", "is empty"),
    ("\n\n", "is not a readable CSV"),
    ("d1,v1,d2,v2\n16,20,17,21\n16,20,17,21,5\n", "is not a readable CSV"),
    (b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR\xff\xfe\x00", "is not a text CSV file"),
])
def test_bad_csv_is_one_line_exit_2_naming_the_file(tmp_path, content, problem):
    csv = tmp_path / "starts.csv"
    csv.write_bytes(content if isinstance(content, bytes) else content.encode())
    proc = _cli("generate", "intersection", "--initial-states", str(csv), "--out", str(tmp_path / "ds"), check=False)
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    assert proc.stderr.startswith(f"nashlab generate: error: initial-states: {csv} {problem}"), proc.stderr
    assert not (tmp_path / "ds").exists()


def test_initial_states_with_a_box_is_refused(tmp_path):
    csv = tmp_path / "starts.csv"
    _write_csv(csv, [[16.0, 20.0, 17.0, 21.0]], ["d1", "v1", "d2", "v2"])
    proc = _cli("generate", "intersection", "--initial-states", str(csv), "--box", "15:20,18:25,15:20,18:25",
                "--out", str(tmp_path / "ds"), check=False)
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    assert proc.stderr.startswith("nashlab generate: error: box: cannot be combined with initial states")
    assert not (tmp_path / "ds").exists()


def test_existing_directory_of_another_configuration_is_refused_untouched(tmp_path):
    out = tmp_path / "ds"
    assert main(["generate", "intersection", "--n", "2", "--seed", "1", "--out", str(out), "--no-progress"]) == 0
    before = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    proc = _cli("generate", "intersection", "--n", "2", "--seed", "2", "--out", str(out), check=False)
    assert proc.returncode == 2 and "different configuration" in proc.stderr and "seed" in proc.stderr
    assert {p: p.read_bytes() for p in out.rglob("*") if p.is_file()} == before


def test_unwritable_directory_is_refused(tmp_path):
    if os.geteuid() == 0:
        target = Path("/proc/nashlab-cannot-write-here")  # even root cannot create files in /proc
    else:
        locked = tmp_path / "locked"
        locked.mkdir(mode=0o500)
        target = locked / "ds"
    proc = _cli("generate", "intersection", "--n", "1", "--out", str(target), check=False)
    assert proc.returncode == 2 and "out" in proc.stderr and len(proc.stderr.strip().splitlines()) == 1


def test_narrow_road_dataset(tmp_path):
    out = tmp_path / "nr"
    assert main(["generate", "narrow_road", "--n", "2", "--seed", "0", "--out", str(out), "--no-progress"]) == 0
    manifest, frame = load_dataset(out)
    assert manifest["counts"]["converged"] == 2
    assert {"omega1", "u1", "omega2", "u2", "costate2_psi2"} <= set(frame.columns)
    # the chosen equilibria swerve apart (values of a few units) rather than drive through (V ~ -600)
    v0 = frame[frame["t"] == 0][["V1", "V2"]].to_numpy()
    assert np.all(v0 > -100), v0


def test_a_run_killed_before_its_first_shard_locks_nothing(tmp_path):
    out = tmp_path / "ds"
    out.mkdir()
    # what a run of another configuration leaves when it dies before finishing a shard
    (out / "config.json").write_text(json.dumps({"fingerprint": "another", "config": {"seed": 99}}))
    (out / "shards").mkdir()
    assert main(["generate", "intersection", "--n", "2", "--seed", "1", "--out", str(out), "--no-progress"]) == 0
    assert json.loads((out / "manifest.json").read_text())["counts"]["converged"] == 2


def test_duplicate_equilibrium_credits_the_strategy_of_the_kept_solution():
    from games.pmp.solve import Solver, SolverSettings, StartResult

    game = make_game("intersection")
    solver = Solver(game, SolverSettings())
    x0 = np.array([16.4721, 24.8473, 17.1302, 22.2621])
    sol = solver.solve(x0).chosen.sol
    result = StartResult(x0=x0, chosen=None)
    # the same equilibrium with slightly larger costs to go (lower values): found first, then replaced
    worse = type("Sol", (), {"status": 0, "y": sol.y + np.r_[np.zeros(len(sol.y) - 2), [1e-3, 1e-3]][:, None]})()
    assert solver._accept(worse, result, "first")
    assert solver._accept(sol, result, "second")
    assert len(result.equilibria) == 1 and result.equilibria[0].strategy == "second"
