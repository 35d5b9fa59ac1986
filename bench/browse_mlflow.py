"""Check in a real browser that a finished study shows in the MLflow UI as nashlab promises.

    python bench/browse_mlflow.py [--workdir DIR] [--screenshot docs/figures/mlflow_comparison.png]

Without ``--workdir`` it first makes a store itself: the shipped ``compare-default`` shrunk to test size
(``tests/sweeps/conftest.py::shrink``: a few starts, 60 steps), two methods x one seed, run with
``python -m service.cli compare FILE --workdir DIR --workers 1`` (about 40 s here).

Then it starts ``mlflow server`` on a free loopback port over the store (``MLFLOW_SERVER_ENABLE_JOB_EXECUTION
=false``: the GenAI job runner otherwise starts ten processes and 2.5 GB), opens the link nashlab prints
(``service.sweep_cmd.experiment_link``) in headless Chromium driven over the DevTools protocol (through
aiohttp's websocket client, already a pinned dependency), and checks what a user sees:

* the "Send your first trace" GenAI onboarding page is not shown;
* every study parent run (tag ``nashlab.role=study``) is listed by name, with the expander of a run that has
  children (MLflow lists children collapsed under their parent);
* after clicking each parent's expander, every child run is listed by name.

As a control it also loads the bare experiment URL (no ``workflowType``) in a fresh profile and reports
whether MLflow shows the onboarding page there (it does in 3.18: that is why the link carries the query).
The screenshot (parents expanded) goes to ``--screenshot``. One PASS/FAIL line; exit 0 on pass, 1 on fail,
2 when a tool is missing (nothing is ever installed) or ``--workdir`` holds no store. The server and the
browser are always stopped (bounded waits: SIGTERM to their process groups, SIGKILL after 10 s).
"""

from __future__ import annotations

import argparse
import asyncio
import base64
import importlib.util
import json
import os
import shutil
import socket
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path

from service.ui_cmd import stop as stop_group  # SIGTERM the process group, SIGKILL after a grace

ROOT = Path(__file__).resolve().parent.parent
CHROMIUM = "/usr/bin/chromium"
# without the background-networking flags Chromium keeps dialling Google services on a closed network
CHROMIUM_FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                  "--disable-background-networking", "--disable-component-update", "--disable-sync"]
ONBOARDING = "Send your first trace"
# the run-name cell's expand/collapse button (MLflow 3.18's RunNameCellRenderer)
EXPANDER = 'button[data-component-id*="runnamecellrenderer"]'
ASSISTANT_CLOSE = 'button[data-component-id="mlflow.assistant.chat_panel.close"]'


def missing_tools(make: bool) -> list[str]:
    """What this script needs and cannot find, each with the command that installs it (``make``: the tiny
    comparison is made here, through the test helper ``shrink``, which needs pytest)."""
    missing = []
    if make and importlib.util.find_spec("pytest") is None:
        missing.append("pytest: not importable (the tiny comparison uses tests/sweeps/conftest.py::shrink); "
                       "`pip install -r requirements.lock`, or give --workdir")
    if not Path(CHROMIUM).is_file():
        missing.append(f"{CHROMIUM}: not installed; install it with `sudo apt-get install chromium`")
    if shutil.which("mlflow") is None:
        missing.append("mlflow: no `mlflow` command on PATH; activate the project's virtualenv "
                       "(`pip install -r requirements.lock`)")
    if importlib.util.find_spec("aiohttp") is None:
        missing.append("aiohttp: not importable (drives Chromium over the DevTools protocol); "
                       "`pip install aiohttp==3.14.5` (the pin of requirements.lock)")
    return missing


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def make_store(workdir: Path) -> None:
    """A finished tiny comparison in ``workdir``: two methods x one seed of the shipped default."""
    spec_path = ROOT / "tests" / "sweeps" / "conftest.py"
    module_spec = importlib.util.spec_from_file_location("sweep_conftest", spec_path)
    conftest = importlib.util.module_from_spec(module_spec)
    module_spec.loader.exec_module(conftest)
    raw = conftest.shrink("compare-default", seeds=[0]).model_dump(mode="json")
    raw["methods"] = raw["methods"][:2]
    spec_file = workdir / "browse-spec.json"
    workdir.mkdir(parents=True, exist_ok=True)
    spec_file.write_text(json.dumps(raw, indent=1))
    print(f"making a tiny comparison ({', '.join(m['label'] for m in raw['methods'])} x seed 0) in {workdir}",
          flush=True)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")]))}
    done = subprocess.run([sys.executable, "-m", "service.cli", "compare", str(spec_file), "--workdir",
                           str(workdir), "--workers", "1"], cwd=ROOT, env=env, capture_output=True, text=True,
                          timeout=600)
    if done.returncode:
        raise RuntimeError(f"the tiny comparison failed (exit {done.returncode}):\n{done.stderr[-3000:]}")


def study_runs(stores) -> dict[str, list[str]]:
    """``{parent run name: [child run names]}`` of every study in the store."""
    from mlflow.tracking import MlflowClient

    client = MlflowClient(tracking_uri=stores.tracking_uri)
    experiment = client.get_experiment_by_name(stores.experiment)
    if experiment is None:
        raise RuntimeError(f"--workdir: no MLflow experiment {stores.experiment!r} in {stores.tracking_uri}")
    runs = client.search_runs([experiment.experiment_id], max_results=1000)
    names = {run.info.run_id: run.info.run_name for run in runs}
    studies = {run.info.run_id: [] for run in runs if run.data.tags.get("nashlab.role") == "study"}
    for run in runs:
        parent = run.data.tags.get("mlflow.parentRunId")
        if parent in studies:
            studies[parent].append(run.info.run_name)
    if not studies:
        raise RuntimeError(f"--workdir: no study parent run (tag nashlab.role=study) in {stores.tracking_uri}")
    return {names[parent]: sorted(children) for parent, children in studies.items()}


class Server:
    """``mlflow server`` over the store on a free loopback port, in its own process group (stopped whole)."""

    def __init__(self, tracking_uri: str, log_file: Path):
        self.port = free_port()
        env = {**os.environ, "MLFLOW_SERVER_ENABLE_JOB_EXECUTION": "false", "MLFLOW_DISABLE_TELEMETRY": "true"}
        self.log = open(log_file, "w")
        self.proc = subprocess.Popen(["mlflow", "server", "--backend-store-uri", tracking_uri, "--host",
                                      "127.0.0.1", "--port", str(self.port)], env=env, stdout=self.log,
                                     stderr=subprocess.STDOUT, start_new_session=True)
        self.base = f"http://127.0.0.1:{self.port}"

    def wait_healthy(self, timeout: float = 90.0) -> None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                raise RuntimeError(f"mlflow server exited with {self.proc.returncode}; see {self.log.name}")
            try:
                with urllib.request.urlopen(self.base + "/health", timeout=2) as answer:
                    if answer.status == 200:
                        return
            except OSError:
                pass
            time.sleep(0.5)
        raise RuntimeError(f"mlflow server: /health did not answer within {timeout:.0f} s; see {self.log.name}")

    def stop(self) -> None:
        stop_group(self.proc)
        self.log.close()


class Browser:
    """Headless Chromium with a fresh profile and a DevTools endpoint on a port it picks itself."""

    def __init__(self, scratch: Path):
        self.profile = Path(tempfile.mkdtemp(prefix="chromium-", dir=scratch))
        self.proc = subprocess.Popen([CHROMIUM, *CHROMIUM_FLAGS, f"--user-data-dir={self.profile}",
                                      "--remote-debugging-port=0", "--window-size=1600,900", "about:blank"],
                                     stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)

    def page_socket(self, timeout: float = 30.0) -> str:
        """The websocket URL of the browser's page (Chromium writes its port into the profile)."""
        active = self.profile / "DevToolsActivePort"
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                raise RuntimeError(f"chromium exited with {self.proc.returncode} before its DevTools answered")
            if active.is_file() and active.read_text().strip():
                port = active.read_text().split()[0]
                try:
                    with urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=2) as answer:
                        pages = [t for t in json.load(answer) if t["type"] == "page"]
                    if pages:
                        return pages[0]["webSocketDebuggerUrl"]
                except OSError:
                    pass
            time.sleep(0.3)
        raise RuntimeError(f"chromium: no DevTools page within {timeout:.0f} s")

    def stop(self) -> None:
        stop_group(self.proc)
        shutil.rmtree(self.profile, ignore_errors=True)


class Page:
    """The few DevTools calls this check needs: navigate, evaluate, screenshot."""

    def __init__(self, ws):
        self.ws, self.next_id = ws, 0

    async def call(self, method: str, timeout: float = 30.0, **params):
        self.next_id += 1
        await self.ws.send_json({"id": self.next_id, "method": method, "params": params})
        async with asyncio.timeout(timeout):
            while True:
                message = await self.ws.receive_json()
                if message.get("id") == self.next_id:
                    if "error" in message:
                        raise RuntimeError(f"DevTools {method}: {message['error']}")
                    return message.get("result", {})

    async def js(self, expression: str):
        result = await self.call("Runtime.evaluate", expression=expression, returnByValue=True, awaitPromise=True)
        return result.get("result", {}).get("value")

    async def wait_for(self, expression: str, timeout: float = 30.0):
        """Poll ``expression`` until it is truthy; its last value (falsy when the wait ran out)."""
        deadline = time.monotonic() + timeout
        while True:
            value = await self.js(expression)
            if value or time.monotonic() > deadline:
                return value
            await asyncio.sleep(0.5)


def row_names_js() -> str:
    """The run names listed in the runs table (each run name is the text of a link to the run's page)."""
    return "[...document.querySelectorAll('a[href*=\"/runs/\"]')].map(a => a.textContent.trim())"


def all_listed_js(names: list[str]) -> str:
    """True when every one of ``names`` is listed in the runs table."""
    return f"(() => {{ const n = {row_names_js()}; return {json.dumps(names)}.every(x => n.includes(x)); }})()"


def expand_js(parent: str) -> str:
    """Click the expander in the row whose run-name link reads ``parent``; true when one was found."""
    return f"""(() => {{
      const link = [...document.querySelectorAll('a[href*="/runs/"]')]
        .find(a => a.textContent.trim() === {json.dumps(parent)});
      const cell = link && link.closest('[role="gridcell"]');
      const button = cell && cell.querySelector('{EXPANDER}');
      if (!button) return false;
      button.click();
      return true;
    }})()"""


async def tidy_for_picture(page: Page) -> None:
    """The assistant panel a fresh profile opens, closed so the picture shows the table (checks are done)."""
    await page.js(f"document.querySelector('{ASSISTANT_CLOSE}')?.click()")
    await asyncio.sleep(1.0)  # let the expanded rows paint


async def check_page(socket_url: str, link: str, studies: dict[str, list[str]], screenshot: Path) -> list[str]:
    """What a user sees at ``link``, as a list of findings (``FAIL: ...`` for every broken promise)."""
    import aiohttp

    findings = []
    async with aiohttp.ClientSession() as session, session.ws_connect(socket_url, max_msg_size=0) as ws:
        page = Page(ws)
        await page.call("Page.enable")
        await page.call("Emulation.setDeviceMetricsOverride", width=1600, height=900, deviceScaleFactor=1,
                        mobile=False)
        await page.call("Page.navigate", url=link)
        shown = await page.wait_for(all_listed_js(list(studies)))
        names = await page.js(row_names_js()) or []
        onboarding = await page.js(f"document.body.innerText.includes({json.dumps(ONBOARDING)})")
        findings.append(f"FAIL: {ONBOARDING!r} onboarding shown" if onboarding else "no GenAI onboarding")
        for parent, children in studies.items():
            if parent not in names:
                findings.append(f"FAIL: parent {parent!r} not listed (listed: {names})")
                continue
            hidden = [c for c in children if c not in names]
            findings.append(f"parent {parent!r} listed, {len(hidden)} of {len(children)} children collapsed")
            if not hidden:  # listed already (expanding now would collapse them)
                continue
            if not await page.js(expand_js(parent)):
                findings.append(f"FAIL: parent {parent!r} shows no expander for its {len(children)} children")
                continue
            await page.wait_for(all_listed_js(children))
            names = await page.js(row_names_js()) or []
            missing = [c for c in children if c not in names]
            findings.append(f"FAIL: after expanding {parent!r}, children not listed: {missing}" if missing
                            else f"all {len(children)} children listed after expanding")
        if not shown:
            findings.append("FAIL: the runs table did not show every parent within 30 s")
        await tidy_for_picture(page)
        shot = await page.call("Page.captureScreenshot", format="png")
        screenshot.parent.mkdir(parents=True, exist_ok=True)
        screenshot.write_bytes(base64.b64decode(shot["data"]))
    return findings


def bare_url_shows_onboarding(link: str, scratch: Path) -> bool:
    """The control: the experiment URL without ``workflowType``, in a fresh profile, dumped after 15 s."""
    bare = link.split("?", 1)[0]
    profile = tempfile.mkdtemp(prefix="chromium-bare-", dir=scratch)
    try:
        done = subprocess.run([CHROMIUM, *CHROMIUM_FLAGS, f"--user-data-dir={profile}",
                               "--virtual-time-budget=15000", "--dump-dom", bare], capture_output=True, text=True,
                              timeout=90, start_new_session=True)
        return ONBOARDING in done.stdout
    finally:
        shutil.rmtree(profile, ignore_errors=True)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--workdir", help="a finished study's work directory, its embedded store (mlflow.db) "
                        "browsed (default: make a tiny comparison in a temporary directory)")
    parser.add_argument("--experiment", default=None, help="MLflow experiment name (default: nashlab's)")
    parser.add_argument("--screenshot", default=str(ROOT / "docs" / "figures" / "mlflow_comparison.png"))
    args = parser.parse_args(argv)

    missing = missing_tools(make=not args.workdir)
    if missing:
        print("MISSING: " + "; ".join(missing))
        return 2
    os.environ.setdefault("MLFLOW_DISABLE_TELEMETRY", "true")
    from configs.workdir import default_tracking_uri
    from service.sweep_cmd import experiment_link
    from sweeps.runner import Stores
    from sweeps.study import default_storage

    if args.workdir and not (Path(args.workdir) / "mlflow.db").is_file():
        # checked here: opening a missing sqlite store would create an empty one in the user's directory
        print(f"--workdir: no mlflow.db in {args.workdir}; give the work directory of a finished sweep or comparison")
        return 2
    scratch = Path(tempfile.mkdtemp(prefix="browse-mlflow-"))
    server = browser = None
    try:
        workdir = Path(args.workdir) if args.workdir else scratch / "work"
        if not args.workdir:
            make_store(workdir)
        stores = Stores(workdir, default_storage(workdir), default_tracking_uri(workdir),
                        *([args.experiment] if args.experiment else []))
        studies = study_runs(stores)
        server = Server(stores.tracking_uri, scratch / "mlflow-server.log")
        server.wait_healthy()
        link = experiment_link(stores, base=server.base)  # the link nashlab prints, with this server's port
        browser = Browser(scratch)
        findings = asyncio.run(check_page(browser.page_socket(), link, studies, Path(args.screenshot)))
        findings.append("bare URL shows onboarding (link form needed)" if bare_url_shows_onboarding(link, scratch)
                        else "bare URL shows no onboarding (workflowType no longer needed)")
    except (RuntimeError, OSError, subprocess.TimeoutExpired, TimeoutError) as error:
        print(f"FAIL: {error}")
        return 1
    finally:
        for process in (browser, server):
            if process is not None:
                process.stop()
        shutil.rmtree(scratch, ignore_errors=True)
    failed = any(f.startswith("FAIL") for f in findings)
    print(f"{'FAIL' if failed else 'PASS'}: {link}: " + "; ".join(findings) + f"; screenshot {args.screenshot}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
