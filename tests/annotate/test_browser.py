"""Label Studio in headless Chromium: a pushed task shows its instruction, its image and the
predicted phrases exactly; a phrase selected with the mouse comes back at its Python offsets.

These are the checks on the offsets convention (offsets.py): the browser itself highlights what
a push sent and saves what a person selects, on texts with characters outside the BMP.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest

from tests.annotate.conftest import MULTILINGUAL, LabelStudioSession
from toolkit.annotate.connection import Connection
from toolkit.annotate.push import find_project, push
from toolkit.annotate.results import parse_review

CHROMIUM = Path("/usr/bin/chromium")
FLAGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]

pytestmark = pytest.mark.skipif(not CHROMIUM.is_file(), reason="Debian chromium is not installed (.ci/setup)")


@pytest.fixture(scope="module")
def page(label_studio: LabelStudioSession, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Any]:
    from playwright.sync_api import sync_playwright

    profile = tmp_path_factory.mktemp("chromium-profile")
    with sync_playwright() as pw:
        browser = pw.chromium.launch_persistent_context(
            str(profile),
            executable_path=str(CHROMIUM),
            headless=True,
            args=FLAGS,
            viewport={"width": 1400, "height": 1000},
        )
        try:
            tab = browser.new_page()
            tab.goto(f"{label_studio.server.url}/user/login/")
            tab.fill("#email", label_studio.credentials.username)
            tab.fill("#password", label_studio.credentials.password)
            tab.click("button[type=submit]")
            tab.wait_for_load_state("networkidle")
            yield tab
        finally:
            browser.close()


def _open(page: Any, url: str, project: int, task: int) -> None:
    page.goto(f"{url}/projects/{project}/data?task={task}")
    page.wait_for_selector(".lsf-htx-richtext", timeout=90_000)
    page.wait_for_function(
        "() => Array.from(document.images).some(i => i.src.includes('local-files') "
        "&& i.complete && i.naturalWidth > 0)",
        timeout=90_000,
    )
    time.sleep(1.0)


def test_a_pushed_task_shows_the_instruction_image_and_predicted_phrases(
    page: Any, label_studio: LabelStudioSession, admin: Connection, multilingual_dataset: Path, tmp_path: Path
) -> None:
    push(admin, multilingual_dataset, files_root=label_studio.files_root, progress=False)
    project = find_project(admin, "review", multilingual_dataset)
    assert project is not None
    task = next(t for t in admin.tasks(project) if t["data"]["nametk_key"] == "ml-0")
    text, src, dst = MULTILINGUAL[0]
    _open(page, admin.url, project.id, task["id"])
    shown = page.inner_text(".lsf-htx-richtext")
    assert shown.strip() == text
    highlighted = sorted(e.inner_text() for e in page.query_selector_all(".lsf-htx-richtext .htx-highlight"))
    assert highlighted == sorted([src, dst])
    shot = tmp_path / "task.png"
    page.screenshot(path=str(shot))
    image = page.query_selector("img[src*='local-files']")
    box = image.bounding_box()
    # The screenshot's pixels where the image is drawn are the pushed image's (scaled).
    screen = cv2.imread(str(shot))
    crop = screen[
        int(box["y"]) + 2 : int(box["y"] + box["height"]) - 2,
        int(box["x"]) + 2 : int(box["x"] + box["width"]) - 2,
    ]
    original = cv2.imread(_image_path(task["data"]["image"], label_studio.files_root))
    expected = cv2.resize(original, (crop.shape[1], crop.shape[0]), interpolation=cv2.INTER_AREA)
    corr = np.corrcoef(crop.reshape(-1).astype(float), expected.reshape(-1).astype(float))[0, 1]
    assert corr > 0.8, f"the page does not show the image (correlation {corr:.2f}); see {shot}"


def _image_path(url: str, root: Path) -> str:
    from urllib.parse import parse_qs, urlparse

    return str(root / parse_qs(urlparse(url).query)["d"][0])


def test_a_phrase_selected_in_the_browser_comes_back_at_its_python_offsets(
    page: Any, label_studio: LabelStudioSession, admin: Connection, multilingual_dataset: Path
) -> None:
    push(admin, multilingual_dataset, files_root=label_studio.files_root, progress=False)
    project = find_project(admin, "review", multilingual_dataset)
    assert project is not None
    source = next(t for t in admin.tasks(project) if t["data"]["nametk_key"] == "ml-1")
    data = {**source["data"], "nametk_key": "ml-1-browser"}
    (task_id,) = admin.import_tasks(project, [{"data": data}])  # the same instruction, no prediction
    text, _, dst = MULTILINGUAL[1]
    _open(page, admin.url, project.id, task_id)
    page.keyboard.press("4")  # the entities' dst label
    rect = page.evaluate(
        """(phrase) => {
          const root = document.querySelector('.lsf-htx-richtext');
          const walker = document.createTreeWalker(root, NodeFilter.SHOW_TEXT);
          let node; while ((node = walker.nextNode())) { if (node.data.includes(phrase)) break; }
          const at = node.data.indexOf(phrase);
          const range = document.createRange();
          range.setStart(node, at); range.setEnd(node, at + phrase.length);
          const rects = range.getClientRects();
          const mid = rects[0].top + rects[0].height / 2;
          return {x0: rects[0].left, x1: rects[rects.length - 1].right, y: mid};
        }""",
        dst,
    )
    # Right to left script: drag from either end of the phrase's box, whichever is leftmost.
    x0, x1 = sorted((rect["x0"], rect["x1"]))
    page.mouse.move(x0 + 0.5, rect["y"])
    page.mouse.down()
    page.mouse.move(x1 - 0.5, rect["y"], steps=8)
    page.mouse.up()
    page.wait_for_selector(".lsf-htx-richtext .htx-highlight", timeout=10_000)
    # The class and the ambiguity are required by the config: Submit refuses without them.
    page.get_by_text("pick-and-place").first.click()
    page.get_by_text("unambiguous").first.click()
    page.get_by_text("Submit", exact=True).click()
    deadline = time.monotonic() + 30
    saved: list[dict[str, Any]] = []
    while time.monotonic() < deadline and not saved:
        for entry in admin.export(project):
            if entry["id"] == task_id and entry["annotations"]:
                saved = entry["annotations"][0]["result"]
        time.sleep(0.5)
    spans = [r for r in saved if r["type"] == "labels"]
    assert len(spans) == 1, saved
    choices = {r["from_name"]: r["value"]["choices"] for r in saved if r["type"] == "choices"}
    assert choices == {"instruction_class": ["pick-and-place"], "ambiguity": ["unambiguous"]}
    raw = spans[0]["value"]
    label = parse_review(saved, text=text, view="front", image_size=(640, 480))
    start = text.index(dst)
    assert (label.spans[0].start, label.spans[0].end, label.spans[0].text) == (start, start + len(dst), dst)
    # What Label Studio 1.23.2 itself saved: code points (a UTF-16 count would be one more per emoji).
    assert (raw["start"], raw["end"]) == (start, start + len(dst))


def _choices(page: Any) -> set[str]:
    """The choices the labeling interface offers (each Choice is a checkbox named by its value)."""
    return set(page.eval_on_selector_all("input.ant-checkbox-input", "els => els.map(e => e.name)"))


def _headings(page: Any) -> list[str]:
    return list(page.eval_on_selector_all("h1, h2, h3, h4, h5, h6", "els => els.map(e => e.innerText)"))


def test_a_real_trials_task_asks_for_its_outcome_and_a_simulated_one_does_not(
    page: Any,
    label_studio: LabelStudioSession,
    admin: Connection,
    tmp_path_factory: pytest.TempPathFactory,
    multilingual_dataset: Path,
) -> None:
    from tests.ros2.annotator import NAMING_TEXT, imported_paper_run
    from toolkit.annotate.push import OUTCOME_QUESTION
    from toolkit.annotate.schema import NAMING_FAILURES
    from toolkit.language.records import AMBIGUITY_LABELS, INSTRUCTION_CLASSES

    asked = {*INSTRUCTION_CLASSES, *AMBIGUITY_LABELS}
    run = imported_paper_run(tmp_path_factory.mktemp("browser-real"))
    push(admin, run, files_root=label_studio.files_root, progress=False)
    project = find_project(admin, "review", run)
    assert project is not None
    task = next(t for t in admin.tasks(project) if t["data"]["nametk_key"] == "bag-t000")
    _open(page, admin.url, project.id, task["id"])
    assert _choices(page) == asked | {"success", *NAMING_FAILURES}
    assert OUTCOME_QUESTION in _headings(page)
    for choice in ("naming-object", "unambiguous", "wrong name"):
        page.locator("label", has=page.locator(f'input[name="{choice}"]')).click()
    page.get_by_text("Submit", exact=True).click()
    deadline = time.monotonic() + 30
    saved: list[dict[str, Any]] = []
    while time.monotonic() < deadline and not saved:
        for entry in admin.export(project):
            if entry["id"] == task["id"] and entry["annotations"]:
                saved = entry["annotations"][0]["result"]
        time.sleep(0.5)
    label = parse_review(saved, text=NAMING_TEXT, view="front", image_size=(640, 480))
    assert (label.instruction_class, label.outcome) == ("naming-object", "wrong name")
    # A simulated instruction's task lists no outcome and asks no question about one.
    push(admin, multilingual_dataset, files_root=label_studio.files_root, progress=False)
    simulated = find_project(admin, "review", multilingual_dataset)
    assert simulated is not None
    other = next(t for t in admin.tasks(simulated) if t["data"]["nametk_key"] == "ml-0")
    _open(page, admin.url, simulated.id, other["id"])
    assert _choices(page) == asked
    assert not any(h.startswith("Outcome") for h in _headings(page)), _headings(page)
