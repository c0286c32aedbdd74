"""The explorer in a real browser: `reliefvalve explore` serves it, headless Chromium opens it, the
d_r2 slider is dragged, and the verdict and the plotted data become what the library computes for
the new d_r2; then the line-length slider is moved once, and the verdict becomes the library's for
the valve with that inlet line.  The server is stopped by its process id at the end, whatever happens."""
import html
import os

import numpy as np
import pytest

import _browser
from reliefvalve_lti import ValveParameters
from reliefvalve_lti.circuit import Circuit
from reliefvalve_lti.explorer import linear_views, step_view
from reliefvalve_lti.units import from_mm, to_mpa

pytest.importorskip("panel", reason="the explorer needs the 'explore' extra: pip install 'reliefvalve_lti[explore]'")
pytest.importorskip("selenium", reason="the browser test needs selenium (the 'test' extra)")
_why = _browser.missing()
pytestmark = [pytest.mark.slow, pytest.mark.skipif(_why is not None, reason=str(_why))]


def _views_of(d_r2_mm):
    p = ValveParameters().replace(d_r2=from_mm(d_r2_mm))
    return linear_views(p), step_view(p)


def test_dragging_d_r2_updates_the_views(tmp_path):
    from selenium.webdriver.common.action_chains import ActionChains
    with _browser.explorer_server() as (proc, url):
        assert url.startswith("http://127.0.0.1:")
        with _browser.chromium() as driver:
            driver.get(url)
            lin0, _ = _views_of(0.8)
            # Table 3 at 90 L/min first
            assert _browser.wait_until(lambda: _browser.model_text(driver, "verdict") == html.escape(
                lin0.verdict.text, quote=False), 90), \
                _browser.model_text(driver, "verdict")
            driver.save_screenshot(os.fspath(tmp_path / "explorer_table3.png"))

            handle = _browser.slider_handle(driver, "slider-d_r2")
            assert handle is not None, "no d_r2 slider handle on the page"
            chain = ActionChains(driver).click_and_hold(handle)
            for _ in range(12):                      # a drag to the left, many intermediate values
                chain = chain.move_by_offset(-8, 0).pause(0.02)
            chain.release().perform()

            d_new = _browser.wait_until(lambda: (lambda v: v if v is not None and abs(v - 0.8) > 0.2 else None)(
                _browser.slider_value(driver, "slider-d_r2")), 20)
            assert d_new is not None and 0.1 <= d_new < 0.6, d_new
            lin, stp = _views_of(d_new)
            assert lin.verdict.text != lin0.verdict.text
            shown = _browser.wait_until(
                lambda: _browser.model_text(driver, "verdict") == html.escape(lin.verdict.text, quote=False)
                and _browser.model_text(driver, "step_text") == html.escape(stp.text, quote=False), 60)
            assert shown, (d_new, _browser.model_text(driver, "verdict"), lin.verdict.text)

            poles = _browser.model_data(driver, "poles")
            np.testing.assert_allclose(poles["re"], lin.poles.real, rtol=1e-9)
            np.testing.assert_allclose(poles["im"], lin.poles.imag, rtol=1e-9, atol=1e-9)
            bode = _browser.model_data(driver, "bode")
            np.testing.assert_allclose(bode["omega"], lin.bode.omega, rtol=1e-15)
            for key, label in (("main", "main loop"), ("pilot", "pilot loop"), ("coupled", "p_s/Q (re DC)")):
                np.testing.assert_allclose(bode[f"mag_{key}"], lin.bode.magnitude_db[label], rtol=1e-9, atol=1e-9)
                np.testing.assert_allclose(bode[f"phase_{key}"], lin.bode.phase_deg[label], rtol=1e-9, atol=1e-9)
            step = _browser.model_data(driver, "step")
            t, p_s = stp.trace()
            np.testing.assert_allclose(step["t"], t, rtol=1e-15)
            # the solver works to rtol 1e-6 (simulation.DEFAULT_RTOL); two processes agree to ~1e-9 here
            np.testing.assert_allclose(step["p_s"], to_mpa(p_s), rtol=1e-6, atol=1e-9)
            shot = tmp_path / "explorer_moved.png"
            driver.save_screenshot(os.fspath(shot))
            assert shot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"

            # one move of the line-length slider (from 0, no line): the verdict of the valve with the line
            handle = _browser.slider_handle(driver, "slider-line_length")
            assert handle is not None, "no line-length slider handle on the page"
            ActionChains(driver).click_and_hold(handle).move_by_offset(60, 0).release().perform()
            length = _browser.wait_until(lambda: (lambda v: v if v else None)(
                _browser.slider_value(driver, "slider-line_length")), 20)
            assert length is not None and 0.0 < length <= 10.0, length
            p = ValveParameters().replace(d_r2=from_mm(d_new))
            with_line = linear_views(p, circuit=Circuit(line_length=length, line_diameter=16e-3))
            assert with_line.verdict.text != lin.verdict.text
            shown = _browser.wait_until(
                lambda: _browser.model_text(driver, "verdict") == html.escape(with_line.verdict.text, quote=False)
                and "inlet line (p_s at the valve)" in (_browser.model_text(driver, "step_text") or ""), 60)
            assert shown, (length, _browser.model_text(driver, "verdict"), with_line.verdict.text)
            driver.save_screenshot(os.fspath(tmp_path / "explorer_line.png"))
        assert proc.poll() is None          # the server served the whole session
    assert proc.returncode == 0 and "reliefvalve explorer: stopped" in proc.stderr_text
