"""``exo-cosim view`` in a real browser: Debian's Chromium, headless, driven by selenium.

The page is served by the command itself (a subprocess, as a user starts it) over two real
EX2 runs, a real sweep that kept its runs, and a folder that is no result. The tests pick
signals by typing in the search box and clicking the match, switch to stacked plots,
filter the sweep and click one of its rows, and read back what the browser shows: the
text of the page (bokeh's widgets live in shadow DOM, walked below) and the plots' titles
and legends from the browser's bokeh document (they are drawn on a canvas). Screenshots go
into the test's tmp folder. The same page written with ``--static`` opens with the
network switched off."""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

from orchestrator.cli import main

webdriver = pytest.importorskip("selenium.webdriver")
from selenium.webdriver.chrome.service import Service  # noqa: E402

CHROMIUM, DRIVER = shutil.which("chromium"), shutil.which("chromedriver")
pytestmark = pytest.mark.skipif(not (CHROMIUM and DRIVER), reason="needs chromium and chromium-driver (make test "
                                "installs them)")
# the flags that work here: without the background-networking ones, Chromium's own
# connections are refused by the closed network and slow every page
FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync", "--window-size=1400,1000")
SWEEP = """[sweep]
name = "small"
scenario = "EX2"
record = true
[set]
"scenario.stop_time" = 0.2
[[axes]]
name = "r"
path = "instances.ctrl_*.parameters.r"
values = [0.02, 0.04]
[[axes]]
name = "friction"
values = [0.0, 5.0]
[axes.linear]
"instances.arm_*.parameters.joint.viscous" = [[0.0, 0.0], [0.02, 0.02]]
"""
# every element's text, through the shadow roots bokeh's widgets render into
TEXT = """
function text(root) { let out = '';
  for (const el of root.querySelectorAll('*')) { if (el.shadowRoot) out += ' ' + text(el.shadowRoot); }
  const own = root.body ? [root.body] : Array.from(root.children);
  return own.map(e => e.innerText || '').join(' ') + out; }
return text(document);
"""
FIND = """
function find(root, sel, out) { out.push(...root.querySelectorAll(sel));
  for (const el of root.querySelectorAll('*')) if (el.shadowRoot) find(el.shadowRoot, sel, out); return out; }
return find(document, arguments[0], []);
"""
PLOTS = """
const plots = Bokeh.documents[0].get_model_by_name('plots').children;
return plots.map(p => [p.title.text,
    p.center.filter(m => m.items !== undefined).flatMap(l => l.items.filter(i => i.visible).map(i => i.label.value))]);
"""


@pytest.fixture(scope="module")
def folder(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("view")


@pytest.fixture(scope="module")
def results(folder):
    runs = [folder / "a", folder / "b"]
    assert main(["run", "EX2", "--set", "scenario.stop_time=1", "--out", str(runs[0]), "--no-progress"]) == 0
    assert main(["run", "EX2", "--set", "scenario.stop_time=1", "--set", "instances.ctrl_a.parameters.r=0.01",
                 "--out", str(runs[1]), "--no-progress"]) == 0
    spec = folder / "small.toml"
    spec.write_text(SWEEP)
    assert main(["sweep", str(spec), "--workers", "1", "--out", str(folder / "sweep"), "--no-progress"]) == 0
    bad = folder / "not_a_result"
    bad.mkdir()
    return runs, folder / "sweep", bad


@pytest.fixture(scope="module")
def browser(folder):
    options = webdriver.ChromeOptions()
    for flag in FLAGS:
        options.add_argument(flag)
    options.add_argument(f"--user-data-dir={folder / 'chromium-profile'}")
    options.binary_location = CHROMIUM
    driver = webdriver.Chrome(service=Service(DRIVER), options=options)
    yield driver
    driver.quit()


@pytest.fixture(scope="module")
def served(results):
    runs, sweep, bad = results
    proc = subprocess.Popen([sys.executable, "-m", "orchestrator", "view", *map(str, runs), str(sweep), str(bad)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONUNBUFFERED": "1"})
    line = proc.stdout.readline()
    assert line.startswith("exo-cosim view: http://127.0.0.1:"), line + proc.stderr.read()
    yield line.split()[2], proc
    proc.terminate()
    assert proc.wait(timeout=20) == 0    # SIGTERM, as Ctrl-C: a clean stop
    assert "Traceback" not in proc.stderr.read()


def wait_for(check, timeout=30.0):
    end = time.monotonic() + timeout
    while True:
        try:
            value = check()
            if value:
                return value
        except Exception:
            if time.monotonic() > end:
                raise
        if time.monotonic() > end:
            raise AssertionError(f"not within {timeout} s: {check.__doc__ or check}")
        time.sleep(0.2)


def page_text(driver) -> str:
    return " ".join(driver.execute_script(TEXT).split())


def choose(driver, box: int, typed: str, item: str) -> None:
    """Type `typed` into the `box`-th search box of the page and click the match `item`.

    Under load a page can still be laying its widgets out when the first keys arrive, and
    then Choices.js filters on less than was typed (seen twice in CI, never here). So the
    box is found afresh and typed into again until its list shows `item`: when it holds less
    than was typed, and when it holds all of it but its list is closed (a click that came
    before the page was ready opens nothing, seen once in CI). The error says what the box
    held and what its list showed."""
    seen = {}

    def shown():
        field = driver.execute_script(FIND, "input.choices__input--cloned")[box]
        if field.get_attribute("value") != typed or seen.get("items") == []:
            field.click()
            field.clear()
            field.send_keys(typed)
        seen["typed"] = field.get_attribute("value")
        items = driver.execute_script(FIND, ".choices__list--dropdown.is-active .choices__item--choice")
        for x in items:   # a long list scrolls: an item below its fold has no visible text
            if x.get_attribute("textContent").strip() == item:
                driver.execute_script("arguments[0].scrollIntoView({block: 'nearest'})", x)
        seen["items"] = [x.text for x in items][:12]
        return [x for x in items if x.text == item]
    shown.__doc__ = f"box {box}, typed {typed!r} into, lists {item!r}"
    try:
        match = wait_for(shown)
    except AssertionError as error:
        raise AssertionError(f"{error}: the box held {seen.get('typed')!r}, its list {seen.get('items')}") from None
    match[0].click()
    driver.execute_script(FIND, "h1")[0].click()   # away from the box: its list closes


def open_page(driver, url: str) -> None:
    driver.get(url)
    wait_for(lambda: driver.execute_script("return window.Bokeh && Bokeh.documents.length == 1 && "
                                           "Bokeh.documents[0].get_model_by_name('plots') != null"))


def test_two_signals_of_two_runs_overlaid_then_stacked(served, browser, folder, results):
    url, _ = served
    open_page(browser, url)
    # the folder that is no result: one line on the page, the rest of the page as usual
    assert f"{results[2]}: not a result: no results.csv" in page_text(browser)
    assert wait_for(lambda: browser.execute_script(PLOTS)) == [["target.t[1]", ["a: target.t[1]", "b: target.t[1]"]]]
    choose(browser, 0, "arm_a.x", "arm_a.x[2]")
    overlaid = wait_for(lambda: (p := browser.execute_script(PLOTS)) and len(p[0][1]) == 4 and p)
    assert overlaid == [["target.t[1], arm_a.x[2]",
                         ["a: target.t[1]", "b: target.t[1]", "a: arm_a.x[2]", "b: arm_a.x[2]"]]]
    browser.save_screenshot(str(folder / "run-overlaid.png"))
    [stacked] = [b for b in browser.execute_script(FIND, "button") if b.text == "stacked"]
    stacked.click()
    plots = wait_for(lambda: (p := browser.execute_script(PLOTS)) and len(p) == 2 and p)
    assert plots == [["target.t[1]", ["a: target.t[1]", "b: target.t[1]"]],
                     ["arm_a.x[2]", ["a: arm_a.x[2]", "b: arm_a.x[2]"]]]
    text = page_text(browser)
    assert "scenario EX2" in text and "steps 1000" in text        # the metadata beside the plots
    browser.save_screenshot(str(folder / "run-stacked.png"))


def test_the_sweep_filtered_and_a_row_opened_as_signals(served, browser, folder):
    url, _ = served
    open_page(browser, url)
    [tab] = [t for t in browser.execute_script(FIND, ".bk-tab") if t.text == "sweep small"]
    tab.click()
    assert "4 of 4 runs shown" in page_text(browser)
    choose(browser, 1, "0.0", "0.02")           # the filter of axis r
    wait_for(lambda: "2 of 4 runs shown" in page_text(browser))
    rows = wait_for(lambda: browser.execute_script(FIND, ".slick-row"))
    assert len(rows) == 2
    browser.save_screenshot(str(folder / "sweep.png"))
    cells = [c for c in browser.execute_script(FIND, ".slick-cell") if c.text == "2"]   # run 2: r = 0.04 is out
    assert not cells
    first = browser.execute_script(FIND, ".slick-row")[0].find_elements("css selector", ".slick-cell")[0]
    index = first.text
    first.click()
    assert wait_for(lambda: f"small run {index}" in page_text(browser))   # its run joined the overlay
    plots = wait_for(lambda: (p := browser.execute_script(PLOTS)) and any(f"small run {index}: " in label
                                                                          for _, ls in p for label in ls) and p)
    assert any(label.startswith("a: ") for _, ls in plots for label in ls)


def test_the_static_page_opens_with_no_network(results, browser, folder):
    runs, sweep, _ = results
    page = folder / "page.html"
    assert main(["view", *map(str, runs), str(sweep), "--static", str(page), "--signal", "arm_a.x[1]"]) == 0
    browser.set_network_conditions(offline=True, latency=0, download_throughput=0, upload_throughput=0)
    try:
        open_page(browser, page.as_uri())
        assert browser.execute_script(PLOTS) == [["arm_a.x[1]", ["a: arm_a.x[1]", "b: arm_a.x[1]"]]]
        choose(browser, 0, "ctrl_a.tau", "ctrl_a.tau[1]")  # every signal is in the file: the choice shows it
        assert wait_for(lambda: browser.execute_script(PLOTS)[0][1] == [
            "a: arm_a.x[1]", "b: arm_a.x[1]", "a: ctrl_a.tau[1]", "b: ctrl_a.tau[1]"])
        [run_b] = [c for c in browser.execute_script(FIND, "label") if c.text == "b"]   # run b's box, unticked
        run_b.click()
        assert wait_for(lambda: browser.execute_script(PLOTS)[0][1] == ["a: arm_a.x[1]", "a: ctrl_a.tau[1]"])
        fetched = browser.execute_script("return performance.getEntriesByType('resource').map(e => e.name)")
        assert all(n.startswith(("file:", "data:", "blob:")) for n in fetched), fetched
        browser.save_screenshot(str(folder / "static.png"))
    finally:
        browser.delete_network_conditions()
