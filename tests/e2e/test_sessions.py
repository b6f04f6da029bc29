"""Log-out in a real browser revokes the session server-side: the old cookie is refused."""

from __future__ import annotations

import re

import httpx
import pytest
from playwright.sync_api import expect

pytestmark = pytest.mark.e2e


def _log_in(page, acc) -> None:
    page.goto("/login")
    page.fill("input[name=username]", acc.name)
    page.fill("input[name=password]", acc.password)
    page.locator("form button[type=submit]").first.click()
    page.wait_for_url(lambda u: "/login" not in u)


def test_logout_revokes_the_session_and_the_old_cookie_is_refused(site, make_context, chromium):
    # a session of its own (the shared ones of the other tests must stay logged in)
    ctx = make_context(None)
    page = ctx.new_page()
    _log_in(page, site.bob)
    expect(page.get_by_test_id("nav-user")).to_contain_text(site.bob.name)
    stolen = ctx.storage_state()  # what a thief copying the cookie would hold
    (cookie,) = [c for c in stolen["cookies"] if c["name"] == "monoobs"]

    def me(value: str) -> int:
        return httpx.get(f"{site.url}/api/me", cookies={"monoobs": value}, timeout=10).status_code

    assert me(cookie["value"]) == 200  # the copy works while the session is live

    page.get_by_test_id("logout").click()
    expect(page).to_have_url(re.compile(r"/login$"))

    # the old cookie, replayed in a new browser context: back to the log-in form
    thief = chromium.new_context(base_url=site.url, storage_state=stolen)
    try:
        other = thief.new_page()
        other.goto(site.frames[0].annotate_url)
        expect(other).to_have_url(re.compile(r"/login\?next="))
        expect(other.get_by_test_id("nav-login")).to_be_visible()
        # ... and the API refuses it (401), from the browser and from outside it
        status = other.evaluate("""async () => (await fetch('/api/me')).status""")
        assert status == 401
    finally:
        thief.close()
    assert me(cookie["value"]) == 401
    # the shared session of the same user in the other tests is untouched
    with site.api(site.bob) as api:
        assert api.get("/api/me").status_code == 200


def test_back_after_logout_does_not_show_the_page_again(site, make_context):
    # pages are sent with Cache-Control: no-store, so Back after logging out asks the server,
    # which sends the log-in form instead of the page the user left (issue #14, point 9)
    ctx = make_context(None)
    page = ctx.new_page()
    _log_in(page, site.bob)
    page.goto(site.frames[0].annotate_url)
    expect(page.get_by_test_id("nav-user")).to_contain_text(site.bob.name)
    page.get_by_test_id("logout").click()
    expect(page).to_have_url(re.compile(r"/login$"))
    page.go_back()
    expect(page.get_by_test_id("nav-login")).to_be_visible()
    expect(page.get_by_test_id("nav-user")).to_have_count(0)
    assert "/login" in page.url
