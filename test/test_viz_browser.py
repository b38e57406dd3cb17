"""Headless-browser check: Debian's chromium loads the Rerun web viewer (served on 127.0.0.1
only) with a recording of the twin and renders it; the captures are docs/viewer.png (README)
and docs/spirometry_copd.png (the Spirometry tab of copd-all: the scooped forced limb).

Slow (20-40 s each: the web viewer renders with a software rasterizer); skipped when chromium is
not installed (``.ci/run`` installs it: ``apt-get install -y chromium``).
"""
import io
import time
from pathlib import Path

import numpy as np
import pytest

rr = pytest.importorskip("rerun")

from cdp import Browser, chromium_path  # noqa: E402
from waiting import scaled  # noqa: E402

from copd_twin.model.config import load_params, load_scenario  # noqa: E402
from copd_twin.model.loop import ClosedLoop  # noqa: E402
from copd_twin.model.scenario import spirometry_test  # noqa: E402
from copd_twin.viz.blueprint import WAVE_WINDOW, build_blueprint  # noqa: E402
from copd_twin.viz.logger import COMPARTMENT_COLORS, FLOW_VOLUME_COLORS, TwinLogger  # noqa: E402
from copd_twin.viz.sources import log_loop  # noqa: E402
from copd_twin.viz.server import ViewerServer, free_port  # noqa: E402

REPO = Path(__file__).resolve().parent.parent
SCREENSHOT = REPO / "docs" / "viewer.png"
SPIRO_SCREENSHOT = REPO / "docs" / "spirometry_copd.png"
LOAD_TIMEOUT = 240.0       # s (outer bound) for the viewer to load and render
# The software rasterizer's cost goes with the pixels: at 1280 x 800 the viewer renders in
# about 15 s alone (1600 x 1000: 25 s) and a screenshot costs ~1.5 s, so the page is looked
# at every few seconds rather than every 10
VIEWPORT = (1280, 800)
LOOK_EVERY = 4.0           # s between screenshots
MIN_COLORS = 2000          # the loading page has < 1000 distinct colours, a rendered one > 5000


def _stats(png: bytes):
    """(distinct colours, drawn fraction, pixels in the colours of the compartment curves)."""
    from PIL import Image
    im = np.asarray(Image.open(io.BytesIO(png)).convert("RGB"))
    colors = len(np.unique(im.reshape(-1, 3), axis=0))
    background = np.all(im == im[-1, -1], axis=-1).mean()
    curves = {name: int((np.abs(im.astype(int) - c).sum(-1) < 60).sum())
              for name, c in COMPARTMENT_COLORS.items()
              if name in ("alveolar_gases", "arterial_gases", "brain")}
    return colors, 1.0 - background, curves


def _render(tmp_path, loop, duration, ready=lambda png: True, then=None, **blueprint):
    """Log ``loop`` for ``duration`` s (then ``then(logger, loop)``) into a viewer server, load
    the web viewer and screenshot it once the page no longer changes and ``ready(png)`` (its
    PNG bytes, the best seen if never), after checking the page rendered. The data goes to the
    server over gRPC as the viz node sends it (the server keeps it for the viewer that connects
    later); a server given the data as a file spins a core for as long as it runs (rerun 0.41)."""
    with ViewerServer(free_port(), free_port()) as server:
        rec = rr.RecordingStream("copd_twin")
        rec.connect_grpc(server.grpc_url, default_blueprint=build_blueprint(live=True,
                                                                            **blueprint))
        log = TwinLogger(rec)
        log_loop(log, loop, duration)
        if then is not None:
            then(log, loop)
        log.close()
        rec.flush()
        rr.disconnect(recording=rec)
        browser = Browser(*VIEWPORT)
        try:
            browser.navigate(server.web_url)
            deadline = time.monotonic() + scaled(LOAD_TIMEOUT)
            best, last = None, None
            while time.monotonic() < deadline:
                time.sleep(LOOK_EVERY)
                png = browser.screenshot()
                colors = _stats(png)[0]
                done = ready(png)
                if best is None or (done, colors) > best[:2]:
                    best = (done, colors, png)
                if colors >= MIN_COLORS and colors == last and done:
                    break                          # rendered, and no longer changing
                last = colors
            title = browser.evaluate("document.title")
        finally:
            browser.close()
    _, colors, png = best
    assert "rerun" in (title or "").lower(), title
    assert colors >= MIN_COLORS, f"the page looks blank or still loading ({colors} colours)"
    return png


def _save(path, png):
    path.parent.mkdir(exist_ok=True)
    path.write_bytes(png)


needs_chromium = pytest.mark.skipif(chromium_path() is None, reason="chromium is not installed "
                                    "(Debian: apt-get install -y chromium)")


@pytest.mark.slow
@needs_chromium
def test_web_viewer_renders_a_recording_of_the_twin(tmp_path):
    pytest.importorskip("PIL")
    png = _render(tmp_path, ClosedLoop(scenario=load_scenario("demo")), 300.0)  # 12 % O2 at 120 s
    _save(SCREENSHOT, png)
    _, covered, curves = _stats(png)
    assert covered > 0.05, f"only {covered:.0%} of the page is drawn"
    # the pO2 / pCO2 curves of the Overview tab are drawn in their compartments' colours
    assert all(n > 100 for n in curves.values()), curves


@pytest.mark.slow
@needs_chromium
def test_spirometry_tab_draws_the_forced_flow_volume_loop_of_copd(tmp_path):
    """The Spirometry tab of a copd-all manoeuvre (its scooped descending limb is asserted in
    numbers by test_validation_paper.py); the capture is docs/spirometry_copd.png."""
    from PIL import Image

    def forced_pixels(png):
        im = np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(int)
        return np.abs(im - FLOW_VOLUME_COLORS["forced"]).sum(-1) < 60

    loop = ClosedLoop(load_params("copd-all"), spirometry_test())
    png = _render(tmp_path, loop, spirometry_test().duration, active_tab="Spirometry",
                  ready=lambda png: forced_pixels(png).sum() > 500)
    forced = forced_pixels(png)
    assert forced.sum() > 500, "the forced flow-volume loop is not drawn"
    # it lies in the flow-volume panel, the left three fifths of the tab
    assert forced[:, : int(0.6 * forced.shape[1])].sum() > 0.9 * forced.sum()
    _save(SPIRO_SCREENSHOT, png)


@pytest.mark.slow
@needs_chromium
def test_the_live_view_has_waveforms_before_the_scenarios_last_step(tmp_path):
    """60 s into the demo scenario, whose O2 step is at 120 s: the view follows the latest
    time logged, and a panel of the last 20 s before the cursor shows the run's last 20 s.
    (The step logged up front as an event put the cursor at 120 s, where such panels were
    empty.) The Overview's gas panels, drawn in the compartments' colours, are made 20 s
    panels here, as every waveform panel is."""
    pytest.importorskip("PIL")

    def curves_drawn(png):
        return all(n > 100 for n in _stats(png)[2].values())

    png = _render(tmp_path, ClosedLoop(scenario=load_scenario("demo")), 60.0,
                  ready=curves_drawn, trend_window=WAVE_WINDOW)
    curves = _stats(png)[2]
    assert all(n > 100 for n in curves.values()), f"panels without curves: {curves}"
