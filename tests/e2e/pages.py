"""A page object for the annotation page and a small client for the labels API."""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import httpx
from playwright.sync_api import Page, Route, expect


@dataclass(frozen=True)
class FrameInfo:
    id: int
    index: int
    rows: int
    cols: int
    width: int
    height: int
    annotate_url: str

    @property
    def labels_url(self) -> str:
        return f"/api/frames/{self.id}/labels"


@dataclass(frozen=True)
class Account:
    name: str
    password: str
    token: str


@dataclass
class Site:
    """The live server and what the e2e set-up put in it."""

    url: str
    alice: Account
    bob: Account
    frames: list[FrameInfo]
    cell_size: int = 80
    storage: dict[str, dict] = field(default_factory=dict)

    def api(self, who: Account) -> httpx.Client:
        return httpx.Client(base_url=self.url, headers={"Authorization": f"Bearer {who.token}"},
                            timeout=10)

    def labels(self, who: Account, frame: FrameInfo) -> dict[tuple[int, int], str]:
        with self.api(who) as c:
            r = c.get(frame.labels_url)
            r.raise_for_status()
            return {(x["row"], x["col"]): x["label"] for x in r.json()["cells"]}

    def clear(self, who: Account, frame: FrameInfo) -> None:
        cells = [{"row": r, "col": c, "label": None}
                 for r in range(frame.rows) for c in range(frame.cols)]
        with self.api(who) as c:
            r = c.put(frame.labels_url, json={"cells": cells})
            assert r.status_code == 200, r.text


_RECORD_STATES = """() => {
  const el = document.querySelector('[data-testid="save-state"]');
  window.__saveStates = [[el.dataset.state, el.textContent]];
  new MutationObserver(() => window.__saveStates.push([el.dataset.state, el.textContent]))
    .observe(el, {attributes: true, childList: true, characterData: true, subtree: true});
}"""


class HeldPuts:
    """Intercept label PUTs and keep them pending until the test lets them go."""

    def __init__(self, page: Page) -> None:
        self.page = page
        self.routes: list[Route] = []
        self.held = True
        self.pattern = "**/api/frames/*/labels"
        page.route(self.pattern, self._handle)

    def _handle(self, route: Route) -> None:
        if route.request.method == "PUT" and self.held:
            self.routes.append(route)
        else:
            route.continue_()

    def wait_for(self, n: int, timeout: float = 5.0) -> None:
        end = time.monotonic() + timeout
        while len(self.routes) < n:
            assert time.monotonic() < end, f"expected {n} held PUT(s), got {len(self.routes)}"
            self.page.wait_for_timeout(20)  # lets playwright dispatch the route handler

    def release_all(self) -> None:
        """Send the held PUTs on, in the order they were made, and stop holding new ones."""
        self.held = False
        while self.routes:
            self.routes.pop(0).continue_()
        # unroute() passes on any request its handler has not answered: nothing is held now
        self.page.unroute(self.pattern, self._handle)


_PIXEL = """([sel, r, c, fx, fy]) => {
  const cv = document.querySelector(sel);
  const g = cv.parentElement.querySelector('[data-testid="grid"]');
  const rows = +g.dataset.rows, cols = +g.dataset.cols;
  const x = Math.floor((c + fx) * cv.width / cols), y = Math.floor((r + fy) * cv.height / rows);
  return Array.from(cv.getContext("2d").getImageData(x, y, 1, 1).data);
}"""


class Annotator:
    """The annotation page as one user sees it."""

    def __init__(self, page: Page, site: Site, account: Account | None = None) -> None:
        self.page = page
        self.site = site
        self.account = account
        self.frame: FrameInfo | None = None
        self.state = page.get_by_test_id("save-state")

    # -- navigation
    def open(self, i: int) -> Annotator:
        self.frame = self.site.frames[i]
        self.page.goto(self.frame.annotate_url)
        self.wait_ready()
        return self

    def wait_ready(self) -> None:
        expect(self.page.get_by_test_id("annotate")).to_have_attribute("data-ready", "true")
        fid = self.page.get_by_test_id("annotate").get_attribute("data-frame-id")
        self.frame = next(f for f in self.site.frames if str(f.id) == fid)
        self.page.evaluate(_RECORD_STATES)

    def states(self) -> list[tuple[str, str]]:
        """Every ``(data-state, text)`` the save indicator has shown since the page was ready.

        Recorded in the page, so a state that lasts a few hundred milliseconds (one backoff
        step) cannot slip between two polls of the test.
        """
        return [tuple(x) for x in self.page.evaluate("window.__saveStates || []")]

    def wait_for_state(self, state: str, timeout: float = 10.0) -> str:
        """Wait until the indicator has been in ``state``; returns its text at that time."""
        end = time.monotonic() + timeout
        while True:
            for st, text in self.states():
                if st == state:
                    return text
            assert time.monotonic() < end, f"save-state never became {state!r}: {self.states()}"
            self.page.wait_for_timeout(25)

    # -- input
    def cell(self, r: int, c: int):
        return self.page.get_by_test_id(f"cell-{r}-{c}")

    def centre(self, r: int, c: int) -> tuple[float, float]:
        box = self.cell(r, c).bounding_box()
        assert box is not None, f"cell {r},{c} is not on screen"
        return box["x"] + box["width"] / 2, box["y"] + box["height"] / 2

    def key(self, key: str) -> None:
        self.page.keyboard.press(key)

    def click(self, r: int, c: int) -> None:
        self.cell(r, c).click()

    def drag(self, a: tuple[int, int], b: tuple[int, int], *, steps: int = 8) -> None:
        m = self.page.mouse
        m.move(*self.centre(*a))
        m.down()
        m.move(*self.centre(*b), steps=steps)
        m.up()

    def touch_drag(self, a: tuple[int, int], b: tuple[int, int], *, steps: int = 6) -> None:
        """A one-finger drag through the DevTools protocol (playwright only taps)."""
        cdp = self.page.context.new_cdp_session(self.page)
        (x0, y0), (x1, y1) = self.centre(*a), self.centre(*b)

        def touch(kind: str, x: float | None = None, y: float | None = None) -> None:
            points = [] if x is None else [{"x": x, "y": y, "id": 1}]
            cdp.send("Input.dispatchTouchEvent", {"type": kind, "touchPoints": points})

        touch("touchStart", x0, y0)
        for i in range(1, steps + 1):
            touch("touchMove", x0 + (x1 - x0) * i / steps, y0 + (y1 - y0) * i / steps)
        touch("touchEnd")
        cdp.detach()

    def hold_puts(self) -> HeldPuts:
        return HeldPuts(self.page)

    # -- checks
    def wait_saved(self) -> None:
        expect(self.state).to_have_attribute("data-state", "saved", timeout=10_000)
        expect(self.state).to_have_attribute("data-pending", "0")

    def expect_cells(self, want: dict[tuple[int, int], str]) -> None:
        """The DOM shows exactly ``want`` (every other cell empty)."""
        for (r, c), label in want.items():
            expect(self.cell(r, c)).to_have_attribute("data-label", label)
        labelled = self.page.locator('[data-testid^="cell-"][data-row]:not([data-label=""])')
        expect(labelled).to_have_count(len(want))

    def config(self) -> dict:
        """The page's JSON context (``#annotate-config``)."""
        return self.page.evaluate("JSON.parse(document.getElementById('annotate-config').textContent)")

    def pixel(self, r: int, c: int, fx: float = 0.5, fy: float = 0.5,
              canvas: str = '#annotate [data-testid="overlay"]') -> list[int]:
        """``[r, g, b, a]`` of the overlay canvas at fraction ``(fx, fy)`` of cell ``(r, c)``."""
        return self.page.evaluate(_PIXEL, [canvas, r, c, fx, fy])

    def wait_pixel(self, r: int, c: int, test: str, canvas: str = '#annotate [data-testid="overlay"]',
                   fx: float = 0.5, fy: float = 0.5) -> list[int]:
        """Wait until ``test`` (JS on ``p`` = ``[r, g, b, a]``) holds for that pixel; returns it.

        The viewer redraws on the next animation frame, so a read right after a change may
        still see the old drawing.
        """
        fn = f"""(args) => {{ const p = ({_PIXEL})(args); return ({test}) ? p : null; }}"""
        handle = self.page.wait_for_function(fn, arg=[canvas, r, c, fx, fy], timeout=5_000)
        return handle.json_value()

    def scale(self) -> float:
        return float(self.page.get_by_test_id("viewer").get_attribute("data-scale") or "nan")

    def api_cells(self, frame: FrameInfo | None = None) -> dict[tuple[int, int], str]:
        assert self.account is not None
        return self.site.labels(self.account, frame or self.frame)
