"""The notebooks with widgets or animations, as a student sees them in JupyterLab.

nbmake runs the notebooks' kernels without a front end, so a widget that renders nothing, a
missing front-end extension or an animation that does not play would pass it. Here one
JupyterLab (127.0.0.1, a free port, a random token, CI=true so the notebooks keep their small
budgets) serves all the notebooks under test to a headless Chromium driven by Playwright;
each notebook is opened in a tab and run with Run > Run All Cells, and the test checks what is
on the page: no error output, every widget drawn, a change of a widget (a checkbox, a slider)
redraws the figure, and the episode animation of notebook 06 plays.

Needs Debian's Chromium at /usr/bin/chromium (`apt-get install chromium`; another binary with
DRLURBAN_CHROMIUM=/path/to/chromium) and the Python package playwright (in environment.txt);
no browser is downloaded. Without them the tests fail and say how to install them; set
DRLURBAN_SKIP_BROWSER=1 to skip them on purpose. On a failure a screenshot of the page is
saved under runs/browser-failures/ (the message names the file).
"""
from __future__ import annotations

import contextlib
import functools
import os
from pathlib import Path

import pytest

from jupyterlab_browser import CHROMIUM_ARGS, JupyterPage, jupyterlab_server

REPO = Path(__file__).resolve().parents[1]
FAILURES = REPO / "runs" / "browser-failures"
CHROMIUM = Path(os.environ.get("DRLURBAN_CHROMIUM", "/usr/bin/chromium"))
NOTEBOOKS = ["01_task_and_traffic.ipynb", "02_birdview.ipynb", "03_vae.ipynb", "05_td3.ipynb",
             "06_sac.ipynb", "08_ablations.ipynb"]

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def lab_browser():
    """One JupyterLab and one Chromium for every notebook here; both stopped at the end."""
    if os.environ.get("DRLURBAN_SKIP_BROWSER"):
        pytest.skip("DRLURBAN_SKIP_BROWSER is set: the browser tests are skipped on purpose")
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        pytest.fail("the browser tests need the Python package playwright: "
                    "python -m pip install -r environment.txt (or set DRLURBAN_SKIP_BROWSER=1 to skip them)",
                    pytrace=False)
    if not (CHROMIUM.is_file() and os.access(CHROMIUM, os.X_OK)):
        pytest.fail(f"the browser tests need Chromium at {CHROMIUM}: on Debian or Ubuntu "
                    "`sudo apt-get install -y chromium`, or DRLURBAN_CHROMIUM=/path/to/chromium "
                    "(or set DRLURBAN_SKIP_BROWSER=1 to skip them)", pytrace=False)
    with jupyterlab_server(REPO, NOTEBOOKS) as lab, sync_playwright() as playwright:
        browser = playwright.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS)
        try:
            yield lab, browser
        finally:
            browser.close()


@pytest.fixture
def notebook(lab_browser, request):
    """Opens the notebook named by the test's parameter in a new tab; on a failure saves a
    screenshot; at the end closes the tab and shuts the kernel down."""
    lab, browser = lab_browser
    name = request.param
    page = browser.new_page(viewport={"width": 1280, "height": 1000})
    try:
        with screenshot_on_failure(page, name):
            jupyter = JupyterPage(lab, page, name)
            jupyter.open()
            yield jupyter
    finally:
        page.close()
        lab.shut_down_kernels()


def screenshot_if_failing(test):
    """Runs the test body inside screenshot_on_failure (a fixture's teardown never sees the
    test's exception)."""
    @functools.wraps(test)
    def wrapper(**arguments):
        notebook = arguments["notebook"]
        with screenshot_on_failure(notebook.page, notebook.name):
            test(**arguments)
    return wrapper


@contextlib.contextmanager
def screenshot_on_failure(page, name):
    try:
        yield
    except Exception as error:
        FAILURES.mkdir(parents=True, exist_ok=True)
        path = FAILURES / f"{Path(name).stem}.png"
        try:
            page.screenshot(path=str(path))
            saved = f"screenshot of the page: {path}"
        except Exception as screenshot_error:  # the page itself may be gone
            saved = f"no screenshot ({screenshot_error})"
        raise AssertionError(f"{name}: {error}\n{saved}") from error


def run_all_without_errors(jupyter: JupyterPage):
    """Run > Run All Cells; every code cell ran, none shows an error, and every widget output
    is drawn as a widget (not the text that stands in for one when the front end is missing).
    Returns `jupyter`."""
    state = jupyter.run_all()
    errors = [(c["index"], o["ename"], o["evalue"]) for c in state["cells"] for o in c["outputs"]
              if o["output_type"] == "error"]
    assert not errors, f"error output in cells (index, error, message): {errors}"
    not_run = [c["index"] for c in state["cells"] if c["execution_count"] is None]
    assert not not_run, f"cells not run: {not_run}"
    page = jupyter.page
    widget_outputs = sum(c["widget_views"] for c in state["cells"])
    # a cell's own outputs drawn as widgets (not those inside a widget's Output area)
    drawn = page.locator(".jp-Cell .jp-OutputArea-output:not(.jupyter-widgets .jp-OutputArea-output)"
                         ":has(> .jupyter-widgets)")
    assert drawn.count() == widget_outputs, \
        f"{widget_outputs} widget outputs in the notebook, {drawn.count()} drawn as widgets"
    for i in range(drawn.count()):
        view = drawn.nth(i).locator(".jupyter-widgets").first
        view.scroll_into_view_if_needed()
        assert view.is_visible(), f"widget output {i} is drawn but not visible"
    assert_no_error_on_page(jupyter)
    return jupyter


def assert_no_error_on_page(jupyter: JupyterPage):
    """No traceback anywhere on the page (a widget's callback fails inside its Output widget,
    which the notebook's own outputs don't record), and no widget that failed to display."""
    texts = jupyter.page.locator(".jp-OutputArea-output").all_inner_texts()
    bad = [t for t in texts if "Traceback (most recent call last)" in t or "Error displaying widget" in t]
    assert not bad, "error shown on the page:\n" + "\n---\n".join(t[-1500:] for t in bad)


def widget_area(jupyter: JupyterPage, source_contains: str):
    """The output area of the code cell whose source contains `source_contains`."""
    cell = jupyter.page.locator(".jp-CodeCell").filter(
        has=jupyter.page.locator(".jp-InputArea", has_text=source_contains))
    assert cell.count() == 1, f"{cell.count()} code cells contain {source_contains!r}"
    cell.scroll_into_view_if_needed()
    return cell.locator(".jp-OutputArea")


def visible(locator, what: str, count: int | None = None):
    n = locator.count()
    assert n and (count is None or n == count), f"{what}: {n} on the page, expected {count or 'some'}"
    for i in range(n):
        locator.nth(i).scroll_into_view_if_needed()
        assert locator.nth(i).is_visible(), f"{what} number {i} is not visible"
    return locator


def slider_step(jupyter: JupyterPage, slider, steps: int = 1):
    """Moves an ipywidgets slider by `steps` with the keyboard on its handle (as a student
    does with the arrow keys); returns the readout after the move."""
    before = slider.locator(".widget-readout").inner_text()
    handle = slider.locator(".noUi-handle")
    handle.focus()
    for _ in range(steps):
        handle.press("ArrowRight")
    readout = slider.locator(".widget-readout")
    jupyter.page.wait_for_function("([e, b]) => e.innerText !== b", arg=[readout.element_handle(), before],
                                   timeout=10_000)
    return readout.inner_text()


def assert_redraws(jupyter: JupyterPage, image, change, what: str):
    """`change()` (a click, a slider move) replaces the image shown by another."""
    image.scroll_into_view_if_needed()
    before = jupyter.image_digest(image)
    assert before, f"no image shown before {what}"
    change()
    try:
        jupyter.wait_image_change(image, before)
    except AssertionError as error:
        raise AssertionError(f"{error} after {what}") from None
    assert_no_error_on_page(jupyter)


# The notebooks whose widgets are sliders: the cell (by a piece of its source), its sliders
# (labels, in order), what shows the figure, and the sliders moved one after the other.
SLIDERS = [
    ("01_task_and_traffic.ipynb", "widgets.interact(show", ["step"], ".widget-output img", ["step"]),
    ("03_vae.ipynb", "widgets.interact(traverse", ["dimension", "value"], ".widget-output img",
     ["value", "dimension"]),  # the dimension matters once the value is off 0
    ("05_td3.ipynb", "widgets.interact(plot_sigma", ["T", "T_p", "episode_step"], ".widget-output img",
     ["T", "episode_step", "T_p"]),  # T_p matters once the episode step is off 0
    ("08_ablations.ipynb", "widgets.VBox([slider, picture])", ["tau [s]"], ".widget-image", ["tau [s]"]),
]


@pytest.mark.parametrize("notebook, cell, labels, shown, moved", SLIDERS, indirect=["notebook"],
                         ids=[row[0] for row in SLIDERS])
@screenshot_if_failing
def test_sliders_redraw_the_figure(notebook, cell, labels, shown, moved):
    area = widget_area(run_all_without_errors(notebook), cell)
    sliders = visible(area.locator(".widget-slider"), "the sliders", len(labels))
    assert sliders.locator(".widget-label").all_inner_texts() == labels
    image = visible(area.locator(shown), "the figure", 1)
    for label in moved:
        slider = sliders.nth(labels.index(label))
        assert_redraws(notebook, image, lambda: slider_step(notebook, slider), f"a step of the {label} slider")


@pytest.mark.parametrize("notebook", ["02_birdview.ipynb"], indirect=True)
@screenshot_if_failing
def test_birdview_layer_checkboxes_and_history_slider_redraw(notebook):
    area = widget_area(run_all_without_errors(notebook), "widgets.interact(show")
    boxes = visible(area.locator(".widget-checkbox"), "the layer checkboxes", 4)
    assert boxes.locator(".widget-label-basic span").all_inner_texts() == ["road", "route", "others", "ego"]
    assert all(boxes.nth(i).locator("input").is_checked() for i in range(4)), "a layer starts switched off"
    slider = visible(area.locator(".widget-slider"), "the history slider", 1)
    image = visible(area.locator(".widget-output img"), "the bird-view", 1)
    route = boxes.nth(1).locator("input")
    assert_redraws(notebook, image, route.click, "unticking the route layer")
    assert not route.is_checked()
    assert_redraws(notebook, image, lambda: slider_step(notebook, slider), "a step of the history slider")


@pytest.mark.parametrize("notebook", ["06_sac.ipynb"], indirect=True)
@screenshot_if_failing
def test_episode_animation_plays(notebook):
    area = widget_area(run_all_without_errors(notebook), "to_jshtml")
    frame = visible(area.locator("img[id^=_anim_img]"), "the animation's frame", 1)
    counter = visible(area.locator("input[id^=_anim_slider]"), "the animation's frame slider", 1)
    assert int(counter.get_attribute("max")) >= 2, "the animation has fewer than 3 frames"
    assert frame.evaluate("img => img.complete && img.naturalWidth > 0"), "the first frame is not drawn"
    first, start = notebook.image_digest(frame), int(counter.input_value())
    visible(area.get_by_role("button", name="Play", exact=True), "the play button", 1).click()
    notebook.page.wait_for_function("([c, s]) => parseInt(c.value) >= s + 2",
                                    arg=[counter.element_handle(), start], timeout=15_000)
    notebook.wait_image_change(frame, first, timeout=10)
    area.get_by_role("button", name="Pause", exact=True).click()
