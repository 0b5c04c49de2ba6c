"""A JupyterLab server and a headless Chromium for tests/test_browser.py.

`jupyterlab_server(repo)` starts JupyterLab on 127.0.0.1 (a free port, a random token) with
CI=true in its environment, on copies of the notebooks: the server's root is a temporary
folder whose `notebooks/` holds copies of the notebooks and whose other entries link to the
checkout's, so that the notebooks' relative paths (`../data`, ...) resolve as in the checkout,
and nothing the browser does can write into the notebooks themselves (autosave is also off).
The server is stopped when the `with` block ends, whatever happened in it.

`JupyterPage` drives one notebook in one browser tab the way a student does: open it, Run >
Run All Cells, wait for the kernel, and read back what is shown.
"""
from __future__ import annotations

import contextlib
import json
import os
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path

# Debian's Chromium in a closed network: no background connections, no first-run work.
CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync"]

# JupyterLab settings for the test's own (temporary) settings folder: no autosave (the copies
# stay as they were), no news or update checks (no network here, and no toast over the page).
LAB_SETTINGS = {
    "@jupyterlab/docmanager-extension/plugin.jupyterlab-settings": {"autosave": False},
    "@jupyterlab/apputils-extension/notification.jupyterlab-settings":
        {"fetchNews": "false", "checkForUpdates": False},
}


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _mirror(repo: Path, root: Path, notebooks: list[str]) -> None:
    """root/<entry> -> repo/<entry> for every top-level entry, but root/notebooks is a folder
    of copies of `notebooks` (the other entries of repo/notebooks linked)."""
    for entry in repo.iterdir():
        if entry.name != "notebooks":
            (root / entry.name).symlink_to(entry)
    (root / "notebooks").mkdir()
    for entry in (repo / "notebooks").iterdir():
        if entry.name in notebooks:
            shutil.copy2(entry, root / "notebooks" / entry.name)
        elif entry.name != ".ipynb_checkpoints":
            (root / "notebooks" / entry.name).symlink_to(entry)


class JupyterLab:
    def __init__(self, url: str, token: str, process: subprocess.Popen, log: Path):
        self.url, self.token, self.process, self.log = url, token, process, log

    def api(self, path: str, method: str = "GET"):
        request = urllib.request.Request(f"{self.url}{path}", method=method,
                                         headers={"Authorization": f"token {self.token}"})
        with urllib.request.urlopen(request, timeout=10) as response:
            body = response.read()
        return json.loads(body) if body else None

    def shut_down_kernels(self) -> None:
        for session in self.api("/api/sessions"):
            self.api(f"/api/sessions/{session['id']}", method="DELETE")

    def log_tail(self, characters: int = 3000) -> str:
        return self.log.read_text(errors="replace")[-characters:]


@contextlib.contextmanager
def jupyterlab_server(repo: Path, notebooks: list[str], start_timeout: float = 90):
    with tempfile.TemporaryDirectory(prefix="drlurban-lab-") as tmp:
        tmp = Path(tmp)
        root, settings, workspaces, runtime, config = (
            tmp / n for n in ("root", "settings", "workspaces", "runtime", "config"))
        for folder in (root, settings, workspaces, runtime, config):
            folder.mkdir()
        _mirror(repo, root, notebooks)
        for name, values in LAB_SETTINGS.items():
            (settings / name).parent.mkdir(parents=True, exist_ok=True)
            (settings / name).write_text(json.dumps(values))
        port, token = free_port(), secrets.token_hex(16)
        # the user's own Jupyter configuration (a password, another root) left out
        env = dict(os.environ, CI="true", JUPYTER_RUNTIME_DIR=str(runtime), JUPYTER_CONFIG_DIR=str(config))
        log = tmp / "jupyterlab.log"
        command = [sys.executable, "-m", "jupyterlab", "--no-browser", "--ServerApp.ip=127.0.0.1",
                   f"--ServerApp.port={port}", "--ServerApp.port_retries=0", "--ServerApp.allow_root=True",
                   f"--IdentityProvider.token={token}", f"--ServerApp.root_dir={root}",
                   f"--LabApp.user_settings_dir={settings}", f"--LabApp.workspaces_dir={workspaces}",
                   "--LabApp.expose_app_in_browser=True", "--LabApp.news_url=None",
                   "--LabApp.check_for_updates_class=jupyterlab.NeverCheckForUpdate"]
        with open(log, "wb") as out:
            process = subprocess.Popen(command, stdout=out, stderr=subprocess.STDOUT, env=env,
                                       cwd=root, start_new_session=True)
        lab = JupyterLab(f"http://127.0.0.1:{port}", token, process, log)
        try:
            deadline = time.monotonic() + start_timeout
            while True:
                if process.poll() is not None:
                    raise RuntimeError(f"JupyterLab exited with {process.returncode} at start:\n{lab.log_tail()}")
                try:
                    lab.api("/api/status")
                    break
                except OSError:
                    if time.monotonic() > deadline:
                        raise RuntimeError(f"JupyterLab did not answer within {start_timeout:.0f} s:\n{lab.log_tail()}")
                    time.sleep(0.5)
            yield lab
        finally:
            _stop(process)


def _stop(process: subprocess.Popen) -> None:
    """SIGTERM (the server shuts its kernels down), then SIGKILL to the server's own process
    group (started with start_new_session, so the group is the server and its kernels)."""
    if process.poll() is None:
        process.terminate()
        try:
            process.wait(timeout=15)
        except subprocess.TimeoutExpired:
            pass
    with contextlib.suppress(ProcessLookupError, PermissionError):
        os.killpg(process.pid, signal.SIGKILL)
    process.wait(timeout=15)


# What the notebook shows, read in the page through the application that
# --LabApp.expose_app_in_browser puts on window.jupyterapp.
_NOTEBOOK_STATE = """(path) => {
  const panel = Array.from(window.jupyterapp.shell.widgets('main')).find(w => w.context && w.context.path === path);
  if (!panel || !panel.content || !panel.content.model) return null;
  const kernel = panel.sessionContext.session && panel.sessionContext.session.kernel;
  const cells = [];
  const model = panel.content.model.cells;
  for (let i = 0; i < model.length; i++) {
    const cell = model.get(i);
    if (cell.type !== 'code') continue;
    const outputs = [];
    let widgetViews = 0;
    for (let j = 0; j < cell.outputs.length; j++) {
      const o = cell.outputs.get(j).toJSON();
      if (o.data && o.data['application/vnd.jupyter.widget-view+json']) widgetViews++;
      outputs.push(o.output_type === 'error'
        ? {output_type: 'error', ename: o.ename, evalue: o.evalue}
        : {output_type: o.output_type, name: o.name || null});
    }
    cells.push({index: i, execution_count: cell.executionCount, outputs: outputs, widget_views: widgetViews,
                source: cell.sharedModel.getSource().slice(0, 80)});
  }
  return {kernel: kernel ? kernel.status : null, cells: cells};
}"""

# SHA-256 of the bytes an <img> shows (a data: or blob: URL): what the student sees changes
# exactly when these change.
IMAGE_DIGEST = """async (img) => {
  if (!img.src) return null;
  const bytes = await (await fetch(img.src)).arrayBuffer();
  const digest = await crypto.subtle.digest('SHA-256', bytes);
  return Array.from(new Uint8Array(digest)).map(b => b.toString(16).padStart(2, '0')).join('');
}"""


class JupyterPage:
    def __init__(self, lab: JupyterLab, page, notebook: str):
        self.lab, self.page, self.name, self.path = lab, page, notebook, f"notebooks/{notebook}"

    def state(self):
        return self.page.evaluate(_NOTEBOOK_STATE, self.path)

    def open(self, timeout: float = 120):
        self.page.goto(f"{self.lab.url}/lab/tree/{self.path}?reset&token={self.lab.token}")
        self.page.wait_for_function("() => window.jupyterapp !== undefined", timeout=timeout * 1000)
        self.wait(lambda s: s is not None and s["kernel"] == "idle", timeout, "the kernel to start")

    def wait(self, condition, timeout: float, what: str):
        deadline = time.monotonic() + timeout
        while True:
            state = self.state()
            if condition(state):
                return state
            if time.monotonic() > deadline:
                raise AssertionError(f"waited {timeout:.0f} s for {what}; notebook state: {state}")
            self.page.wait_for_timeout(500)

    def menu(self, top: str, item: str):
        self.page.locator(".lm-MenuBar-itemLabel", has_text=top).first.click()
        self.page.locator(".lm-Menu-item:visible", has_text=item).first.click()

    def run_all(self, timeout: float = 300):
        """Edit > Clear Outputs of All Cells (outputs saved in the file can't pass for this
        run's), then Run > Run All Cells; returns the state once every code cell has run (or
        one has failed) and the kernel is idle again."""
        self.menu("Edit", "Clear Outputs of All Cells")
        self.wait(lambda s: all(c["execution_count"] is None and not c["outputs"] for c in s["cells"]),
                  10, "the outputs to clear")
        self.menu("Run", "Run All Cells")

        def done(state):
            if state is None or state["kernel"] != "idle":
                return False
            failed = any(o["output_type"] == "error" for c in state["cells"] for o in c["outputs"])
            return failed or all(c["execution_count"] is not None for c in state["cells"])

        self.page.wait_for_timeout(1000)  # the kernel turns busy with the first cell
        return self.wait(done, timeout, "all cells to run")

    def image_digest(self, locator) -> str | None:
        return locator.evaluate(IMAGE_DIGEST)

    def wait_image_change(self, locator, before: str, timeout: float = 60) -> str:
        deadline = time.monotonic() + timeout
        while True:
            if locator.count():
                now = self.image_digest(locator)
                if now is not None and now != before:
                    return now
            if time.monotonic() > deadline:
                raise AssertionError(f"the figure did not change within {timeout:.0f} s")
            self.page.wait_for_timeout(250)
