"""The study pages in a real browser: headless Chromium (Debian's ``chromium``), driven over Chrome's DevTools
protocol (a websocket, spoken with aiohttp).

Test 1 opens generated pages as files: no console error, every image loaded (the page's own check, ``data-check``
on ``<html>``), the claims ledger there, the index's link followed. Test 2 starts ``mlflow server`` on a small store
of one study (tests/test_report.py's ``make_store``: a parent run carrying the study's page, a training run and two
evaluations, no training), on 127.0.0.1 and a free port, stopped at the end, and checks the experiment list, the
study's runs in its saved view (the reader's columns) and the parent run's page in MLflow's artifact view.

Each keeps screenshots in its tmp folder and prints their paths. Where ``chromium`` is missing, the session's
first browser test installs it with apt-get when it runs as root (CI), else skips with the reason.
"""

import asyncio
import base64
import json
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import pytest
from test_report import make_results, make_store

from pipelines.planning.config import ROOT
from pipelines.reporting import report

pytestmark = [pytest.mark.browser, pytest.mark.slow]
#: How long a page or the MLflow server may take on a busy two-core machine.
LOAD_S, SERVER_S = 120.0, 300.0


@pytest.fixture(scope="session")
def chromium() -> str:
    """The path of Debian's chromium, installed with apt-get when missing (as root); else the test is skipped."""
    found = shutil.which("chromium")
    if found is not None:
        return found
    if os.geteuid() != 0 or shutil.which("apt-get") is None:
        pytest.skip("no chromium: install Debian's package (apt-get install chromium) to run the browser tests")
    env = {**os.environ, "DEBIAN_FRONTEND": "noninteractive"}
    for command in (["apt-get", "update", "-q"], ["apt-get", "install", "-y", "-q", "chromium"]):
        subprocess.run(command, check=True, env=env, stdout=subprocess.DEVNULL, timeout=900)
    found = shutil.which("chromium")
    assert found is not None, "apt-get installed chromium, yet no chromium is on the PATH"
    return found


class Chromium:
    """A headless Chromium and one page of it, over the DevTools protocol: open a URL, evaluate JavaScript in the
    page (or in its frames), take a screenshot; every console error and uncaught exception is kept in ``errors``."""

    def __init__(self, binary: str, profile: Path, size: tuple[int, int] = (1300, 1600)) -> None:
        flags = ["--headless", "--no-sandbox", "--disable-gpu", "--no-first-run", "--hide-scrollbars"]
        port = ["--remote-debugging-address=127.0.0.1", "--remote-debugging-port=0"]  # loopback, a free port
        command = [binary, *flags, *port, f"--user-data-dir={profile}", f"--window-size={size[0]},{size[1]}"]
        self.process = subprocess.Popen(
            [*command, "about:blank"], stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True
        )
        self.errors: list[str] = []
        self.frames: list[str] = []  # the sessions of out-of-process frames (a sandboxed iframe is one)
        self.contexts: list[tuple[str | None, int]] = []  # (session, execution context) of every frame in process
        self.loop = asyncio.new_event_loop()
        self.next_id = 0
        self.loop.run_until_complete(self._connect(self._endpoint()))

    def _endpoint(self) -> str:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            line = self.process.stderr.readline()
            found = re.search(r"DevTools listening on (ws://\S+)", line)
            if found:
                return found.group(1)
            if not line and self.process.poll() is not None:
                break
        raise RuntimeError("chromium did not start its DevTools endpoint")

    async def _connect(self, url: str) -> None:
        import aiohttp  # deferred: only the browser tests speak the DevTools protocol

        self.http = aiohttp.ClientSession()
        self.ws = await self.http.ws_connect(url, max_msg_size=0)
        targets = (await self._call("Target.getTargets"))["targetInfos"]
        page = next(t["targetId"] for t in targets if t["type"] == "page")
        self.page = (await self._call("Target.attachToTarget", {"targetId": page, "flatten": True}))["sessionId"]
        for method in ("Page.enable", "Runtime.enable", "Log.enable"):
            await self._call(method, session=self.page)
        auto = {"autoAttach": True, "waitForDebuggerOnStart": False, "flatten": True}
        await self._call("Target.setAutoAttach", auto, self.page)

    async def _call(self, method: str, params: dict | None = None, session: str | None = None) -> dict:
        self.next_id += 1
        message = {"id": self.next_id, "method": method, "params": params or {}}
        if session is not None:
            message["sessionId"] = session
        await self.ws.send_str(json.dumps(message))
        while True:
            reply = json.loads((await asyncio.wait_for(self.ws.receive(), LOAD_S)).data)
            if reply.get("id") == self.next_id:
                if "error" in reply:
                    raise RuntimeError(f"{method}: {reply['error']}")
                return reply.get("result", {})
            await self._event(reply)

    async def _event(self, message: dict) -> None:
        method, params, session = message.get("method"), message.get("params", {}), message.get("sessionId")
        if method == "Runtime.exceptionThrown":
            self.errors.append(f"exception: {params['exceptionDetails'].get('text')}")
        elif method == "Runtime.consoleAPICalled" and params.get("type") in ("error", "assert"):
            self.errors.append(
                "console: " + " ".join(str(a.get("value", a.get("description"))) for a in params["args"])
            )
        elif method == "Log.entryAdded" and params["entry"]["level"] == "error":
            self.errors.append(f"log: {params['entry'].get('text')} {params['entry'].get('url', '')}")
        elif method == "Runtime.executionContextCreated":
            self.contexts.append((session, params["context"]["id"]))
        elif method == "Target.attachedToTarget" and params["targetInfo"]["type"] == "iframe":
            self.frames.append(params["sessionId"])  # its console too; the reply is read (and dropped) later
            message = {"id": 10**6 + len(self.frames), "method": "Runtime.enable", "sessionId": params["sessionId"]}
            await self.ws.send_str(json.dumps(message))

    def call(self, method: str, params: dict | None = None, session: str | None = None) -> dict:
        return self.loop.run_until_complete(self._call(method, params, session or self.page))

    def evaluate(self, expression: str, session: str | None = None, context: int | None = None):
        params = {"expression": expression, "returnByValue": True, "awaitPromise": True}
        if context is not None:
            params["contextId"] = context
        result = self.call("Runtime.evaluate", params, session)
        return result.get("result", {}).get("value")

    def open(self, url: str) -> None:
        self.contexts.clear()
        self.call("Page.navigate", {"url": url})
        self.wait_for("document.readyState === 'complete'", f"{url} did not load")

    def wait_for(self, expression: str, what: str, timeout: float = LOAD_S):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            value = self.evaluate(expression)
            if value:
                return value
            self.loop.run_until_complete(asyncio.sleep(0.5))
        raise AssertionError(f"{what} (waited {timeout:.0f} s)")

    def in_frames(self, expression: str) -> list:
        """``expression`` evaluated in every frame: out-of-process ones (their own sessions) and every execution
        context of the page's process, its own document's too (a context that is gone answers nothing)."""
        values = []
        for session in self.frames:
            try:
                values.append(self.evaluate(expression, session))
            except RuntimeError:
                continue
        for session, context in self.contexts:
            try:
                values.append(self.evaluate(expression, session, context))
            except RuntimeError:
                continue
        return values

    def screenshot(self, path: Path, full_page: bool = False) -> Path:
        shot = self.call("Page.captureScreenshot", {"format": "png", "captureBeyondViewport": full_page})
        path.write_bytes(base64.b64decode(shot["data"]))
        print(f"screenshot: {path}")
        return path

    def close(self) -> None:
        async def close() -> None:
            await self.ws.close()
            await self.http.close()

        self.loop.run_until_complete(close())
        self.loop.close()
        self.process.terminate()
        self.process.wait(timeout=30)


@pytest.fixture
def browser(chromium, tmp_path):
    page = Chromium(chromium, tmp_path / "profile")
    yield page
    page.close()


CHECK = "document.documentElement.getAttribute('data-check') !== 'pending'"
STATE = (
    "JSON.stringify(Object.fromEntries(['data-check', 'data-images', 'data-images-broken', 'data-errors', "
    "'data-error-list'].map(k => [k, document.documentElement.getAttribute(k)])))"
)


def _checked(browser: Chromium, url: str) -> dict:
    """Open a study page and return its own check: every image decoded, no error, no blocked fetch."""
    browser.open(url)
    browser.wait_for(CHECK, f"{url}: the page's check did not run")
    return json.loads(browser.evaluate(STATE))


def test_a_report_loads_every_image_without_an_error(browser, tmp_path):
    results = make_results(tmp_path)
    report.write_all(results)
    pages = [results / "report.html", ROOT / "results" / "report.html"]  # a fixture's page and a committed one
    for page in pages:
        state = _checked(browser, page.as_uri())
        assert state["data-check"] == "ok", state
        assert int(state["data-images"]) >= 3 and state["data-images-broken"] == "0", state
        assert browser.evaluate("document.querySelectorAll('#claims table td.verdict').length") >= 2
        assert browser.evaluate("document.querySelector('#table1 table') !== null")
    assert browser.errors == []
    browser.open((ROOT / "results" / "report.html").as_uri())
    browser.screenshot(tmp_path / "report.png")
    state = _checked(browser, (ROOT / "results" / "index.html").as_uri())
    assert state["data-check"] == "ok", state
    browser.screenshot(tmp_path / "index.png")
    links = browser.evaluate("Array.from(document.querySelectorAll('a.open')).map(a => a.href)")
    assert len(links) == len(report.study_folders(ROOT / "results", report.all_studies()))
    state = _checked(browser, links[1])  # a relative link of the index, followed
    assert state["data-check"] == "ok", state
    crowd = next(link for link in links if link.endswith("/crowd/report.html"))  # a command's own study
    state = _checked(browser, crowd)
    assert state["data-check"] == "ok" and state["data-images-broken"] == "0", state
    assert browser.evaluate("document.querySelectorAll('#claims table td.verdict').length") == 13
    assert browser.evaluate("document.querySelector('#per-seed img') !== null")  # the per-seed dots of runs.csv
    browser.screenshot(tmp_path / "crowd.png")
    assert browser.errors == []


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def mlflow_ui(tmp_path):
    """``mlflow server`` on a small store of one study (127.0.0.1, a free port), stopped at the end."""
    results = make_results(tmp_path)
    store = make_store(tmp_path, results)
    port = _free_port()
    mlflow = Path(sys.executable).parent / "mlflow"
    where = ["--host", "127.0.0.1", "--port", str(port), "--workers", "1"]
    command = [str(mlflow), "server", "--backend-store-uri", store["uri"], *where]
    log = (tmp_path / "mlflow-server.log").open("w")
    server = subprocess.Popen(command, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
    url = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + SERVER_S
        while True:
            try:
                with urllib.request.urlopen(f"{url}/health", timeout=5):
                    break
            except OSError:
                assert server.poll() is None and time.monotonic() < deadline, f"mlflow server did not start: {log.name}"
                time.sleep(1)
        yield {"url": url, **store}
    finally:
        os.killpg(server.pid, signal.SIGTERM)  # its own session: the server and the workers it started
        server.wait(timeout=60)
        log.close()


def test_the_mlflow_ui_shows_the_study_its_runs_and_its_page(browser, mlflow_ui, tmp_path):
    url, experiment, parent = mlflow_ui["url"], mlflow_ui["experiment_id"], mlflow_ui["parent"]
    text = "document.body ? document.body.innerText : ''"
    browser.open(f"{url}/#/experiments")
    browser.wait_for(f"({text}).includes('paper_smoke')", "the experiment list shows no paper_smoke")
    browser.screenshot(tmp_path / "mlflow-experiments.png")
    browser.open(f"{url}/#/experiments/{experiment}/runs?viewStateShareKey=safenav-evaluations")
    browser.wait_for(f"({text}).includes('eval/collision_rate')", "the saved view shows no eval/collision_rate column")
    assert "Study table1" in browser.evaluate(text)  # the experiment's description
    browser.wait_for(f"({text}).includes('table1 · smoke budget · 3 seeds')", "no parent run named as a sentence")
    expand = "document.querySelector('button[data-component-id*=\"runnamecellrenderer\"]')"
    browser.wait_for(f"{expand} !== null", "no button expands the parent run")
    browser.evaluate(f"{expand}.click()")
    browser.wait_for(
        f"({text}).includes('aware · seed 3 · masked position')", "the parent's runs are not named as sentences"
    )
    for column in ("eval/goal_rate", "eval/uncertainty_sum_var"):
        assert column in browser.evaluate(text)
    browser.screenshot(tmp_path / "mlflow-runs.png")
    browser.open(f"{url}/#/experiments/{experiment}/runs/{parent}/artifacts/results/report.html")
    browser.wait_for("document.querySelector('iframe.mlflow-html-iframe') !== null", "no HTML view of report.html")
    deadline = time.monotonic() + LOAD_S
    while "ok" not in browser.in_frames("document.documentElement.getAttribute('data-check')"):
        assert time.monotonic() < deadline, "the page in MLflow's artifact view did not check out ok"
        browser.loop.run_until_complete(asyncio.sleep(0.5))
    assert "failed" not in browser.in_frames("document.documentElement.getAttribute('data-check')")
    browser.screenshot(tmp_path / "mlflow-report.png")
