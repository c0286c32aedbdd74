"""Helpers of the browser test: the explorer server as a subprocess (always stopped by its
process id), headless Chromium through Selenium (Debian's ``chromium`` and ``chromium-driver``),
and reading what the page plots from its Bokeh models.

Also a script: ``python tests/_browser.py figures/explorer.png`` writes the README screenshot of
the explorer at Table 3.
"""
from __future__ import annotations

import contextlib
import json
import os
import queue
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CHROMIUM = "/usr/bin/chromium"
CHROMEDRIVER = "/usr/bin/chromedriver"
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync"]


def missing() -> str | None:
    """Why the browser test cannot run here, or None."""
    for path, pkg in ((CHROMIUM, "chromium"), (CHROMEDRIVER, "chromium-driver")):
        if not os.path.exists(path):
            return f"{path} is absent (apt-get install chromium chromium-driver)"
    return None


def _stop(pid, timeout=20.0):
    """Stop a process by its id: SIGTERM, then SIGKILL after ``timeout`` [s]."""
    try:
        os.kill(pid, signal.SIGTERM)
    except ProcessLookupError:
        return
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        try:
            done, _ = os.waitpid(pid, os.WNOHANG)
        except ChildProcessError:
            return
        if done:
            return
        time.sleep(0.05)
    with contextlib.suppress(ProcessLookupError):
        os.kill(pid, signal.SIGKILL)
    with contextlib.suppress(ChildProcessError):
        os.waitpid(pid, 0)


@contextlib.contextmanager
def explorer_server(*args, timeout=120.0):
    """Run ``reliefvalve explore --json ARGS``; yield ``(process, url)``; stop it by its pid."""
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([ROOT] + [p for p in [os.environ.get("PYTHONPATH")] if p]))
    proc = subprocess.Popen([sys.executable, "-m", "reliefvalve_lti", "explore", "--json", *args], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    lines = queue.Queue()
    threading.Thread(target=lambda: [lines.put(line) for line in proc.stdout], daemon=True).start()
    err = []
    threading.Thread(target=lambda: [err.append(line) for line in proc.stderr], daemon=True).start()
    try:
        try:
            first = lines.get(timeout=timeout)
        except queue.Empty:
            raise RuntimeError(f"the explorer did not print its address in {timeout:g} s; stderr: {''.join(err)}")
        url = json.loads(first)["url"]
        yield proc, url
    finally:
        _stop(proc.pid)
        proc.wait(timeout=30)
        proc.stderr_text = "".join(err)


@contextlib.contextmanager
def chromium(size=(1360, 1000)):
    """A headless Chromium driven by Selenium, with a fresh profile; quit (and its driver stopped
    by its pid) at the end."""
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service
    profile = tempfile.mkdtemp(prefix="rv-chromium-")
    opts = webdriver.ChromeOptions()
    opts.binary_location = CHROMIUM
    for flag in FLAGS + [f"--user-data-dir={profile}", f"--window-size={size[0]},{size[1]}"]:
        opts.add_argument(flag)
    service = Service(CHROMEDRIVER)
    driver = webdriver.Chrome(service=service, options=opts)
    try:
        yield driver
    finally:
        try:
            driver.quit()
        finally:
            proc = getattr(service, "process", None)
            if proc is not None and proc.poll() is None:
                _stop(proc.pid)
            shutil.rmtree(profile, ignore_errors=True)


_JS_MODEL = ("const d = window.Bokeh && Bokeh.documents.length ? Bokeh.documents[0] : null;"
             "const m = d ? d.get_model_by_name(arguments[0]) : null;")


def model_text(driver, name):
    """``text`` of the named Bokeh model of the page (None before the page is ready)."""
    return driver.execute_script(_JS_MODEL + "return m ? m.text : null;", name)


def model_data(driver, name):
    """``data`` of the named ColumnDataSource of the page, as ``{column: list}``."""
    return driver.execute_script(
        _JS_MODEL + "if (!m) return null; const out = {};"
        "for (const [k, v] of Object.entries(m.data)) out[k] = Array.from(v); return out;", name)


def slider_value(driver, css_class):
    """Value of the Bokeh slider with the CSS class ``css_class``."""
    return driver.execute_script(
        "for (const m of Bokeh.documents[0].all_models) if (m.css_classes && m.css_classes.includes(arguments[0]))"
        " return m.value; return null;", css_class)


def slider_handle(driver, css_class):
    """The drag handle of the slider with the CSS class ``css_class`` (inside shadow roots)."""
    return driver.execute_script("""
        function find(root, sel) {
            const r = root.querySelector(sel); if (r) return r;
            for (const el of root.querySelectorAll('*')) {
                if (el.shadowRoot) { const x = find(el.shadowRoot, sel); if (x) return x; }
            }
            return null;
        }
        const host = find(document, '.' + arguments[0]);
        return host ? find(host.shadowRoot || host, '.noUi-handle') : null;""", css_class)


def wait_until(pred, timeout=60.0, interval=0.1):
    """Poll ``pred()`` until it returns a truthy value; return it (None on time-out)."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        v = pred()
        if v:
            return v
        time.sleep(interval)
    return None


def screenshot(path, *server_args):
    """Serve the explorer, open it in headless Chromium and save a screenshot to ``path`` (PNG)."""
    with explorer_server(*server_args) as (_, url), chromium() as driver:
        driver.get(url)
        if not wait_until(lambda: model_text(driver, "verdict"), 90) or not wait_until(
                lambda: (model_data(driver, "step") or {}).get("t"), 90):
            raise RuntimeError("the explorer page did not show its views")
        time.sleep(1.0)      # let the figures finish drawing
        driver.save_screenshot(os.fspath(path))
    return path


if __name__ == "__main__":  # pragma: no cover
    out = sys.argv[1] if len(sys.argv) > 1 else os.path.join(ROOT, "figures", "explorer.png")
    print(screenshot(out))
